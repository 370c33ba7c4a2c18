"""Geohash cells, vectorised over many positions.

The cluster splits the airspace into geohash cells (``docs/cluster.md``):
every telemetry row needs its cell, and its halo needs the cells of nine
nearby points, so encoding is array work over all rows at once rather than
one ``pygeohash`` call per drone.

A geohash interleaves the bits of longitude (first) and latitude, halving
each range per bit, and writes 5 bits per base-32 character.  A cell of
precision ``p`` is a lng/lat rectangle; ``cell_bounds`` gives it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ALPHABET", "cell_bounds", "cell_indices", "cell_size_deg", "encode", "is_geohash"]

ALPHABET = "0123456789bcdefghjkmnpqrstuvwxyz"
_INDEX = {c: i for i, c in enumerate(ALPHABET)}
_CHARS = np.array(list(ALPHABET))
MAX_PRECISION = 12


def is_geohash(text: str) -> bool:
    return 0 < len(text) <= MAX_PRECISION and all(c in _INDEX for c in text)


def cell_size_deg(precision: int) -> tuple[float, float]:
    """(width in degrees of longitude, height in degrees of latitude) of a cell."""
    bits = 5 * precision
    lng_bits = (bits + 1) // 2
    lat_bits = bits // 2
    return 360.0 / 2**lng_bits, 180.0 / 2**lat_bits


def cell_indices(lng: np.ndarray, lat: np.ndarray, precision: int) -> tuple[np.ndarray, np.ndarray]:
    """The column and row (from -180 E, -90 N) of each point's cell of ``precision``: the
    integers a geohash interleaves.  Cells of one precision form a regular lng/lat grid,
    so neighbours and owners can be found by arithmetic on these, without strings."""
    if not 1 <= precision <= MAX_PRECISION:
        raise ValueError(f"geohash precision must be 1..{MAX_PRECISION}, got {precision}")
    lng = np.atleast_1d(np.asarray(lng, dtype=np.float64))
    lat = np.atleast_1d(np.asarray(lat, dtype=np.float64))
    bits = 5 * precision
    lng_bits = (bits + 1) // 2
    lat_bits = bits // 2
    # Integer cell indices along each axis; the top edge belongs to the last cell.
    xi = np.clip(((lng + 180.0) / 360.0 * 2**lng_bits).astype(np.int64), 0, 2**lng_bits - 1)
    yi = np.clip(((lat + 90.0) / 180.0 * 2**lat_bits).astype(np.int64), 0, 2**lat_bits - 1)
    return xi, yi


def encode(lng: np.ndarray, lat: np.ndarray, precision: int) -> np.ndarray:
    """The geohash strings (numpy ``<U{precision}``) of the points (lng, lat)."""
    xi, yi = cell_indices(lng, lat, precision)
    bits = 5 * precision
    lng_bits = (bits + 1) // 2
    lat_bits = bits // 2
    code = np.zeros(len(xi), np.int64)
    # Interleave from the most significant bit: even positions are longitude.
    xb, yb = lng_bits - 1, lat_bits - 1
    for b in range(bits):
        if b % 2 == 0:
            code = (code << 1) | ((xi >> xb) & 1)
            xb -= 1
        else:
            code = (code << 1) | ((yi >> yb) & 1)
            yb -= 1
    digits = np.empty((len(xi), precision), np.int64)
    for i in range(precision - 1, -1, -1):
        digits[:, i] = code & 31
        code >>= 5
    chars = _CHARS[digits]
    return (
        chars.view(f"<U{precision}").reshape(len(xi)) if len(xi) else np.zeros(0, f"<U{precision}")
    )


def cell_bounds(cell: str) -> tuple[float, float, float, float]:
    """(west, south, east, north) in degrees of the geohash cell ``cell``."""
    if not is_geohash(cell):
        raise ValueError(f"not a geohash: {cell!r}")
    w, e, s, n = -180.0, 180.0, -90.0, 90.0
    even = True
    for c in cell:
        v = _INDEX[c]
        for shift in range(4, -1, -1):
            bit = (v >> shift) & 1
            if even:
                mid = (w + e) / 2
                w, e = (mid, e) if bit else (w, mid)
            else:
                mid = (s + n) / 2
                s, n = (mid, n) if bit else (s, mid)
            even = not even
    return w, s, e, n
