"""What an area's service knows of its airspace: frame, NFZs, manned tracks, grid.

No-fly zones apply only within their altitude bands (``aatc.geo.bands``): the
planner, the reactive layer's NFZ term and ``segments_clear`` all use that rule.

Built once per scenario (or per environment message, over the wire) and
shared read-only by the route planner and the reactive layer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aatc.planning import Grid, RoutePlanner, build_grid
from aatc.reactive.apf import MannedObstacles, NFZObstacles
from aatc.scenario.local import LocalScenario
from aatc.scenario.model import Scenario, ScenarioSettings

__all__ = ["GRID_PADDING_M", "Environment"]

#: Room around the drones' waypoints that routes may use for detours.
GRID_PADDING_M = 1000.0


@dataclass(frozen=True)
class Environment:
    local: LocalScenario
    settings: ScenarioSettings
    grid: Grid
    nfz: NFZObstacles

    @classmethod
    def from_scenario(cls, scenario: Scenario, padding_m: float = GRID_PADDING_M) -> Environment:
        local = LocalScenario.build(scenario)
        s = scenario.settings
        bands = list(local.nfz_bands_m)
        grid = build_grid(
            list(local.nfz_polygons),
            local.drone_bounds_m(padding_m),
            cell_size_m=s.cell_size_m,
            margin_m=s.nfz_margin_m,
            bands_m=bands,
        )
        return cls(local, s, grid, NFZObstacles.build(list(local.nfz_polygons), bands))

    def segments_clear(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """(N,) bool: each segment a -> b ((N, 3) metres) crosses no zone its altitudes meet.

        The same altitude rule as the planner and the reactive layer (``aatc.geo.bands``).
        """
        return self.nfz.segments_clear(a_m, b_m)

    @property
    def frame(self):
        return self.local.frame

    def planner(self, algorithm: str | None = None) -> RoutePlanner:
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
