"""Arcs and circles of published airspace, densified to lng/lat polygons.

Aeronautical data describes boundaries with great-circle lines, arcs about a
centre and circles of a given radius.  The scenario format (and every
algorithm) wants polygons, so each curve becomes a chain of points whose
chords stay within ``tolerance_m`` of the true curve (the *sagitta* of each
chord, ``r (1 - cos(theta / 2))``, is at most the tolerance).  The vertices
lie on the curve, so the polygon is inside a circle by at most the tolerance;
the route planner's NFZ margin (30 m by default) is far larger.

The geometry is computed on the local tangent plane at the curve's centre
with the WGS84 radii of curvature there (meridian ``M`` and prime vertical
``N``): for the radii of airspace (up to a few tens of km) the error of that
plane against the ellipsoid is well under a metre.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["DEFAULT_TOLERANCE_M", "arc_points", "circle_points", "local_radii_m"]

#: Largest distance between a densified chord and the true curve.
DEFAULT_TOLERANCE_M = 2.0
_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3
#: Never fewer vertices than this on a full circle (a tiny circle stays round).
_MIN_CIRCLE_POINTS = 16


def local_radii_m(lat_deg: float) -> tuple[float, float]:
    """(metres per radian of latitude, metres per radian of longitude) at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - _WGS84_E2 * s * s)
    m = _WGS84_A_M * (1.0 - _WGS84_E2) / w**3
    n = _WGS84_A_M / w
    return m, n * math.cos(math.radians(lat_deg))


def _to_plane(centre: tuple[float, float], lnglat: np.ndarray) -> np.ndarray:
    my, mx = local_radii_m(centre[1])
    p = np.asarray(lnglat, dtype=np.float64).reshape(-1, 2)
    return np.column_stack(
        [np.radians(p[:, 0] - centre[0]) * mx, np.radians(p[:, 1] - centre[1]) * my]
    )


def _from_plane(centre: tuple[float, float], xy: np.ndarray) -> np.ndarray:
    my, mx = local_radii_m(centre[1])
    return np.column_stack(
        [centre[0] + np.degrees(xy[:, 0] / mx), centre[1] + np.degrees(xy[:, 1] / my)]
    )


def _step_rad(radius_m: float, tolerance_m: float) -> float:
    if not (tolerance_m > 0.0 and math.isfinite(tolerance_m)):
        raise ValueError(f"tolerance must be a positive number of metres, got {tolerance_m}")
    if tolerance_m >= radius_m:
        return math.pi / 2.0
    return 2.0 * math.acos(1.0 - tolerance_m / radius_m)


def circle_points(
    centre_lnglat: tuple[float, float], radius_m: float, tolerance_m: float = DEFAULT_TOLERANCE_M
) -> np.ndarray:
    """A closed ring (K, 2) lng/lat around ``centre`` (first point == last), counter-clockwise."""
    if not (radius_m > 0.0 and math.isfinite(radius_m)):
        raise ValueError(f"circle radius must be a positive number of metres, got {radius_m}")
    n = max(_MIN_CIRCLE_POINTS, math.ceil(2.0 * math.pi / _step_rad(radius_m, tolerance_m)))
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    xy = np.column_stack([radius_m * np.sin(a), radius_m * np.cos(a)])[::-1]
    ring = _from_plane(centre_lnglat, xy)
    ring[-1] = ring[0]
    return ring


def arc_points(
    centre_lnglat: tuple[float, float],
    start_lnglat: tuple[float, float],
    end_lnglat: tuple[float, float],
    clockwise: bool,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
) -> np.ndarray:
    """Points (K, 2) of the arc from ``start`` to ``end`` about ``centre``, both ends included.

    Published arcs name their end points exactly but their radius only to a
    tenth of a mile, so the radius is taken from the end points: it varies
    linearly from the start's distance to the end's (they agree to within the
    publication's rounding), which joins the arc to the lines on either side
    without a step.
    """
    ends = _to_plane(centre_lnglat, np.array([start_lnglat, end_lnglat]))
    r0, r1 = (float(np.hypot(*e)) for e in ends)
    if min(r0, r1) <= 0.0:
        raise ValueError("an arc's end point coincides with its centre")
    # Bearings measured counter-clockwise from east, as atan2 does.
    a0 = math.atan2(ends[0, 1], ends[0, 0])
    a1 = math.atan2(ends[1, 1], ends[1, 0])
    sweep = (a1 - a0) % (2.0 * math.pi)
    if clockwise:
        sweep = sweep - 2.0 * math.pi if sweep > 0.0 else 0.0
    if sweep == 0.0:
        sweep = -2.0 * math.pi if clockwise else 2.0 * math.pi  # start == end: a full turn
    n = max(1, math.ceil(abs(sweep) / _step_rad(max(r0, r1), tolerance_m)))
    f = np.linspace(0.0, 1.0, n + 1)
    ang = a0 + f * sweep
    r = r0 + f * (r1 - r0)
    out = _from_plane(centre_lnglat, np.column_stack([r * np.cos(ang), r * np.sin(ang)]))
    out[0] = start_lnglat
    out[-1] = end_lnglat
    return out
