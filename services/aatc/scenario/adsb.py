"""ADS-B tracks in, ``mannedAviation`` entries out.

Readers turn a file (the ``traffic`` library's JSON records, an OpenSky REST
``states`` response, or a CSV with a header) into position records; then
:func:`import_adsb` keeps the records inside a bounding box and below an
altitude, splits them by aircraft (``icao24``) and at gaps, drops outliers,
resamples each piece to a fixed time step and writes one time-stamped
``mannedAviation`` entry per piece (``docs/data.md``, ``docs/scenario-format.md``).

* Altitudes are converted to metres (feet x 0.3048).  ADS-B reports the
  barometric (pressure) altitude; it is used as the height above the
  scenario's datum.  Below 0 it is clamped to 0 (the scenario format's floor).
* Times are seconds from ``t0`` (the first kept record unless given).
* A record with a missing or non-numeric field, or whose position jumps from
  the aircraft's previous one faster than ``max_speed_mps``, is skipped with
  a message naming its index; the rest imports and the counts are reported.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from aatc.geo.frame import LocalFrame

__all__ = ["FORMATS", "AdsbError", "AdsbImport", "Records", "import_adsb", "read_records"]

FORMATS = ("traffic-json", "opensky", "csv", "opensky-csv", "sbs", "readsb")
FT_M = 0.3048
#: Faster than this between two reports is a bad position, not flight (about 680 kt).
MAX_SPEED_MPS = 350.0


class AdsbError(ValueError):
    """The file cannot be read as ADS-B at all (wrong format, no records)."""


@dataclass
class Records:
    """Position records, one per row; ``index`` is the record's position in the file."""

    index: np.ndarray  # (R,) int
    t_s: np.ndarray  # (R,) epoch seconds
    icao24: list[str]
    callsign: list[str]
    lng: np.ndarray
    lat: np.ndarray
    alt_m: np.ndarray


@dataclass
class AdsbImport:
    entries: list[dict[str, Any]]
    t0_epoch_s: float
    read: int
    skipped: list[str] = field(default_factory=list)
    filtered: Counter[str] = field(default_factory=Counter)

    def summary(self) -> str:
        f = ", ".join(f"{v} {k}" for k, v in sorted(self.filtered.items())) or "none"
        pts = sum(len(e["waypoints"]) for e in self.entries)
        return (
            f"{self.read} record(s) read; {len(self.entries)} track(s) written ({pts} "
            f"waypoints); left out: {f}; {len(self.skipped)} skipped as bad"
        )


def _num(v: Any) -> float:
    if isinstance(v, bool) or v is None or v == "":
        raise ValueError("missing")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError("not finite")
    return x


def _epoch_s(v: Any) -> float:
    """Epoch seconds, milliseconds (traffic's JSON), micro- or nanoseconds (pandas), or an
    ISO-8601 time (``2018-01-12T13:00:00Z``, pandas' ``2018-01-12 13:00:00+00:00``; a
    time without an offset is UTC)."""
    try:
        x = _num(v)
    except ValueError:
        if not isinstance(v, str) or not v.strip():
            raise
        try:
            t = datetime.fromisoformat(v.strip().replace("Z", "+00:00"))
        except ValueError:
            raise ValueError(f"not a time: {v!r}") from None
        return (t if t.tzinfo else t.replace(tzinfo=UTC)).timestamp()
    # Thresholds between the units: epoch seconds stay below 1e11 until the year 5138.
    for scale in (1e9, 1e6, 1e3):
        if x > 1e11 * scale / 1e3:
            return x / scale
    return x


_ALIASES = {
    "t": ("timestamp", "time", "t", "time_position", "last_position"),
    "icao24": ("icao24", "icao", "hex"),
    "callsign": ("callsign", "flight"),
    "lat": ("latitude", "lat"),
    "lng": ("longitude", "lon", "lng", "long"),
    # (key, unit) in order of preference
    "alt": (
        ("altitude", "ft"), ("alt_ft", "ft"), ("baro_altitude", "m"), ("baroaltitude", "m"),
        ("geo_altitude", "m"), ("geoaltitude", "m"), ("alt_m", "m"),
    ),
}  # fmt: skip


