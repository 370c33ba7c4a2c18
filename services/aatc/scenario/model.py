"""The scenario data model: what a scenario file says, as frozen dataclasses.

The JSON format is the 2017 one, extended only by optional keys; both are
documented in ``docs/scenario-format.md``.  ``aatc.scenario.io``
turns JSON into these classes (validating every field, naming its path) and
back; nothing else in the system parses scenario JSON.

Times are seconds from the scenario's start (``t = 0``); the bench ticks at
``t = 1, 2, ...``.  Positions are lng/lat degrees (WGS84) and altitude metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = [
    "PLANNER_ALGORITHMS",
    "Action",
    "ActionKind",
    "DroneSpec",
    "MannedAircraft",
    "NoFlyZone",
    "Scenario",
    "ScenarioSettings",
    "Waypoint",
]

ActionKind = Literal["move", "silence"]

#: Global-layer algorithms a scenario's ``settings.planner`` may name: the exact polygon planner
#: (visibility graph over the margin-inflated NFZs) and the three grid searches.
PLANNER_ALGORITHMS = ("exact", "astar", "theta", "lazy-theta")


@dataclass(frozen=True)
class Waypoint:
    lng: float
    lat: float
    alt: float


@dataclass(frozen=True)
class Action:
    """A scripted behaviour that overrides the service for ``ttl_s`` seconds.

    ``move``: fly straight to ``target`` at full speed, ignoring commands (a
    rogue drone); telemetry keeps flowing.  ``silence``: the drone's radio link
    is down: no telemetry is sent and no command is received; the drone keeps
    its last command for the link-loss hold time, then hovers.
    """

    action: ActionKind
    start_time_s: float
    ttl_s: float
    target: Waypoint | None = None


@dataclass(frozen=True)
class DroneSpec:
    uid: str
    start_time_s: float
    #: The first waypoint is the start position; the rest are goals, in order.
    waypoints: tuple[Waypoint, ...]
    actions: tuple[Action, ...] = ()
    #: The scenario means this drone's goal to be unreachable (a test of the
    #: planner's report): ``aatc run`` then does not count it as a failure.
    expect_unreachable: bool = False
    #: The drone's class (``droneClass``): it registers with it, and the service
    #: flies it with that class's APF constants (``aatc.reactive.constants``).
    drone_class: str | None = None


@dataclass(frozen=True)
class NoFlyZone:
    """A polygon forbidden within its altitude band.  Rings are (lng, lat) pairs.

    The band is ``properties.lowerM`` .. ``properties.upperM`` (metres); a
    zone without them is forbidden at every altitude (``aatc.geo.bands``).

    Rings are closed as in GeoJSON (first pair == last pair); the loader
    guarantees at least 4 pairs per ring and a valid polygon of non-zero area.
    """

    exterior: tuple[tuple[float, float], ...]
    holes: tuple[tuple[tuple[float, float], ...], ...] = ()
    #: Free-form GeoJSON properties; ``name`` is used in messages and reports.
    properties: dict[str, Any] = field(default_factory=dict, hash=False, compare=True)
    #: The GeoJSON Feature's optional ``id`` (kept so that saving round-trips it).
    feature_id: str | int | float | None = None

    @property
    def name(self) -> str:
        return str(self.properties.get("name", ""))

    @property
    def lower_m(self) -> float | None:
        """The zone's floor (``properties.lowerM``), or None: from the ground (and below)."""
        return _limit(self.properties.get("lowerM"))

    @property
    def upper_m(self) -> float | None:
        """The zone's ceiling (``properties.upperM``), or None: up to the sky."""
        return _limit(self.properties.get("upperM"))


def _limit(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


@dataclass(frozen=True)
class MannedAircraft:
    """A manned aircraft: flies its waypoints at ``speed_mps`` from its start time.

    It cannot be commanded.  Its track is known to the service (it is part of
    the environment), and it leaves the airspace at its last waypoint.  With
    ``times_s`` (an ADS-B track) it is at waypoint ``k`` at ``start_time_s +
    times_s[k]`` instead (``times_s[0] == 0``), and ``speed_mps`` is its mean
    ground speed, for information.
    """

    uid: str
    start_time_s: float
    waypoints: tuple[Waypoint, ...]
    speed_mps: float
    times_s: tuple[float, ...] | None = None


@dataclass(frozen=True)
class ScenarioSettings:
    """Optional per-scenario overrides (the ``settings`` key); all have defaults."""

    #: Global-layer grid cell size.
    cell_size_m: float = 10.0
    #: Band around every NFZ that routes never enter ("dangerously close").
    nfz_margin_m: float = 30.0
    #: A goal waypoint counts as reached within this distance.
    waypoint_radius_m: float = 2.0
    #: A drone that makes no progress along its route for this long is stuck.
    stuck_timeout_s: float = 60.0
    #: Global-layer algorithm (PLANNER_ALGORITHMS).  "exact" is the production choice: the true
    #: shortest route at the margin, and faster than any grid search (docs/benchmarks.md).
    planner: str = "exact"
    #: The scenario is for a region (``settings.region``): its drone waypoints may lie
    #: beyond the 40 km square (up to ``MAX_REGION_SIDE_M``), and it is flown with the
    #: long-range planner over a patch store when it does not fit the grid planner.
    region: bool = False


@dataclass(frozen=True)
class Scenario:
    name: str
    time_limit_s: float
    drones: tuple[DroneSpec, ...]
    no_fly_zones: tuple[NoFlyZone, ...] = ()
    manned: tuple[MannedAircraft, ...] = ()
    settings: ScenarioSettings = ScenarioSettings()
    description: str = ""

    def reference_lnglat(self) -> tuple[float, float]:
        """The scenario's reference point: centre of its drones' waypoint box.

        The local metric frame (``aatc.geo.LocalFrame``) is centred here.  With
        no drones, the centre of the NFZ and manned-aircraft points is used.
        """
        pts = [(w.lng, w.lat) for d in self.drones for w in d.waypoints]
        if not pts:
            pts = [p for z in self.no_fly_zones for p in z.exterior]
            pts += [(w.lng, w.lat) for m in self.manned for w in m.waypoints]
        if not pts:
            return (0.0, 0.0)
        lngs = [p[0] for p in pts]
        lats = [p[1] for p in pts]
        return ((min(lngs) + max(lngs)) / 2.0, (min(lats) + max(lats)) / 2.0)
