"""Route planning on a Grid: metres in, waypoints (metres) out.

``RoutePlanner`` is the one entry point the service uses.  With ``algorithm="exact"`` (the
production default) it hands over to ``aatc.planning.exact.ExactPlanner`` on the grid's own
polygons; otherwise it wraps one of the grid searches (``SEARCHES``) with what a caller needs
around it: status codes instead of exceptions for the expected failures (an endpoint outside
the grid, inside an NFZ, or cut off), a straight segment when the endpoints see each other,
and an escape from the danger band when a drone starts (or its goal lies) too close to an NFZ
but not inside one.

Altitude: a no-fly zone may have an altitude band (``Grid.nfz_bands_m``).  ``plan`` and
``plan_through`` take the leg's altitudes; a leg from altitude ``a`` to ``b`` avoids every zone
whose band (widened by ``aatc.geo.bands.VERTICAL_MARGIN_M``) meets ``[min(a, b), max(a, b)]``,
and ignores the others.  Without altitudes every zone counts (the 2017 floor-to-sky rule).  The
planner of each distinct set of applicable zones (an exact planner, or a grid of only those
zones) is built on first use and cached.

A grid path is: the exact start, the corner points (cell centres), the exact goal.  Every segment of
it touches only traversable cells, except the escape segments between an endpoint in the
danger band and its nearest traversable cell, which touch no blocked cell.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from aatc.geo.bands import bands_meet, zone_bands
from aatc.planning.exact import ExactPlanner
from aatc.planning.grid import Grid, build_grid
from aatc.planning.result import (
    PlanResult,
    PlanStatus,
    as_point,
    failure,
    fmt_xy,
    plan_through,
    polyline_length,
)
from aatc.planning.search import (
    SEARCHES,
    SearchResult,
    SearchWorkspace,
    clearance_map,
    drop_collinear,
    update_clearance,
)
from aatc.scenario.model import PLANNER_ALGORITHMS, ScenarioSettings

__all__ = ["PlanResult", "PlanStatus", "RoutePlanner"]


#: The production choice (``settings.planner`` default): see docs/architecture.md.
DEFAULT_ALGORITHM = ScenarioSettings().planner


class RoutePlanner:
    """Plans routes on one Grid with one algorithm (see PLANNER_ALGORITHMS).

    ``exact`` plans on the grid's NFZ polygons (``aatc.planning.exact``) inside the grid's
    extent, with the grid's margin; the others search the grid's traversable cells.
    """

    #: Planners kept for distinct sets of applicable zones (least recently used dropped).
    MAX_ZONE_SETS = 8

    def __init__(
        self, grid: Grid, algorithm: str = DEFAULT_ALGORITHM, clearance: np.ndarray | None = None
    ) -> None:
        if algorithm not in PLANNER_ALGORITHMS or not (
            algorithm in SEARCHES or algorithm == "exact"
        ):
            raise ValueError(
                f"unknown planner algorithm {algorithm!r}; choose one of "
                + ", ".join(repr(a) for a in PLANNER_ALGORITHMS)
            )
        self.grid = grid
        self.algorithm = algorithm
        self._exact: ExactPlanner | None = None
        bands = grid.nfz_bands_m if grid.nfz_bands_m else None
        self._lower_m, self._upper_m = zone_bands(bands, len(grid.nfz_polygons))
        self._zone_sets: OrderedDict[tuple[int, ...], RoutePlanner | ExactPlanner] = OrderedDict()
        if algorithm == "exact":
            self._exact = ExactPlanner.build(grid.nfz_polygons, grid.margin_m, grid.extent_xy_m)
            return
        self._search = SEARCHES[algorithm]
        self._trav = grid.traversable
        # The any-angle searches' line-of-sight accelerator: one pass over the grid, so once
        # per planner rather than once per search.
        # ``clearance``: the caller's, already computed for this grid (``with_grid``).
        if algorithm == "astar":
            self._clearance = None
        else:
            self._clearance = clearance if clearance is not None else clearance_map(self._trav)
        # Search arrays kept between plans (allocated on the first search): a short leg on a
        # 40 km grid then costs its own expansions, not a 200 MB allocation.  This makes a
        # RoutePlanner single-threaded, as the service core is.
        self._workspace: SearchWorkspace | None = None
        # segments_clear takes a "bad cells" mask; computed once, not per plan.
        self._not_trav = ~self._trav
        # Escape candidates: traversable cells within a few margins of the endpoint.  Anything
        # farther is not "just too close to an NFZ" but stuck in a pocket of the danger band.
        self._escape_radius_cells = math.ceil(4.0 * grid.margin_m / grid.cell_size_m) + 4

    def with_grid(self, grid: Grid) -> RoutePlanner:
        """A planner like this one over ``grid``, this one's grid with zones added
        (``aatc.planning.grid.add_zones``): the line-of-sight clearance is updated round
        the cells that changed instead of recomputed over the whole grid."""
        old = self.grid.nfz_polygons
        grown = (
            grid.grown_rc is not None
            and grid.shape == self.grid.shape
            and len(grid.nfz_polygons) >= len(old)
            and all(a is b for a, b in zip(old, grid.nfz_polygons, strict=False))
        )
        if self._exact is not None or self._clearance is None or not grown:
            return RoutePlanner(grid, self.algorithm)
        clear = update_clearance(self._clearance, self._trav, grid.traversable, grid.grown_rc)
        return RoutePlanner(grid, self.algorithm, clearance=clear)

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

    def for_altitudes(
        self, alt_lo_m: float, alt_hi_m: float | None = None
    ) -> RoutePlanner | ExactPlanner:
        """The planner of the zones that apply between the two altitudes (cached per zone set).

        Its ``plan(start, goal)`` avoids exactly those zones.
        """
        applies = bands_meet(self._lower_m, self._upper_m, float(alt_lo_m), alt_hi_m)
        if applies.all():
            return self._base()
        key = tuple(int(i) for i in np.flatnonzero(applies))
        sub = self._zone_sets.get(key)
        if sub is not None:
            self._zone_sets.move_to_end(key)
            return sub
        grid = self.grid
        polys = [grid.nfz_polygons[i] for i in key]
        if self.algorithm == "exact":
            sub = ExactPlanner.build(polys, grid.margin_m, grid.extent_xy_m)
        else:
            bands = [grid.nfz_bands_m[i] for i in key] if grid.nfz_bands_m else None
            sub = RoutePlanner(
                build_grid(polys, grid.extent_xy_m, grid.cell_size_m, grid.margin_m, bands),
                self.algorithm,
            )
        self._zone_sets[key] = sub
        if len(self._zone_sets) > self.MAX_ZONE_SETS:
            self._zone_sets.popitem(last=False)
        return sub

    def _base(self) -> RoutePlanner | ExactPlanner:
        return self._exact if self._exact is not None else self

    def plan(
        self,
        start_xy: object,
        goal_xy: object,
        alt_m: tuple[float, float] | float | None = None,
    ) -> PlanResult:
        """One route from start to goal (metres); see the module docstring for its shape.

        ``alt_m``: the leg's altitude, or its (start, goal) altitudes; None = every zone counts.
        """
        if alt_m is not None:
            lo, hi = (alt_m, alt_m) if np.isscalar(alt_m) else alt_m  # type: ignore[misc]
            sub = self.for_altitudes(float(lo), float(hi))
            if sub is not self:
                return sub.plan(start_xy, goal_xy)
        if self._exact is not None:
            return self._exact.plan(start_xy, goal_xy)
        grid = self.grid
        s = as_point(start_xy, "start")
        g = as_point(goal_xy, "goal")
        ends = np.stack([s, g])
        inside = grid.contains(ends)
        x0, y0, x1, y1 = grid.extent_xy_m
        extent = f"x {x0:.1f}..{x1:.1f}, y {y0:.1f}..{y1:.1f}"
        if not inside[0]:
            return failure(
                PlanStatus.OUTSIDE_GRID, f"start {fmt_xy(s)} is outside the grid ({extent})"
            )
        if not inside[1]:
            return failure(
                PlanStatus.OUTSIDE_GRID, f"goal {fmt_xy(g)} is outside the grid ({extent})"
            )
        (sr, sc), (gr, gc) = grid.cell_of(ends)
        if grid.blocked[sr, sc]:
            return failure(PlanStatus.START_BLOCKED, f"start {fmt_xy(s)} is inside a no-fly zone")
        if grid.blocked[gr, gc]:
            return failure(PlanStatus.GOAL_BLOCKED, f"goal {fmt_xy(g)} is inside a no-fly zone")

        if grid.segments_clear(s, g, mask=self._not_trav)[0]:
            path = np.stack([s, g])
            return PlanResult(PlanStatus.OK, path, polyline_length(path), 0, 0, "direct")

        s_escape = not self._trav[sr, sc]
        g_escape = not self._trav[gr, gc]
        s_rc = self._escape_cell(s) if s_escape else np.array([sr, sc])
        if s_rc is None:
            return failure(
                PlanStatus.UNREACHABLE,
                f"start {fmt_xy(s)} is too close to a no-fly zone and no straight escape to open "
                "airspace exists",
            )
        g_rc = self._escape_cell(g) if g_escape else np.array([gr, gc])
        if g_rc is None:
            return failure(
                PlanStatus.UNREACHABLE,
                f"goal {fmt_xy(g)} is too close to a no-fly zone and no straight approach from "
                "open airspace exists",
            )

        unreachable = (
            f"goal {fmt_xy(g)} is not reachable from start {fmt_xy(s)}: separated by no-fly zones"
        )
        labels = grid.components
        if labels[s_rc[0], s_rc[1]] != labels[g_rc[0], g_rc[1]]:
            # Known without searching: a failing search would expand the whole region.
            return failure(PlanStatus.UNREACHABLE, unreachable)
        if self._workspace is None:
            self._workspace = SearchWorkspace(grid.shape)
        res: SearchResult = self._search(
            self._trav, s_rc, g_rc, self._clearance, workspace=self._workspace
        )
        if not res.found:  # cannot happen within one component; kept as a safety net
            return failure(PlanStatus.UNREACHABLE, unreachable, res.expanded, res.los_checks)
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
            polyline_length(path),
            res.expanded,
            res.los_checks,
            f"{self.algorithm}: {len(path) - 2} corner(s)",
        )

    def plan_through(self, points_xy: np.ndarray) -> PlanResult:
        """Start, then each goal in order: the legs' paths concatenated.

        ``points_xy`` is (N, 2) metres, or (N, 3) with altitudes: then each leg avoids the
        zones its altitudes meet.  The first failing leg decides the status; its message names
        the leg (0-based).
        """
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.ndim == 2 and pts.shape[1] == 3:
            legs = iter(zip(pts[:-1, 2], pts[1:, 2], strict=True))

            def leg(a: object, b: object) -> PlanResult:
                za, zb = next(legs)
                return self.plan(a, b, (float(za), float(zb)))

            return plan_through(leg, self.algorithm, pts[:, :2])
        return plan_through(self.plan, self.algorithm, points_xy)
