"""Physical constants of the drone model and of the airspace rules.

These are the numbers of the drone model and of the airspace rules that
``docs/architecture.md`` and ``docs/scenario-format.md`` describe.  Every module
that needs one imports it from here; none spells the value again.  A scenario may override
the service-side settings through its ``settings`` object (see
``aatc.scenario.model.ScenarioSettings``), never the drone model itself.
The drone model built on these numbers (limits, motion, link loss, closest
approach, energy) is ``aatc.drone``, its one home.
"""

from __future__ import annotations

#: A drone is a sphere of this radius.
DRONE_RADIUS_M = 1.0
#: Maximum speed of a drone, in any direction.
MAX_SPEED_MPS = 5.0
#: Maximum norm of a drone's acceleration vector.
MAX_ACCEL_MPS2 = 2.0
#: Closer than this (centre to centre) between two drones, or a drone and a
#: manned aircraft, is a loss of separation: both are "dead" in the bench.
SEPARATION_M = 10.0
#: Telemetry and command period (1 Hz).
TICK_S = 1.0
#: Reference cell size of the global-layer grid.
CELL_SIZE_M = 10.0
#: Largest global-layer area the grid must hold: 40 km x 40 km.  A scenario's drone
#: waypoints fit in a square of this side round its reference point, as in 2017, unless the
#: scenario is for a region (``settings.region``).
MAX_AREA_SIDE_M = 40_000.0
#: Largest square a region scenario (``settings.region: true``) may span round its reference
#: point.  Its one UTM frame (the zone of that point) then keeps a scale error below about
#: 0.2 % and lng/lat round trips within centimetres at mid-latitudes; the report says how
#: much the frame distorts over each scenario (``frame.max_scale_distortion``).
MAX_REGION_SIDE_M = 400_000.0
#: The drone's link-loss contract: with no command for this long it stops
#: using the last one and hovers.  The service dead-reckons silent drones by
#: the same rule, so both sides agree on where a silent drone can be.
LINK_LOSS_HOLD_S = 2.0
