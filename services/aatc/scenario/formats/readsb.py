"""readsb / dump1090 ``aircraft.json``: a receiver's snapshot of the aircraft it hears.

A snapshot is ``{"now": epoch seconds, "aircraft": [...]}``; each aircraft
has ``hex``, optionally ``flight`` (callsign, space padded), ``lat``/``lon``
with ``seen_pos`` (seconds since that position was received), a pressure
altitude ``alt_baro`` (readsb; ``altitude`` in dump1090; the string
``"ground"`` on the surface), ``gs`` (kt), ``track`` (deg) and
``baro_rate`` (ft/min; ``vert_rate`` in dump1090).

The position's time is ``now - seen_pos``.  Left out, and counted: aircraft
with no position (Mode S only), and a position already seen in an earlier
snapshot (a receiver repeats it until a new one arrives).  ``"ground"`` is
altitude 0.  ``alt_geom`` (GNSS height) is used only when there is no
pressure altitude.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from aatc.scenario.formats.sbs import Report

__all__ = ["read_snapshots"]


def _f(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return math.nan
    return float(v)


def _alt(a: dict[str, Any]) -> float:
    for key in ("alt_baro", "altitude", "alt_geom"):
        v = a.get(key)
        if v == "ground":
            return 0.0
        x = _f(v)
        if math.isfinite(x):
            return x
    return math.nan


def read_snapshots(docs: list[Any], skipped: list[str]) -> tuple[list[Report], Counter[str], int]:
    """(reports, what was left out by kind, aircraft entries read) of snapshots in time order."""
    out: list[Report] = []
    left: Counter[str] = Counter()
    seen: set[tuple[str, float]] = set()
    n = 0
    for s, doc in enumerate(docs):
        if not isinstance(doc, dict) or not isinstance(doc.get("aircraft"), list):
            raise ValueError(f"snapshot {s}: not an aircraft.json (no 'aircraft' array)")
        now = _f(doc.get("now"))
        if not math.isfinite(now):
            raise ValueError(f"snapshot {s}: 'now' (epoch seconds) is missing")
        for k, a in enumerate(doc["aircraft"]):
            n += 1
            what = f"snapshot {s} aircraft[{k}]"
            if not isinstance(a, dict) or not str(a.get("hex", "")).strip():
                skipped.append(f"{what}: no 'hex' (ICAO address)")
                continue
            ident = str(a["hex"]).strip().lower().lstrip("~")
            lat, lng = _f(a.get("lat")), _f(a.get("lon"))
            if not (math.isfinite(lat) and math.isfinite(lng)):
                left["aircraft without a position"] += 1
                continue
            if abs(lat) > 90 or abs(lng) > 180:
                skipped.append(f"{what} ({ident}): latitude/longitude out of range")
                continue
            alt = _alt(a)
            if not math.isfinite(alt):
                left["positions without an altitude"] += 1
                continue
            age = _f(a.get("seen_pos"))
            t = now - (age if math.isfinite(age) else 0.0)
            key = (ident, round(t, 1))
            if key in seen:
                left["positions repeated from an earlier snapshot"] += 1
                continue
            seen.add(key)
            vr = _f(a.get("baro_rate"))
            vr = vr if math.isfinite(vr) else _f(a.get("vert_rate"))
            out.append(
                Report(t, ident, str(a.get("flight", "")).strip(), lng, lat, alt,
                       _f(a.get("gs", a.get("speed"))), _f(a.get("track")), vr)
            )  # fmt: skip
    return out, left, n