def _from_dicts(rows: list[dict[str, Any]], skipped: list[str], what: str) -> Records:
    idx, ts, ic, cs, lng, lat, alt = [], [], [], [], [], [], []
    for i, r in enumerate(rows):
        if not isinstance(r, dict):
            skipped.append(f"{what} {i}: not an object")
            continue
        low = {str(k).lower(): v for k, v in r.items()}
        missing = []
        vals: dict[str, Any] = {}
        for key in ("t", "lat", "lng"):
            name = next((a for a in _ALIASES[key] if a in low), None)
            try:
                vals[key] = _epoch_s(low[name]) if key == "t" else _num(low[name])  # type: ignore[index]
            except (KeyError, ValueError, TypeError):
                bad = "" if name is None or low.get(name) in (None, "") else f" {low[name]!r}"
                missing.append(_ALIASES[key][0] + bad)
        alt_key = next(((a, u) for a, u in _ALIASES["alt"] if a in low), None)
        try:
            a, unit = alt_key  # type: ignore[misc]
            vals["alt"] = _num(low[a]) * (FT_M if unit == "ft" else 1.0)
        except (TypeError, ValueError):
            missing.append("altitude")
        ident = next((str(low[a]).strip() for a in _ALIASES["icao24"] if low.get(a)), "")
        call = next((str(low[a]).strip() for a in _ALIASES["callsign"] if low.get(a)), "")
        if not ident and not call:
            missing.append("icao24")
        if ("lat" in vals and abs(vals["lat"]) > 90) or ("lng" in vals and abs(vals["lng"]) > 180):
            missing.append("latitude/longitude in range")
        if missing:
            who = f" ({ident or call})" if ident or call else ""
            skipped.append(f"{what} {i}{who}: missing or bad {', '.join(missing)}")
            continue
        idx.append(i)
        ts.append(vals["t"])
        ic.append(ident or call)
        cs.append(call)
        lng.append(vals["lng"])
        lat.append(vals["lat"])
        alt.append(vals["alt"])
    return Records(
        np.array(idx, np.int64), np.array(ts), ic, cs, np.array(lng), np.array(lat), np.array(alt)
    )


_OPENSKY_FIELDS = (
    "icao24", "callsign", "origin_country", "time_position", "last_contact", "longitude",
    "latitude", "baro_altitude", "on_ground", "velocity", "true_track", "vertical_rate",
    "sensors", "geo_altitude", "squawk", "spi", "position_source",
)  # fmt: skip


