"""Live manned traffic on the wire: what ``aatc adsb-feed`` publishes to the service.

Key ``aatc/manned/live`` (put, feed -> every service node and area member).
A msgpack map ``{"v": 2, "src": feed id, "ac": [row, ...]}``, one row per
aircraft report, ``[icao24, callsign, t, lng, lat, alt, ve, vn, vu]``:

* ``t``: the report's time, Unix epoch seconds (UTC);
* ``lng``/``lat`` in degrees, ``alt`` in metres (ADS-B pressure altitude);
* ``ve``/``vn``/``vu``: its velocity east, north and up in m/s, or ``None``
  each when the feed has not heard one (the service then estimates it from
  successive reports).

Every field is checked; a bad message is refused whole with a ``WireError``
naming the row and field (``docs/data.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack

from aatc.wire.keys import MANNED_LIVE
from aatc.wire.messages import SCHEMA_VERSION, WireError

__all__ = ["LIVE_MANNED", "MAX_BYTES", "LiveReport", "decode_live", "encode_live"]

LIVE_MANNED = MANNED_LIVE
#: A batch is at most a receiver's whole sky (a few hundred aircraft): 64 KiB is ample.
MAX_BYTES = 65_536
MAX_ROWS = 1000


@dataclass(frozen=True)
class LiveReport:
    icao24: str
    callsign: str
    t_s: float
    lng: float
    lat: float
    alt_m: float
    vel_enu: tuple[float, float, float] | None


def encode_live(src: str, reports: list[LiveReport]) -> bytes:
    rows = [
        [r.icao24, r.callsign, r.t_s, r.lng, r.lat, r.alt_m,
         *(list(r.vel_enu) if r.vel_enu is not None else [None, None, None])]
        for r in reports
    ]  # fmt: skip
    return msgpack.packb({"v": SCHEMA_VERSION, "src": src, "ac": rows}, use_bin_type=True)


def _num(v: Any, where: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise WireError("invalid", f"{where}: want a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise WireError("invalid", f"{where}: {v!r} is outside {lo:g}..{hi:g}")
    return float(v)


def decode_live(data: bytes | bytearray | memoryview) -> tuple[str, list[LiveReport]]:
    """(feed id, reports) of a live-manned message; WireError for anything wrong."""
    if len(data) > MAX_BYTES:
        raise WireError("too_large", f"manned_live: {len(data)} bytes is over {MAX_BYTES}")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several types; all mean "not msgpack"
        raise WireError("malformed", f"manned_live: malformed msgpack ({exc})") from None
    if not isinstance(obj, dict) or obj.get("v") != SCHEMA_VERSION:
        raise WireError("version", f"manned_live: want a map with v = {SCHEMA_VERSION}")
    src, rows = obj.get("src"), obj.get("ac")
    if not isinstance(src, str) or not isinstance(rows, list) or len(rows) > MAX_ROWS:
        raise WireError("invalid", f"manned_live: want src (text) and ac (<= {MAX_ROWS} rows)")
    out = []
    for i, row in enumerate(rows):
        w = f"manned_live.ac[{i}]"
        if not isinstance(row, list) or len(row) != 9:
            raise WireError(
                "invalid", f"{w}: want [icao24, callsign, t, lng, lat, alt, ve, vn, vu]"
            )
        icao, call = row[0], row[1]
        if not isinstance(icao, str) or not 1 <= len(icao) <= 16 or not isinstance(call, str):
            raise WireError("invalid", f"{w}: icao24 (1..16 chars) and callsign must be text")
        t = _num(row[2], f"{w}.t", 0.0, 1e11)
        lng = _num(row[3], f"{w}.lng", -180.0, 180.0)
        lat = _num(row[4], f"{w}.lat", -90.0, 90.0)
        alt = _num(row[5], f"{w}.alt", -1000.0, 30_000.0)
        if all(v is None for v in row[6:]):
            vel = None
        else:
            ve, vn, vu = (_num(v, f"{w}.v[{k}]", -1000.0, 1000.0) for k, v in enumerate(row[6:]))
            vel = (ve, vn, vu)
        out.append(LiveReport(icao, call[:16], t, lng, lat, alt, vel))
    return src, out
