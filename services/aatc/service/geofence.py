"""Live geofences: no-fly zones an operator adds, changes or removes at run time.

A ``LiveZone`` is one such zone in an area's local frame, validated by ``live_zone``:
a closed, simple polygon with an area, an optional altitude band (``upper_m > lower_m``)
and an optional time window (``end_s > start_s``; before its start the zone is not
active, from its end on it is gone).  A bad zone is a ``ZoneError`` naming the zone id
and what is wrong; nothing is built from it.  ``Area.add_zone`` / ``Area.remove_zone``
apply zones (see there).  ``lnglat_ring`` checks a ring given in lng/lat, and
``check_lnglat_zone`` a whole zone so given, before any area's frame is at hand (a
cluster's frontend refuses a bad zone before any area sees it).  Pure: no I/O, no clock,
no Zenoh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from aatc.geo.frame import LocalFrame

__all__ = ["LiveZone", "ZoneError", "check_lnglat_zone", "live_zone", "lnglat_ring"]


class ZoneError(ValueError):
    """A live zone refused: the message names the zone id and what is wrong."""


@dataclass(frozen=True)
class LiveZone:
    """One live no-fly zone, in the area's local metres."""

    zone_id: str
    polygon_m: shapely.Polygon
    lower_m: float | None = None
    upper_m: float | None = None
    #: Active from ``start_s`` (None: at once) until ``end_s`` (None: until removed).
    start_s: float | None = None
    end_s: float | None = None

    def active_at(self, now_s: float) -> bool:
        return (self.start_s is None or now_s >= self.start_s) and (
            self.end_s is None or now_s < self.end_s
        )

    def expired_at(self, now_s: float) -> bool:
        return self.end_s is not None and now_s >= self.end_s

    @property
    def band(self) -> tuple[float | None, float | None]:
        return (self.lower_m, self.upper_m)


def _number(zone_id: str, name: str, v: float | None) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ZoneError(f"zone {zone_id!r}: {name} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ZoneError(f"zone {zone_id!r}: {name} must be finite, got {v!r}")
    return f


def live_zone(
    zone_id: str,
    ring_m: object,
    lower_m: float | None = None,
    upper_m: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> LiveZone:
    """A validated ``LiveZone`` from its outer ring ((K, 2) local metres, first point
    repeated last); ``ZoneError`` if the id, ring, band or times are bad."""
    if not isinstance(zone_id, str) or not zone_id:
        raise ZoneError(f"zone {zone_id!r}: the zone id must be a non-empty string")
    try:
        ring = np.asarray(ring_m, dtype=np.float64)
    except (TypeError, ValueError):
        raise ZoneError(f"zone {zone_id!r}: the polygon must be a list of [x, y] points") from None
    if ring.ndim != 2 or ring.shape[1] != 2:
        raise ZoneError(f"zone {zone_id!r}: the polygon must be a list of [x, y] points")
    if not np.isfinite(ring).all():
        raise ZoneError(f"zone {zone_id!r}: the polygon's coordinates must be finite")
    if len(ring) < 4:
        raise ZoneError(
            f"zone {zone_id!r}: the polygon needs at least 4 points (3 corners and the "
            f"first repeated), got {len(ring)}"
        )
    if not np.array_equal(ring[0], ring[-1]):
        raise ZoneError(
            f"zone {zone_id!r}: the polygon is not closed (its last point must repeat the first)"
        )
    poly = shapely.Polygon(ring)
    if poly.area <= 0.0 and shapely.make_valid(poly).area <= 0.0:
        raise ZoneError(f"zone {zone_id!r}: the polygon has no area")
    if not poly.is_valid:
        why = shapely.is_valid_reason(poly)
        raise ZoneError(f"zone {zone_id!r}: the polygon is self-intersecting or invalid ({why})")
    lo, hi = _number(zone_id, "lower_m", lower_m), _number(zone_id, "upper_m", upper_m)
    if lo is not None and hi is not None and hi <= lo:
        raise ZoneError(
            f"zone {zone_id!r}: the altitude band's upper_m {hi:g} must be above lower_m {lo:g}"
        )
    t0, t1 = _number(zone_id, "start_s", start_s), _number(zone_id, "end_s", end_s)
    if t0 is not None and t1 is not None and t1 <= t0:
        raise ZoneError(f"zone {zone_id!r}: end_s {t1:g} must be after start_s {t0:g}")
    return LiveZone(zone_id, poly, lo, hi, t0, t1)


def lnglat_ring(zone_id: str, polygon_lnglat: object) -> np.ndarray:
    """The ring ``polygon_lnglat`` as a (K, 2) array of finite lng/lat degrees in range;
    ``ZoneError`` otherwise (the ring's shape is ``live_zone``'s to check)."""
    try:
        ll = np.asarray(polygon_lnglat, dtype=np.float64)
    except (TypeError, ValueError):
        raise ZoneError(
            f"zone {zone_id!r}: the polygon must be a list of [lng, lat] points"
        ) from None
    if ll.ndim != 2 or ll.shape[1] != 2 or not np.isfinite(ll).all():
        raise ZoneError(f"zone {zone_id!r}: the polygon must be a list of finite [lng, lat] points")
    if (np.abs(ll[:, 0]) > 180.0).any() or (np.abs(ll[:, 1]) > 90.0).any():
        raise ZoneError(f"zone {zone_id!r}: coordinates must be lng -180..180, lat -90..90")
    if (ll[:, 1] < -80.0).any() or (ll[:, 1] > 84.0).any():
        raise ZoneError(
            f"zone {zone_id!r}: latitudes must be -80..84 (the areas' local frames are UTM)"
        )
    return ll


def check_lnglat_zone(
    zone_id: str,
    polygon_lnglat: object,
    lower_m: float | None = None,
    upper_m: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> tuple[float, float, float, float]:
    """The lng/lat bounds (W, S, E, N) of the zone, once ``live_zone`` has taken it in a
    frame round its first corner: ``ZoneError`` where an area would refuse it (closed,
    simple, with an area, band and times the right way round: none of it depends on the
    frame, bar a ring so thin that the frames' few parts in 10,000 of scale decide)."""
    ll = lnglat_ring(zone_id, polygon_lnglat)
    if len(ll) == 0:
        raise ZoneError(f"zone {zone_id!r}: the polygon has no points")
    try:
        frame = LocalFrame.around(float(ll[0, 0]), float(ll[0, 1]))
    except ValueError as exc:
        raise ZoneError(f"zone {zone_id!r}: {exc}") from None
    ring = frame.to_local(ll[:, 0], ll[:, 1], np.zeros(len(ll)))[:, :2]
    live_zone(zone_id, ring, lower_m, upper_m, start_s, end_s)
    return (float(ll[:, 0].min()), float(ll[:, 1].min()), float(ll[:, 0].max()),
            float(ll[:, 1].max()))  # fmt: skip
