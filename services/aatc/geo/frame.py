"""One local metric frame per scenario: UTM through ``utm``, zone fixed.

Every position inside the system is in local metres ``(x east, y north, z up)``
relative to the frame's origin; lng/lat/alt exist only at the edges (scenario
files, wire messages, event logs).  The UTM zone is chosen once, from the
reference point, and forced for every conversion, so that a scenario straddling
a zone boundary (London sits on the 0 deg meridian, between zones 30 and 31)
stays one continuous, undistorted plane instead of jumping by hundreds of km.

Altitude passes through unchanged (metres above the scenario's datum).

A UTM frame is not exactly metric: its point scale factor is 0.9996 on the zone's
central meridian and grows with the distance from it (about 1.0010 at a zone's edge
on the equator).  ``scale_factor`` measures it, and ``scale_range`` bounds it over a
lng/lat box: what a region scenario's report states about its one frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import utm

__all__ = ["LocalFrame"]

#: WGS84, the ellipsoid ``utm`` projects: semi-major axis and first eccentricity squared.
WGS84_A_M = 6_378_137.0
WGS84_E2 = 0.00669438
#: Half the step (degrees of longitude) of the central difference ``scale_factor`` takes.
_SCALE_STEP_DEG = 5e-5


@dataclass(frozen=True)
class LocalFrame:
    """A UTM zone plus an origin; converts vectorised over any array shape."""

    zone_number: int
    northern: bool
    origin_e_m: float
    origin_n_m: float
    ref_lng: float
    ref_lat: float

    @classmethod
    def around(cls, lng: float, lat: float, zone_number: int | None = None) -> LocalFrame:
        """The frame whose origin is the point (lng, lat), in that point's zone, or in
        ``zone_number`` (frames of one region share its zone, so that their east and north
        are the same directions: ``aatc.service.airspace``)."""
        if not (np.isfinite(lng) and np.isfinite(lat)):
            raise ValueError(f"reference point must be finite, got lng={lng}, lat={lat}")
        if not (-180.0 <= lng <= 180.0 and -80.0 <= lat <= 84.0):
            raise ValueError(
                f"reference point outside the UTM domain (lat -80..84): lng={lng}, lat={lat}"
            )
        if zone_number is not None and not 1 <= zone_number <= 60:
            raise ValueError(f"UTM zone number must be 1..60, got {zone_number}")
        e, n, zone, _letter = utm.from_latlon(lat, lng, force_zone_number=zone_number)
        return cls(int(zone), lat >= 0.0, float(e), float(n), float(lng), float(lat))

    def to_local(
        self, lng: np.ndarray, lat: np.ndarray, alt: np.ndarray | float = 0.0
    ) -> np.ndarray:
        """lng/lat/alt arrays -> local metres, shape ``(..., 3)``."""
        lng_a = np.asarray(lng, dtype=np.float64)
        lat_a = np.asarray(lat, dtype=np.float64)
        alt_a = np.broadcast_to(np.asarray(alt, dtype=np.float64), lng_a.shape)
        if lng_a.size == 0:
            return np.zeros((*lng_a.shape, 3))
        e, n, _, _ = utm.from_latlon(
            lat_a, lng_a, force_zone_number=self.zone_number, force_northern=self.northern
        )
        out = np.empty((*lng_a.shape, 3))
        out[..., 0] = np.asarray(e) - self.origin_e_m
        out[..., 1] = np.asarray(n) - self.origin_n_m
        out[..., 2] = alt_a
        return out

    def xy(self, lng: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """lng/lat arrays -> local metres, shape ``(..., 2)``."""
        return self.to_local(lng, lat)[..., :2]

    def to_lnglatalt(self, xyz: np.ndarray) -> np.ndarray:
        """Local metres ``(..., 3)`` (or ``(..., 2)``) -> lng/lat/alt ``(..., 3)``."""
        p = np.asarray(xyz, dtype=np.float64)
        out = np.zeros((*p.shape[:-1], 3))
        if p.size == 0:
            return out
        lat, lng = utm.to_latlon(
            p[..., 0] + self.origin_e_m,
            p[..., 1] + self.origin_n_m,
            self.zone_number,
            northern=self.northern,
            strict=False,
        )
        out[..., 0] = lng
        out[..., 1] = lat
        if p.shape[-1] > 2:
            out[..., 2] = p[..., 2]
        return out

    @property
    def zone_name(self) -> str:
        """The UTM zone and hemisphere, e.g. ``"30N"``."""
        return f"{self.zone_number}{'N' if self.northern else 'S'}"

    @property
    def central_lng(self) -> float:
        """Longitude of the zone's central meridian (degrees), where the scale is least."""
        return float(utm.zone_number_to_central_longitude(self.zone_number))

    def scale_factor(self, lng: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """The frame's point scale factor at each lng/lat: local metres per metre on the
        ellipsoid.  UTM is conformal, so one direction gives it: the projected length of a
        short step along the parallel over that step's length on the ellipsoid
        (``N cos(lat) dlng``), by a central difference of the frame's own conversion."""
        lng_a = np.asarray(lng, dtype=np.float64)
        lat_a = np.asarray(lat, dtype=np.float64)
        h = _SCALE_STEP_DEG
        d = self.xy(lng_a + h, lat_a) - self.xy(lng_a - h, lat_a)
        phi = np.radians(lat_a)
        prime_vertical_m = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(phi) ** 2)
        ground_m = prime_vertical_m * np.cos(phi) * np.radians(2.0 * h)
        return np.hypot(d[..., 0], d[..., 1]) / ground_m

    def scale_range(
        self, west: float, south: float, east: float, north: float, samples: int = 9
    ) -> tuple[float, float]:
        """Least and greatest point scale factor over a lng/lat box.

        The scale grows with the distance from the central meridian and, at a given
        distance in longitude, falls towards the poles, so its extremes lie on the box's
        edges or on the central meridian; a grid of ``samples`` x ``samples`` points (edges
        included) plus the meridian where it crosses the box finds them.
        """
        lngs = np.linspace(west, east, samples)
        cm = self.central_lng
        if west < cm < east:
            lngs = np.append(lngs, cm)
        lats = np.linspace(south, north, samples)
        g_lng, g_lat = np.meshgrid(lngs, lats)
        k = self.scale_factor(g_lng, g_lat)
        return float(k.min()), float(k.max())
