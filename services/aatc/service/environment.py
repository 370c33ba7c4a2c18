"""What an area's service knows of its airspace: frame, NFZs, manned tracks, grid.

No-fly zones apply only within their altitude bands (``aatc.geo.bands``): the
planner, the reactive layer's NFZ term and ``segments_clear`` all use that rule.

Built once per scenario (or per environment message, over the wire) and
shared read-only by the route planner and the reactive layer.

A region scenario (``settings.region``) larger than the grid planner's area has no grid:
its drones are routed by the long-range planner over a patch store
(``aatc.planning.region``), given to the ``Area``; ``from_scenario`` then says so
(``RegionTooLargeError``) unless it is asked for no grid (``grid=False``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely

from aatc.constants import MAX_AREA_SIDE_M
from aatc.geo.frame import LocalFrame
from aatc.planning import Grid, RoutePlanner, build_grid
from aatc.planning.grid import PADDING_ALLOWANCE_M, GridError, add_zones
from aatc.reactive.apf import MannedObstacles, NFZObstacles
from aatc.scenario.local import LocalScenario
from aatc.scenario.model import Scenario, ScenarioSettings

__all__ = ["GRID_MAX_SIDE_M", "GRID_PADDING_M", "Environment", "RegionTooLargeError"]

#: Room around the drones' waypoints that routes may use for detours.
GRID_PADDING_M = 1000.0
#: The largest side of a scenario's grid: the 40 km area plus the padding it allows.
GRID_MAX_SIDE_M = MAX_AREA_SIDE_M + PADDING_ALLOWANCE_M


class RegionTooLargeError(GridError):
    """A region scenario's waypoints span more than a grid holds: it needs the long-range
    planner over a patch store (``aatc.planning.region``)."""


@dataclass(frozen=True)
class Environment:
    local: LocalScenario
    settings: ScenarioSettings
    #: The grid planner's grid; None for a region scenario routed over a patch store.
    grid: Grid | None
    nfz: NFZObstacles
    #: The bounds (local metres) the grid was built over: a live zone rebuilds it there.
    bounds_m: tuple[float, float, float, float] | None = None

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, padding_m: float = GRID_PADDING_M, grid: bool = True
    ) -> Environment:
        """The scenario's environment; ``grid=False`` leaves the grid out (its route planner
        is then given to the ``Area``: the long-range planner of a region scenario)."""
        local = LocalScenario.build(scenario)
        s = scenario.settings
        bands = list(local.nfz_bands_m)
        nfz = NFZObstacles.build(list(local.nfz_polygons), bands)
        if not grid:
            return cls(local, s, None, nfz)
        bounds = local.drone_bounds_m(padding_m)
        width_m, height_m = bounds[2] - bounds[0], bounds[3] - bounds[1]
        if s.region and max(width_m, height_m) > GRID_MAX_SIDE_M:
            raise RegionTooLargeError(
                f"region scenario {scenario.name!r} spans {width_m / 1000:.1f} km x "
                f"{height_m / 1000:.1f} km (its waypoints and {padding_m / 1000:g} km round "
                f"them), more than the grid planner's {GRID_MAX_SIDE_M / 1000:g} km a side: "
                "its routes need the long-range planner over a patch store"
            )
        g = build_grid(
            list(local.nfz_polygons),
            bounds,
            cell_size_m=s.cell_size_m,
            margin_m=s.nfz_margin_m,
            bands_m=bands,
        )
        return cls(local, s, g, nfz, tuple(float(v) for v in bounds))

    @classmethod
    def over_box(
        cls, scenario: Scenario, frame: LocalFrame, bounds_m: tuple[float, float, float, float]
    ) -> Environment:
        """The scenario's environment in ``frame`` with its grid over ``bounds_m`` (local
        metres): an area of a region cluster plans over its own box, wherever the
        scenario's drones are (``aatc.service.airspace``)."""
        local = LocalScenario.build(scenario, frame)
        s = scenario.settings
        bands = list(local.nfz_bands_m)
        polys = list(local.nfz_polygons)
        side_m = max(bounds_m[2] - bounds_m[0], bounds_m[3] - bounds_m[1])
        if side_m > GRID_MAX_SIDE_M:
            raise GridError(
                f"a planning box of {side_m / 1000:.1f} km a side is larger than a grid's "
                f"{GRID_MAX_SIDE_M / 1000:g} km"
            )
        nfz = NFZObstacles.build(polys, bands)
        g = build_grid(
            polys, bounds_m, cell_size_m=s.cell_size_m, margin_m=s.nfz_margin_m, bands_m=bands
        )
        return cls(local, s, g, nfz, tuple(float(v) for v in bounds_m))

    def with_zones(
        self,
        polygons_m: Sequence[shapely.Polygon],
        bands_m: Sequence[tuple[float | None, float | None]],
        *,
        over: Environment | None = None,
        already: int = 0,
    ) -> Environment:
        """This environment (its scenario's zones) plus ``polygons_m`` (local metres) with
        their altitude bands: a new NFZ index and, if it has one, a new grid over the same
        bounds.  ``self`` is unchanged (live geofences: ``Area.add_zone``).

        ``over``: this environment with the first ``already`` of ``polygons_m`` in it (the
        live zones in force until now, in the same order); its grid is then updated round
        the others alone (``aatc.planning.grid.add_zones``) instead of built anew."""
        polys = [*self.local.nfz_polygons, *polygons_m]
        bands = [*self.local.nfz_bands_m, *bands_m]
        nfz = NFZObstacles.build(polys, bands)
        if self.grid is None:
            return replace(self, nfz=nfz)
        if over is not None and over.grid is not None and 0 <= already <= len(polygons_m):
            g = add_zones(over.grid, list(polygons_m[already:]), list(bands_m[already:]))
            return replace(self, grid=g, nfz=nfz)
        bounds = self.bounds_m or self.grid.extent_xy_m
        g = build_grid(
            polys,
            bounds,
            cell_size_m=self.settings.cell_size_m,
            margin_m=self.settings.nfz_margin_m,
            bands_m=bands,
        )
        return replace(self, grid=g, nfz=nfz)

    @staticmethod
    def fits_grid(scenario: Scenario, padding_m: float = GRID_PADDING_M) -> bool:
        """Whether the grid planner holds ``scenario`` (every scenario that is not for a
        region does; a region scenario does if its waypoints span about 40 km at most)."""
        local = LocalScenario.build(scenario)
        b = local.drone_bounds_m(padding_m)
        return max(b[2] - b[0], b[3] - b[1]) <= GRID_MAX_SIDE_M

    def segments_clear(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """(N,) bool: each segment a -> b ((N, 3) metres) crosses no zone its altitudes meet.

        The same altitude rule as the planner and the reactive layer (``aatc.geo.bands``).
        """
        return self.nfz.segments_clear(a_m, b_m)

    @property
    def frame(self):
        return self.local.frame

    def planner(self, algorithm: str | None = None) -> RoutePlanner:
        if self.grid is None:
            raise GridError(
                "this environment has no grid (a region scenario over a patch store): "
                "give the Area its route planner (aatc.planning.region.LongRangeRoutePlanner)"
            )
        return RoutePlanner(self.grid, algorithm or self.settings.planner)

    def manned_prediction(
        self, now_s: float, horizon_s: float, step_s: float = 2.0
    ) -> MannedObstacles:
        """Predicted track, from now over the horizon, of every aircraft flying in it."""
        tracks = self.local.manned
        if not len(tracks):
            return MannedObstacles.empty()
        times = now_s + np.arange(0.0, horizon_s + step_s / 2, step_s)
        pos, vel, air = tracks.state_at(times)  # (S, A, 3), (S, A)
        # Before its start / after its end a track sits at its end point, so an
        # aircraft about to appear is already avoided around where it will.
        alive = air.any(axis=0)
        track = np.transpose(pos, (1, 0, 2))[alive]
        return MannedObstacles(track, vel[0][alive])
