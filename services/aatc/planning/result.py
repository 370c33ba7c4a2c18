"""What every route planner returns: a status, the waypoints and the search's counters.

Shared by the grid planner (``aatc.planning.planner``) and the exact planner
(``aatc.planning.exact``) so that callers (the service core, the benchmarks) treat them alike.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

__all__ = [
    "LegPlanner",
    "PlanResult",
    "PlanStatus",
    "as_point",
    "failure",
    "fmt_xy",
    "plan_through",
    "polyline_length",
]


class PlanStatus(StrEnum):
    OK = "ok"
    UNREACHABLE = "unreachable"
    START_BLOCKED = "start_blocked"
    GOAL_BLOCKED = "goal_blocked"
    OUTSIDE_GRID = "outside_grid"


@dataclass(frozen=True, eq=False)
class PlanResult:
    status: PlanStatus
    #: (K,2) metres: exact start, corner points, exact goal; empty unless OK.
    path_xy: np.ndarray
    length_m: float
    #: Nodes expanded by the search.
    expanded: int
    #: Line-of-sight (visibility) checks made.
    los_checks: int
    message: str

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK


class LegPlanner(Protocol):
    """What the service core plans a leg with: ``RoutePlanner`` (grid and exact planners)
    or ``aatc.planning.region.LongRangeRoutePlanner`` (over a patch store)."""

    def plan(
        self, start_xy: object, goal_xy: object, alt_m: tuple[float, float] | float | None = None
    ) -> PlanResult: ...


def fmt_xy(xy: np.ndarray) -> str:
    return f"({xy[0]:.1f}, {xy[1]:.1f})"


def as_point(xy: object, what: str) -> np.ndarray:
    """A finite (x, y) pair as a float64 array, or a ValueError naming ``what``."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise ValueError(f"{what} must be a finite (x, y) pair in metres, got {xy!r}")
    return p


def polyline_length(xy: np.ndarray) -> float:
    if len(xy) < 2:
        return 0.0
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def failure(status: PlanStatus, message: str, expanded: int = 0, los: int = 0) -> PlanResult:
    return PlanResult(status, np.empty((0, 2)), 0.0, expanded, los, message)


def plan_through(
    plan: Callable[[object, object], PlanResult], algorithm: str, points_xy: np.ndarray
) -> PlanResult:
    """Start, then each goal in order: the legs' paths (``plan(a, b)``) concatenated.

    The first failing leg decides the status; its message names the leg (0-based).
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise ValueError(f"points_xy must be (N>=2, 2) metres, got shape {pts.shape}")
    parts = []
    expanded = los = 0
    for i in range(len(pts) - 1):
        leg = plan(pts[i], pts[i + 1])
        expanded += leg.expanded
        los += leg.los_checks
        if leg.status is not PlanStatus.OK:
            return failure(
                leg.status,
                f"leg {i} ({fmt_xy(pts[i])} -> {fmt_xy(pts[i + 1])}): {leg.message}",
                expanded,
                los,
            )
        # Each leg starts at the previous leg's exact end point: keep it once.
        parts.append(leg.path_xy if i == 0 else leg.path_xy[1:])
    path = np.concatenate(parts)
    return PlanResult(
        PlanStatus.OK,
        path,
        polyline_length(path),
        expanded,
        los,
        f"{algorithm}: {len(pts) - 1} leg(s)",
    )