def read_records(
    text: str, fmt: str, left: Counter[str] | None = None
) -> tuple[Records, list[str], int]:
    """(records, messages for skipped records, records read) of a file's text; lines or
    entries that carry no position by design are counted into ``left`` by kind."""
    skipped: list[str] = []
    left = Counter() if left is None else left
    if fmt == "traffic-json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise AdsbError(f"not JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
        if isinstance(doc, dict) and isinstance(doc.get("data"), list):
            doc = doc["data"]
        if not isinstance(doc, list):
            raise AdsbError("not traffic JSON: want an array of position records")
        return _from_dicts(doc, skipped, "record"), skipped, len(doc)
    if fmt == "opensky":
        try:
            docs = [json.loads(text)]
        except json.JSONDecodeError:
            try:  # JSON lines: one states response a line
                docs = [json.loads(line) for line in text.splitlines() if line.strip()]
            except json.JSONDecodeError as exc:
                raise AdsbError(f"not JSON (nor JSON lines): {exc.msg}") from None
        if len(docs) == 1 and isinstance(docs[0], list):
            docs = docs[0]
        rows: list[Any] = []
        for d in docs:
            if not isinstance(d, dict) or not isinstance(d.get("states"), list):
                raise AdsbError("not an OpenSky response: want objects with a 'states' array")
            for s in d["states"]:
                if isinstance(s, list):
                    row = dict(zip(_OPENSKY_FIELDS, s, strict=False))
                    if row.get("time_position") is None and d.get("time") is not None:
                        row["time_position"] = d["time"]
                    rows.append(row)
                else:
                    rows.append(s)
        return _from_dicts(rows, skipped, "state"), skipped, len(rows)
    if fmt in ("csv", "opensky-csv"):
        reader = csv.DictReader(io.StringIO(text))
        if not reader.fieldnames or not any(
            f.lower() in ("lat", "latitude") for f in reader.fieldnames
        ):
            raise AdsbError("not an ADS-B CSV: the header needs latitude/longitude/time columns")
        rows = list(reader)
        return _from_dicts(rows, skipped, "row"), skipped, len(rows)
    if fmt == "sbs":
        from aatc.scenario.formats.sbs import read_sbs

        lines = text.splitlines()
        reports, counts = read_sbs(lines, skipped)
        if not reports and not skipped and all(k.endswith(" lines (no position)") for k in counts):
            raise AdsbError("not SBS-1 (BaseStation) text: no MSG line")
        left.update({k: v for k, v in counts.items() if k != "position messages"})
        rec = _from_dicts([r.as_record() for r in reports], skipped, "position")
        return rec, skipped, len(lines)
    if fmt == "readsb":
        from aatc.scenario.formats.readsb import read_snapshots

        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise AdsbError(f"not JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
        try:
            reports, counts, n = read_snapshots(doc if isinstance(doc, list) else [doc], skipped)
            left.update(counts)
        except ValueError as exc:
            raise AdsbError(str(exc)) from None
        return _from_dicts([r.as_record() for r in reports], skipped, "position"), skipped, n
    raise AdsbError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")


def guess_format(filename: str, text: str) -> str:
    """The ADS-B format of a file from its name, else its first characters."""
    low = filename.lower().removesuffix(".gz")
    if low.endswith((".sbs", ".basestation")) or text.lstrip()[:4].upper() in (
        "MSG,",
        "SEL,",
        "AIR,",
        "ID,",
        "STA,",
    ):
        return "sbs"
    head = text.lstrip()[:4000]
    if not head.startswith(("{", "[")):
        return "csv"
    if '"aircraft"' in head and '"now"' in head:
        return "readsb"
    if '"states"' in head:
        return "opensky"
    return "traffic-json"


def import_adsb(
    text: str,
    fmt: str,
    *,
    bbox: tuple[float, float, float, float] | None = None,
    below_ft: float | None = 5000.0,
    step_s: float = 10.0,
    max_gap_s: float = 60.0,
    t0_epoch_s: float | None = None,
    max_speed_mps: float = MAX_SPEED_MPS,
) -> AdsbImport:
    """Records -> time-stamped ``mannedAviation`` entries (see the module docstring)."""
    filtered: Counter[str] = Counter()
    rec, skipped, n_read = read_records(text, fmt, filtered)
    keep = np.ones(len(rec.t_s), bool)
    if bbox is not None:
        w, s, e, n = bbox
        inside = (rec.lng >= w) & (rec.lng <= e) & (rec.lat >= s) & (rec.lat <= n)
        filtered["outside the bounding box"] += int((~inside).sum())
        keep &= inside
    if below_ft is not None:
        low = rec.alt_m <= below_ft * FT_M
        filtered[f"above {below_ft:g} ft"] += int((keep & ~low).sum())
        keep &= low
    entries: list[dict[str, Any]] = []
    sel = np.flatnonzero(keep)
    if not len(sel):
        return AdsbImport([], t0_epoch_s or 0.0, n_read, skipped, filtered)
    frame = LocalFrame.around(float(np.median(rec.lng[sel])), float(np.median(rec.lat[sel])))
    xy = frame.xy(rec.lng, rec.lat)
    pieces: list[tuple[str, str, np.ndarray]] = []
    by_aircraft: dict[str, list[int]] = {}
    for i in sel:
        by_aircraft.setdefault(rec.icao24[i], []).append(int(i))
    for ident, rows_l in by_aircraft.items():
        rows = np.array(sorted(rows_l, key=lambda r: (rec.t_s[r], r)), np.int64)
        good: list[int] = []
        for r in rows:
            if good:
                p = good[-1]
                dt = rec.t_s[r] - rec.t_s[p]
                if dt <= 0:
                    skipped.append(
                        f"record {rec.index[r]} ({ident}): time {rec.t_s[r]:.1f} repeats or "
                        f"precedes record {rec.index[p]}'s"
                    )
                    continue
                d = float(np.hypot(*(xy[r] - xy[p])))
                if d / dt > max_speed_mps:
                    skipped.append(
                        f"record {rec.index[r]} ({ident}): position jump of {d / 1000:.1f} km "
                        f"in {dt:.0f} s from record {rec.index[p]} ({d / dt:.0f} m/s > "
                        f"{max_speed_mps:g} m/s)"
                    )
                    continue
            good.append(int(r))
        g = np.array(good, np.int64)
        cuts = np.flatnonzero(np.diff(rec.t_s[g]) > max_gap_s) + 1
        for part in np.split(g, cuts):
            if len(part) < 2:
                filtered["single-point pieces"] += len(part)
                continue
            call = next((rec.callsign[r] for r in part if rec.callsign[r]), "")
            pieces.append((ident, call, part))
    if not pieces:
        return AdsbImport([], t0_epoch_s or 0.0, n_read, skipped, filtered)
    t0 = t0_epoch_s if t0_epoch_s is not None else min(float(rec.t_s[p[0]]) for _, _, p in pieces)
    count: Counter[str] = Counter(call or ident for ident, call, _ in pieces)
    seen: Counter[str] = Counter()
    for ident, call, part in pieces:
        base = call or ident
        seen[base] += 1
        uid = base if count[base] == 1 else f"{base}-{seen[base]}"
        t = rec.t_s[part]
        ts = np.arange(t[0], t[-1], step_s)
        ts = np.append(ts, t[-1]) if t[-1] - ts[-1] > 1e-6 else ts
        x = np.interp(ts, t, xy[part, 0])
        y = np.interp(ts, t, xy[part, 1])
        z = np.maximum(np.interp(ts, t, rec.alt_m[part]), 0.0)
        lla = frame.to_lnglatalt(np.column_stack([x, y, z]))
        dist = float(np.linalg.norm(np.diff(np.column_stack([x, y, z]), axis=0), axis=1).sum())
        start = float(ts[0] - t0)
        entries.append(
            {
                "uid": uid,
                "startTime": round(max(start, 0.0), 3),
                "speed": round(max(dist / float(ts[-1] - ts[0]), 0.1), 3),
                "times": [round(float(v - ts[0]), 3) for v in ts],
                "waypoints": [
                    {
                        "lng": round(float(a), 7),
                        "lat": round(float(b), 7),
                        "alt": round(float(c), 1),
                    }
                    for a, b, c in lla
                ],
            }
        )
    entries.sort(key=lambda e: (e["startTime"], e["uid"]))
    return AdsbImport(entries, t0, n_read, skipped, filtered)
