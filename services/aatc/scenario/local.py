"""A scenario in local metres: the frame, NFZ polygons, manned tracks, drones.

Both the service (``aatc.service.environment``) and the bench's truth model
start from this one conversion, so a polygon or a track is converted from
lng/lat exactly once and identically for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from aatc.geo.frame import LocalFrame
from aatc.geo.track import PolylineTracks
from aatc.scenario.model import NoFlyZone, Scenario, Waypoint

__all__ = ["LocalScenario", "nfz_to_local", "waypoints_array"]


@dataclass(frozen=True)
class LocalScenario:
    scenario: Scenario
    frame: LocalFrame
    nfz_polygons: tuple[shapely.Polygon, ...]
    nfz_names: tuple[str, ...]
    #: Per zone its altitude band (lower_m, upper_m); None = unlimited (``aatc.geo.bands``).
    nfz_bands_m: tuple[tuple[float | None, float | None], ...]
    manned: PolylineTracks
    #: Per drone, its waypoints in local metres (K, 3).
    drone_waypoints_m: tuple[np.ndarray, ...]

    @classmethod
    def build(cls, scenario: Scenario, frame: LocalFrame | None = None) -> LocalScenario:
        frame = frame or LocalFrame.around(*scenario.reference_lnglat())
        polys = tuple(nfz_to_local(frame, z) for z in scenario.no_fly_zones)
        names = tuple(z.name or f"noFlyZones[{i}]" for i, z in enumerate(scenario.no_fly_zones))
        bands = tuple((z.lower_m, z.upper_m) for z in scenario.no_fly_zones)
        tracks = PolylineTracks.build(
            [m.uid for m in scenario.manned],
            [_to_local(frame, m.waypoints) for m in scenario.manned],
            [m.start_time_s for m in scenario.manned],
            [m.speed_mps for m in scenario.manned],
            [m.times_s for m in scenario.manned],
        )
        drones = tuple(_to_local(frame, d.waypoints) for d in scenario.drones)
        return cls(scenario, frame, polys, names, bands, tracks, drones)

    def drone_bounds_m(self, padding_m: float) -> tuple[float, float, float, float]:
        """Box around every drone waypoint and action target, padded."""
        pts = [w[:, :2] for w in self.drone_waypoints_m]
        for d in self.scenario.drones:
            targets = [a.target for a in d.actions if a.target is not None]
            if targets:
                pts.append(_to_local(self.frame, tuple(targets))[:, :2])
        if not pts:
            return (-padding_m, -padding_m, padding_m, padding_m)
        allp = np.concatenate(pts)
        lo = allp.min(axis=0) - padding_m
        hi = allp.max(axis=0) + padding_m
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def waypoints_array(waypoints: tuple[Waypoint, ...]) -> np.ndarray:
    """Waypoints -> (K, 3) lng/lat/alt array."""
    return np.array([[w.lng, w.lat, w.alt] for w in waypoints], dtype=np.float64).reshape(-1, 3)


def nfz_to_local(frame: LocalFrame, zone: NoFlyZone) -> shapely.Polygon:
    def ring(coords: tuple[tuple[float, float], ...]) -> np.ndarray:
        a = np.asarray(coords, dtype=np.float64)
        return frame.xy(a[:, 0], a[:, 1])

    return shapely.Polygon(ring(zone.exterior), [ring(h) for h in zone.holes])


def _to_local(frame: LocalFrame, waypoints: tuple[Waypoint, ...]) -> np.ndarray:
    a = waypoints_array(waypoints)
    return frame.to_local(a[:, 0], a[:, 1], a[:, 2])
