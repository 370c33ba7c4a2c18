"""Route planning on a Grid: metres in, waypoints (metres) out.

``RoutePlanner`` wraps one of the grid searches (``SEARCHES``) with what a caller needs
around it: status codes instead of exceptions for the expected failures (an endpoint outside
the grid, inside an NFZ, or cut off), a straight segment when the endpoints see each other,
and an escape from the danger band when a drone starts (or its goal lies) too close to an NFZ
but not inside one.

A path is: the exact start, the corner points (cell centres), the exact goal.  Every segment of
it touches only traversable cells, except the escape segments between an endpoint in the
danger band and its nearest traversable cell, which touch no blocked cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from aatc.planning.grid import Grid
from aatc.planning.search import SEARCHES, SearchResult, drop_collinear
from aatc.scenario.model import PLANNER_ALGORITHMS

__all__ = ["PlanResult", "PlanStatus", "RoutePlanner"]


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
    expanded: int
    los_checks: int
    message: str

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK


def _fmt(xy: np.ndarray) -> str:
    return f"({xy[0]:.1f}, {xy[1]:.1f})"


def _point(xy: object, what: str) -> np.ndarray:
    p = np.asarray(xy, dtype=np.float64).reshape(-1)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise ValueError(f"{what} must be a finite (x, y) pair in metres, got {xy!r}")
    return p


def _polyline_length(xy: np.ndarray) -> float:
    if len(xy) < 2:
        return 0.0
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def _failure(status: PlanStatus, message: str, expanded: int = 0, los: int = 0) -> PlanResult:
    return PlanResult(status, np.empty((0, 2)), 0.0, expanded, los, message)


class RoutePlanner:
    """Plans routes on one Grid with one search algorithm (see PLANNER_ALGORITHMS)."""

    def __init__(self, grid: Grid, algorithm: str = "lazy-theta") -> None:
        if algorithm not in PLANNER_ALGORITHMS or algorithm not in SEARCHES:
            raise ValueError(
                f"unknown planner algorithm {algorithm!r}; choose one of "
                + ", ".join(repr(a) for a in PLANNER_ALGORITHMS)
            )
        self.grid = grid
        self.algorithm = algorithm
        self._search = SEARCHES[algorithm]
        self._trav = grid.traversable
        # segments_clear takes a "bad cells" mask; computed once, not per plan.
        self._not_trav = ~self._trav
        # Escape candidates: traversable cells within a few margins of the endpoint.  Anything
        # farther is not "just too close to an NFZ" but stuck in a pocket of the danger band.
        self._escape_radius_cells = math.ceil(4.0 * grid.margin_m / grid.cell_size_m) + 4

    # ---------------------------------------------------------------------------------------

    def _escape_cell(self, xy: np.ndarray) -> np.ndarray | None:
        """Nearest traversable cell whose centre a straight segment from xy reaches.

        The segment may cross the danger band but no blocked cell.  None if there is none
        within the escape radius.
        """
        grid = self.grid
        rows, cols = grid.shape
        r0, c0 = grid.cell_of(xy)[0]
        rad = self._escape_radius_cells
        rlo, rhi = max(0, r0 - rad), min(rows, r0 + rad + 1)
        clo, chi = max(0, c0 - rad), min(cols, c0 + rad + 1)
        rr, cc = np.nonzero(self._trav[rlo:rhi, clo:chi])
        if len(rr) == 0:
            return None
        cand = np.stack([rr + rlo, cc + clo], axis=1)
        centres = grid.centre_of(cand)
        order = np.argsort(np.hypot(*(centres - xy).T), kind="stable")
        clear = grid.segments_clear(xy, centres[order])
        hit = np.flatnonzero(clear)
        if len(hit) == 0:
            return None
        return cand[order[hit[0]]]

    def plan(self, start_xy: object, goal_xy: object) -> PlanResult:
        """One route from start to goal (metres); see the module docstring for its shape."""
        grid = self.grid
        s = _point(start_xy, "start")
        g = _point(goal_xy, "goal")
        ends = np.stack([s, g])
        inside = grid.contains(ends)
        x0, y0, x1, y1 = grid.extent_xy_m
        extent = f"x {x0:.1f}..{x1:.1f}, y {y0:.1f}..{y1:.1f}"
        if not inside[0]:
            return _failure(
                PlanStatus.OUTSIDE_GRID, f"start {_fmt(s)} is outside the grid ({extent})"
            )
        if not inside[1]:
            return _failure(
                PlanStatus.OUTSIDE_GRID, f"goal {_fmt(g)} is outside the grid ({extent})"
            )
        (sr, sc), (gr, gc) = grid.cell_of(ends)
        if grid.blocked[sr, sc]:
            return _failure(PlanStatus.START_BLOCKED, f"start {_fmt(s)} is inside a no-fly zone")
        if grid.blocked[gr, gc]:
            return _failure(PlanStatus.GOAL_BLOCKED, f"goal {_fmt(g)} is inside a no-fly zone")

        if grid.segments_clear(s, g, mask=self._not_trav)[0]:
            path = np.stack([s, g])
            return PlanResult(PlanStatus.OK, path, _polyline_length(path), 0, 0, "direct")

        s_escape = not self._trav[sr, sc]
        g_escape = not self._trav[gr, gc]
        s_rc = self._escape_cell(s) if s_escape else np.array([sr, sc])
        if s_rc is None:
            return _failure(
                PlanStatus.UNREACHABLE,
                f"start {_fmt(s)} is too close to a no-fly zone and no straight escape to open "
                "airspace exists",
            )
        g_rc = self._escape_cell(g) if g_escape else np.array([gr, gc])
        if g_rc is None:
            return _failure(
                PlanStatus.UNREACHABLE,
                f"goal {_fmt(g)} is too close to a no-fly zone and no straight approach from "
                "open airspace exists",
            )

        unreachable = (
            f"goal {_fmt(g)} is not reachable from start {_fmt(s)}: separated by no-fly zones"
        )
        labels = grid.components
        if labels[s_rc[0], s_rc[1]] != labels[g_rc[0], g_rc[1]]:
            # Known without searching: a failing search would expand the whole region.
            return _failure(PlanStatus.UNREACHABLE, unreachable)
        res: SearchResult = self._search(self._trav, s_rc, g_rc)
        if not res.found:  # cannot happen within one component; kept as a safety net
            return _failure(PlanStatus.UNREACHABLE, unreachable, res.expanded, res.los_checks)
        corners = grid.centre_of(drop_collinear(res.cells))
        # The exact endpoint replaces its own cell's centre when it sees the next corner
        # directly (it always lies in that cell, so this only removes a tiny dog-leg).  Not for
        # escapes: only the segment to the escape cell's centre is known to be clear.
        if (
            not s_escape
            and len(corners) >= 2
            and grid.segments_clear(s, corners[1], mask=self._not_trav)[0]
        ):
            corners = corners[1:]
        if (
            not g_escape
            and len(corners) >= 2
            and grid.segments_clear(corners[-2], g, mask=self._not_trav)[0]
        ):
            corners = corners[:-1]
        path = np.concatenate([s[None], corners, g[None]])
        # Drop zero-length steps (an endpoint exactly at a cell centre).  The exact endpoints
        # stay; a duplicate of either is the corner's copy, which goes.
        keep = np.ones(len(path), dtype=np.bool_)
        keep[1:] = np.any(path[1:] != path[:-1], axis=1)
        if len(path) > 2 and not np.any(path[-1] != path[-2]):
            keep[-2] = False
        keep[-1] = True
        path = path[keep]
        return PlanResult(
            PlanStatus.OK,
            path,
            _polyline_length(path),
            res.expanded,
            res.los_checks,
            f"{self.algorithm}: {len(path) - 2} corner(s)",
        )

    def plan_through(self, points_xy: np.ndarray) -> PlanResult:
        """Start, then each goal in order: the legs' paths concatenated.

        The first failing leg decides the status; its message names the leg (0-based).
        """
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"points_xy must be (N>=2, 2) metres, got shape {pts.shape}")
        parts = []
        expanded = los = 0
        for i in range(len(pts) - 1):
            leg = self.plan(pts[i], pts[i + 1])
            expanded += leg.expanded
            los += leg.los_checks
            if leg.status is not PlanStatus.OK:
                return _failure(
                    leg.status,
                    f"leg {i} ({_fmt(pts[i])} -> {_fmt(pts[i + 1])}): {leg.message}",
                    expanded,
                    los,
                )
            # Each leg starts at the previous leg's exact end point: keep it once.
            parts.append(leg.path_xy if i == 0 else leg.path_xy[1:])
        path = np.concatenate(parts)
        return PlanResult(
            PlanStatus.OK,
            path,
            _polyline_length(path),
            expanded,
            los,
            f"{self.algorithm}: {len(pts) - 1} leg(s)",
        )
