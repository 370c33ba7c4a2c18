"""SBS-1 / BaseStation text: what dump1090, readsb and most receivers serve on port 30003.

One message a line, comma-separated, 22 fields: ``MSG``, transmission type
(1-8), session, aircraft and flight ids, hex ident (the ICAO 24-bit
address), date and time generated, date and time logged, callsign,
altitude (ft, pressure), ground speed (kt), track (deg), latitude,
longitude, vertical rate (ft/min), squawk and four flags.

What is used: type 3 (airborne position: altitude, latitude, longitude),
type 4 (velocity: ground speed, track, vertical rate, kept per aircraft and
attached to its next positions), type 1 (callsign, kept per aircraft) and
types 2 (surface position), 5, 6 and 7 (altitude only; kept as the aircraft's
altitude for a later position without one).  Other lines (``SEL``, ``ID``,
``AIR``, ``STA``, ``CLK``) carry no position and are counted, not read.
Times are the "generated" date and time, read as UTC (what dump1090 and
readsb write; a BaseStation PC writes local time, so set it to UTC).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime

__all__ = ["Report", "SbsDecoder", "format_sbs", "read_sbs"]


@dataclass(frozen=True)
class Report:
    """One aircraft position with its latest known velocity (NaN where unknown)."""

    t_s: float  # epoch seconds
    icao24: str
    callsign: str
    lng: float
    lat: float
    alt_ft: float
    gs_kt: float = math.nan
    track_deg: float = math.nan
    vrate_fpm: float = math.nan

    def as_record(self) -> dict[str, object]:
        """The field names the ADS-B importer reads (``aatc.scenario.adsb``)."""
        return {
            "timestamp": self.t_s, "icao24": self.icao24, "callsign": self.callsign,
            "latitude": self.lat, "longitude": self.lng, "altitude": self.alt_ft,
        }  # fmt: skip


@dataclass
class _Aircraft:
    callsign: str = ""
    alt_ft: float = math.nan
    gs_kt: float = math.nan
    track_deg: float = math.nan
    vrate_fpm: float = math.nan


def _opt(v: str) -> float:
    v = v.strip()
    if not v:
        return math.nan
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"not finite: {v!r}")
    return x


def _time(date: str, clock: str) -> float:
    t = datetime.strptime(f"{date.strip()} {clock.strip()}", "%Y/%m/%d %H:%M:%S.%f")
    return t.replace(tzinfo=UTC).timestamp()


@dataclass
class SbsDecoder:
    """Line by line SBS decoding with the per-aircraft state the format spreads
    over several message types (callsign, altitude, velocity)."""

    aircraft: dict[str, _Aircraft] = field(default_factory=dict)
    #: Lines read, by what they were: "position", "velocity", "ignored SEL"...
    counts: Counter[str] = field(default_factory=Counter)

    def feed(self, line: str) -> Report | None:
        """One line -> a position report, or None (not a position, or state only).

        Raises ValueError naming the field for a malformed MSG line."""
        f = line.strip().split(",")
        if not f or not f[0]:
            return None
        kind = f[0].strip().upper()
        if kind != "MSG":
            self.counts[f"{kind} lines (no position)"] += 1
            return None
        if len(f) < 17:
            raise ValueError(f"an MSG line needs at least 17 fields, got {len(f)}")
        try:
            tt = int(f[1])
        except ValueError:
            raise ValueError(f"transmission type: want 1..8, got {f[1]!r}") from None
        ident = f[4].strip().lower()
        if not ident:
            raise ValueError("hex ident (field 5) is empty")
        ac = self.aircraft.setdefault(ident, _Aircraft())
        try:
            alt = _opt(f[11])
            gs, trk, lat, lng, vr = (_opt(f[k]) for k in (12, 13, 14, 15, 16))
        except ValueError as exc:
            raise ValueError(f"{ident}: bad number: {exc}") from None
        if f[10].strip():
            ac.callsign = f[10].strip()
        if math.isfinite(alt):
            ac.alt_ft = alt
        if tt == 4:
            ac.gs_kt, ac.track_deg, ac.vrate_fpm = gs, trk, vr
            self.counts["velocity messages"] += 1
            return None
        if tt not in (2, 3) or not (math.isfinite(lat) and math.isfinite(lng)):
            self.counts[f"MSG,{tt} messages (no position)"] += 1
            return None
        if abs(lat) > 90 or abs(lng) > 180:
            raise ValueError(f"{ident}: latitude/longitude out of range ({lat}, {lng})")
        try:
            t = _time(f[6] or f[8], f[7] or f[9])
        except ValueError:
            raise ValueError(
                f"{ident}: date/time generated: want YYYY/MM/DD HH:MM:SS.fff, got {f[6]!r} {f[7]!r}"
            ) from None
        if not math.isfinite(ac.alt_ft):
            self.counts["positions before any altitude"] += 1
            return None
        self.counts["position messages"] += 1
        return Report(t, ident, ac.callsign, lng, lat, ac.alt_ft, ac.gs_kt, ac.track_deg,
                      ac.vrate_fpm)  # fmt: skip


def read_sbs(lines: Iterable[str], skipped: list[str]) -> tuple[list[Report], Counter[str]]:
    """Every position report of SBS text; a malformed line is skipped with its number."""
    dec = SbsDecoder()
    out: list[Report] = []
    for n, line in enumerate(lines, start=1):
        try:
            r = dec.feed(line)
        except ValueError as exc:
            skipped.append(f"line {n}: {exc}")
            continue
        if r is not None:
            out.append(r)
    return out, dec.counts


def _sbs_time(t_s: float) -> tuple[str, str]:
    d = datetime.fromtimestamp(t_s, UTC)
    return d.strftime("%Y/%m/%d"), d.strftime("%H:%M:%S.") + f"{d.microsecond // 1000:03d}"


def format_sbs(r: Report) -> Iterator[str]:
    """The SBS lines a receiver would send for one report: an identification (when
    there is a callsign), a velocity (when known) and the airborne position."""
    date, clock = _sbs_time(r.t_s)
    head = f"1,1,{r.icao24.upper()},1,{date},{clock},{date},{clock}"

    def num(x: float, fmt: str) -> str:
        return format(x, fmt) if math.isfinite(x) else ""

    if r.callsign:
        yield f"MSG,1,{head},{r.callsign},,,,,,,,,,,"
    if math.isfinite(r.gs_kt) and math.isfinite(r.track_deg):
        yield (
            f"MSG,4,{head},,,{num(r.gs_kt, '.0f')},{num(r.track_deg, '.1f')},,,"
            f"{num(r.vrate_fpm, '.0f')},,,,,"
        )
    yield f"MSG,3,{head},,{num(r.alt_ft, '.0f')},,,{r.lat:.5f},{r.lng:.5f},,,,,,0"
