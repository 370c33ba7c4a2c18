"""The interface of the service core: what goes into an ``Area`` and out.

These are in-process dataclasses over numpy arrays (batches, so that a tick
is array work over all drones).  The wire layer (``aatc.wire``) maps its
msgpack messages onto them; the bench uses them directly.  Positions are
lng/lat/alt (degrees, degrees, metres); velocities are local east/north/up
metres per second; times are seconds on the service's clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

__all__ = [
    "ROUTE_PENDING",
    "CommandBatch",
    "CommandKind",
    "IngestReport",
    "Registration",
    "RegistrationResult",
    "RouteAsk",
    "TelemetryBatch",
]

#: The status of a registration (and the reason of its HOLD commands) whose route the
#: planner replicas are planning: its waypoints leave the area's planning box.
ROUTE_PENDING = "route_pending"


class CommandKind(IntEnum):
    #: Fly ``vel_enu_mps``.
    VELOCITY = 0
    #: The last goal is reached: land where you are.
    LAND = 1
    #: Hover in place; ``reason`` says why (e.g. no route to the goal).
    HOLD = 2


@dataclass(frozen=True)
class Registration:
    """A drone asks for service: its start and goal waypoints (K >= 2, lng/lat/alt)."""

    uid: str
    waypoints: np.ndarray  # (K, 3)
    time_s: float = 0.0
    #: The drone's class: the service flies it with that class's APF constants
    #: (``aatc.reactive.constants.ConstantsBook``); None, or a class the
    #: service does not know, gets the default set.
    drone_class: str | None = None


@dataclass(frozen=True)
class RegistrationResult:
    uid: str
    #: False when the registration itself was invalid (then nothing is stored).
    accepted: bool
    #: "ok", or why there is no route: a ``PlanStatus`` value, or "invalid".
    status: str
    message: str = ""
    route: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (P, 3) lng/lat/alt
    route_length_m: float = 0.0

    @property
    def routed(self) -> bool:
        return self.accepted and self.status == "ok"


@dataclass(frozen=True)
class TelemetryBatch:
    """Reports of several drones (one row each)."""

    uids: tuple[str, ...]
    time_s: np.ndarray  # (N,)
    pos: np.ndarray  # (N, 3) lng/lat/alt
    vel_enu_mps: np.ndarray  # (N, 3)

    def __len__(self) -> int:
        return len(self.uids)

    @classmethod
    def single(
        cls,
        uid: str,
        time_s: float,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
    ) -> TelemetryBatch:
        return cls(
            (uid,), np.array([time_s], float), np.array([pos], float), np.array([vel], float)
        )


@dataclass(frozen=True)
class IngestReport:
    accepted: int
    #: (uid, reason) for every row that was refused; the rest were taken.
    rejected: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class CommandBatch:
    """One command per drone that reported in time for this tick."""

    tick_s: float
    uids: tuple[str, ...]
    kind: np.ndarray  # (N,) int8 CommandKind
    vel_enu_mps: np.ndarray  # (N, 3), zero unless VELOCITY
    #: The route waypoint the drone is heading to (lng/lat/alt), NaN if none.
    next_waypoint: np.ndarray  # (N, 3)
    waypoint_index: np.ndarray  # (N,) int, index into the route
    reason: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.uids)

    @classmethod
    def empty(cls, tick_s: float) -> CommandBatch:
        z = np.zeros((0, 3))
        return cls(tick_s, (), np.zeros(0, np.int8), z, z.copy(), np.zeros(0, int), ())


@dataclass(frozen=True, eq=False)
class RouteAsk:
    """A route the service core wants from the planner replicas (its legs leave the
    area's planning box).  The node edge asks for it and gives the answer back with
    ``Area.deliver_route(uid, ask, ...)``; an answer to an ask that was superseded (a new
    registration, a later replan, a forgotten drone) is ignored."""

    uid: str
    #: Numbers this ask: the answer names it.
    ask: int
    #: (K, 3) lng/lat/alt, K >= 2: where the drone is, then its goals in order.
    waypoints: np.ndarray
    #: A new route for a drone flying one already (else its first).
    replan: bool = False
