"""A scenario in local metres: the frame, NFZ polygons, manned tracks, drones.

Both the service (``aatc.service.environment``) and the bench's truth model
start from this one conversion, so a polygon or a track is converted from
lng/lat exactly once and identically for both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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

    def extent_lnglat(self) -> tuple[float, float, float, float]:
        """(west, south, east, north): the box round every position the scenario gives,
        drone waypoints and ``move`` targets, zone vertices and manned tracks."""
        s = self.scenario
        pts = [(w.lng, w.lat) for d in s.drones for w in d.waypoints]
        pts += [(a.target.lng, a.target.lat) for d in s.drones for a in d.actions if a.target]
        pts += [p for z in s.no_fly_zones for p in z.exterior]
        pts += [(w.lng, w.lat) for m in s.manned for w in m.waypoints]
        if not pts:
            return (self.frame.ref_lng, self.frame.ref_lat, self.frame.ref_lng, self.frame.ref_lat)
        a = np.asarray(pts, dtype=np.float64)
        return (
            float(a[:, 0].min()),
            float(a[:, 1].min()),
            float(a[:, 0].max()),
            float(a[:, 1].max()),
        )

    def frame_summary(self) -> dict[str, Any]:
        """The one frame the scenario is flown in and how far it is from metric over the
        scenario's extent (``frame`` in a region scenario's report, docs/report-format.md).

        ``max_scale_distortion`` is the largest ``|k - 1|`` of the frame's point scale
        factor ``k`` over the extent: a length measured in the frame is off from its length
        on the ellipsoid by at most that fraction.
        """
        w, s, e, n = self.extent_lnglat()
        k_min, k_max = self.frame.scale_range(w, s, e, n)
        corners = self.frame.xy(np.array([w, e, e, w]), np.array([s, s, n, n]))
        size = corners.max(axis=0) - corners.min(axis=0)
        return {
            "projection": "utm",
            "utm_zone": self.frame.zone_name,
            "origin_lnglat": [round(self.frame.ref_lng, 7), round(self.frame.ref_lat, 7)],
            "extent_lnglat": [round(w, 7), round(s, 7), round(e, 7), round(n, 7)],
            "extent_m": [round(float(size[0]), 1), round(float(size[1]), 1)],
            "scale_factor_min": round(k_min, 8),
            "scale_factor_max": round(k_max, 8),
            "max_scale_distortion": float(f"{max(abs(k_min - 1.0), abs(k_max - 1.0)):.3g}"),
        }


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
