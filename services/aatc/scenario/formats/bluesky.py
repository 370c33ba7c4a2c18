"""BlueSky scenario files (``.scn``): a scenario out, to fly the same case there; traffic in.

A ``.scn`` line is ``HH:MM:SS.hh>COMMAND args`` (arguments separated by
commas or spaces).  BlueSky counts altitudes in feet (``FL`` for levels) and
speeds in knots, so metres and m/s are converted.

**Out** (:func:`scenario_to_scn`): per drone and manned aircraft, at its
start time, ``CRE`` (its first waypoint, heading towards the next, altitude,
speed), an ``ADDWPT`` per further waypoint with its altitude and speed, and
``LNAV``/``VNAV`` on.  Every drone ends with a ``DEST`` at its last goal so
that it stops there; a manned track just flies off its last waypoint, as
in AATC.  No-fly zones become ``POLYALT`` areas with their band (a zone with
no ceiling gets 60,000 ft); holes cannot be drawn in BlueSky and are noted
in an ``ECHO``.  Drones fly at ``drone_speed_mps`` (AATC's drone limit);
manned aircraft at the speed of each leg.

**In** (:func:`read_scn`): ``CRE`` makes an aircraft at its time and position;
``ADDWPT`` with a latitude and longitude, and ``DEST`` with them, add its
waypoints (with their altitude and speed when given); ``ALT`` and ``SPD``
before any waypoint set the altitude and speed of the ones that follow;
``DEL`` ends it.  Each becomes a ``mannedAviation`` entry flown at the
mean of its speeds.  Named waypoints, airports and navaids (which need
BlueSky's navigation database) are skipped with a message naming the line;
every other command is counted and left out.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from aatc.geo.frame import LocalFrame
from aatc.scenario.model import Scenario, Waypoint

__all__ = ["BlueskyError", "ScnImport", "read_scn", "scenario_to_scn"]

FT_M = 0.3048
KT_MPS = 1852.0 / 3600.0
#: BlueSky areas need a top: a zone with no ceiling is drawn up to this (ft).
UNLIMITED_FT = 60_000


class BlueskyError(ValueError):
    """The text is not a BlueSky scenario."""


def _stamp(t: float) -> str:
    h, rem = divmod(max(t, 0.0), 3600.0)
    m, s = divmod(rem, 60.0)
    return f"{int(h):02d}:{int(m):02d}:{s:05.2f}"


def _heading(a: Waypoint, b: Waypoint) -> float:
    frame = LocalFrame.around(a.lng, a.lat)
    dx, dy = frame.xy(b.lng, b.lat)
    return (math.degrees(math.atan2(dx, dy)) + 360.0) % 360.0 if dx or dy else 0.0


def _ident(uid: str) -> str:
    # BlueSky callsigns are one word: no spaces or commas.
    return re.sub(r"[^A-Za-z0-9_-]", "_", uid) or "AC"


def _leg_speeds(
    wps: tuple[Waypoint, ...], times: tuple[float, ...] | None, speed: float
) -> list[float]:
    if not times:
        return [speed] * (len(wps) - 1)
    frame = LocalFrame.around(wps[0].lng, wps[0].lat)
    out = []
    for k in range(len(wps) - 1):
        a = frame.to_local(wps[k].lng, wps[k].lat, wps[k].alt)
        b = frame.to_local(wps[k + 1].lng, wps[k + 1].lat, wps[k + 1].alt)
        dt = times[k + 1] - times[k]
        out.append(float(((b - a) ** 2).sum() ** 0.5) / dt if dt > 0 else speed)
    return out


def scenario_to_scn(
    sc: Scenario, drone_type: str = "M600", manned_type: str = "C172",
    drone_speed_mps: float = 5.0,
) -> str:  # fmt: skip
    """The BlueSky ``.scn`` text of a scenario (see the module docstring)."""
    lines: list[tuple[float, str]] = []
    lng, lat = sc.reference_lnglat()
    lines.append((0.0, f"ECHO AATC scenario {sc.name}"))
    lines.append((0.0, f"PAN {lat:.6f},{lng:.6f}"))
    for k, z in enumerate(sc.no_fly_zones):
        top = z.upper_m / FT_M if z.upper_m is not None else UNLIMITED_FT
        bottom = (z.lower_m or 0.0) / FT_M
        pts = ",".join(f"{y:.6f},{x:.6f}" for x, y in z.exterior[:-1])
        name = _ident(f"NFZ{k}_{z.name}")[:40]
        lines.append((0.0, f"POLYALT {name},{top:.0f},{bottom:.0f},{pts}"))
        if z.holes:
            lines.append((0.0, f"ECHO {name}: {len(z.holes)} hole(s) not drawn (BlueSky has none)"))
    movers: list[tuple[str, str, float, tuple[Waypoint, ...], list[float], bool]] = []
    for d in sc.drones:
        movers.append((d.uid, drone_type, d.start_time_s, d.waypoints,
                       [drone_speed_mps] * (len(d.waypoints) - 1), True))  # fmt: skip
    for m in sc.manned:
        movers.append((m.uid, manned_type, m.start_time_s, m.waypoints,
                       _leg_speeds(m.waypoints, m.times_s, m.speed_mps), False))  # fmt: skip
    for uid, actype, t, wps, speeds, stops in movers:
        acid = _ident(uid)
        w0 = wps[0]
        hdg = _heading(w0, wps[1]) if len(wps) > 1 else 0.0
        spd = (speeds[0] if speeds else drone_speed_mps) / KT_MPS
        lines.append((t, f"CRE {acid},{actype},{w0.lat:.7f},{w0.lng:.7f},{hdg:.1f},"
                         f"{w0.alt / FT_M:.0f},{spd:.1f}"))  # fmt: skip
        goals = wps[1:]
        for k, w in enumerate(goals):
            kt = speeds[k] / KT_MPS
            if stops and k == len(goals) - 1:
                lines.append((t, f"DEST {acid},{w.lat:.7f},{w.lng:.7f}"))
            else:
                lines.append(
                    (t, f"ADDWPT {acid},{w.lat:.7f},{w.lng:.7f},{w.alt / FT_M:.0f},{kt:.1f}")
                )
        if goals:
            lines.append((t, f"LNAV {acid},ON"))
            lines.append((t, f"VNAV {acid},ON"))
    lines.sort(key=lambda x: x[0])  # stable: each aircraft's commands stay in order
    return "".join(f"{_stamp(t)}>{cmd}\n" for t, cmd in lines)


# ------------------------------------------------------------------------------------------
# in


@dataclass
class _Aircraft:
    uid: str
    start_s: float
    line: int
    points: list[dict[str, float]] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    alt_ft: float = 0.0
    spd_kt: float | None = None
    done: bool = False


@dataclass
class ScnImport:
    entries: list[dict[str, Any]]
    skipped: list[str]
    #: Commands read but not used (they are not traffic), by command.
    ignored: Counter[str]
    lines: int

    def summary(self) -> str:
        ign = ", ".join(f"{v} {k}" for k, v in sorted(self.ignored.items())) or "none"
        return (
            f"{self.lines} command line(s) read; {len(self.entries)} aircraft written; "
            f"commands left out: {ign}; {len(self.skipped)} skipped as bad"
        )


_TIME = re.compile(r"^\s*(?:(\d+):)?(\d+):(\d+(?:\.\d*)?)\s*$")


def _time_s(text: str) -> float:
    m = _TIME.match(text)
    if not m:
        raise ValueError(f"bad time {text!r} (want HH:MM:SS.hh)")
    return int(m[1] or 0) * 3600 + int(m[2]) * 60 + float(m[3])


def _alt_ft(text: str) -> float:
    t = text.strip().upper()
    if t.startswith("FL"):
        return float(t[2:]) * 100.0
    return float(t)


def _latlon(lat: str, lon: str) -> tuple[float, float]:
    a, b = float(lat), float(lon)
    if abs(a) > 90 or abs(b) > 180:
        raise ValueError(f"position out of range: {lat}, {lon}")
    return a, b


def _speed_kt(text: str) -> float:
    x = float(text)
    if x <= 0:
        raise ValueError(f"bad speed {text!r}")
    # A BlueSky speed below 1 is a Mach number: at low level about 661 kt per Mach.
    return x * 661.5 if x < 1 else x


def read_scn(text: str) -> ScnImport:
    """The traffic of a BlueSky scenario as ``mannedAviation`` entries."""
    aircraft: dict[str, _Aircraft] = {}
    skipped: list[str] = []
    ignored: Counter[str] = Counter()
    n = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if ">" not in line:
            raise BlueskyError(f"line {lineno}: not a BlueSky command line (want HH:MM:SS.hh>CMD)")
        stamp, _, cmd = line.partition(">")
        n += 1
        try:
            t = _time_s(stamp)
            words = [w for w in re.split(r"[,\s]+", cmd.strip()) if w]
            if not words:
                continue
            op, args = words[0].upper(), words[1:]
            if op == "CRE":
                if len(args) < 6:
                    raise ValueError("CRE needs acid,type,lat,lon,hdg,alt[,spd]")
                lat, lon = _latlon(args[2], args[3])
                ac = _Aircraft(args[0].upper(), t, lineno, alt_ft=_alt_ft(args[5]))
                if len(args) > 6:
                    ac.spd_kt = _speed_kt(args[6])
                ac.points.append({"lat": lat, "lng": lon, "alt": ac.alt_ft})
                aircraft[ac.uid] = ac
                continue
            if op not in ("ADDWPT", "DEST", "ALT", "SPD", "DEL"):
                ignored[op] += 1
                continue
            if not args or args[0].upper() not in aircraft:
                raise ValueError(f"{op} for an aircraft not created: {args[:1]}")
            ac = aircraft[args[0].upper()]
            if op == "DEL":
                ac.done = True
            elif op == "ALT":
                ac.alt_ft = _alt_ft(args[1])
            elif op == "SPD":
                ac.spd_kt = _speed_kt(args[1])
            else:
                if ac.done:
                    raise ValueError(f"{op} after {ac.uid} reached its DEST or was deleted")
                if len(args) < 3:
                    raise ValueError(
                        f"{op} {args[1] if len(args) > 1 else ''}: a named waypoint "
                        "needs BlueSky's navigation database; give lat,lon"
                    )
                try:
                    lat, lon = _latlon(args[1], args[2])
                except ValueError:
                    raise ValueError(
                        f"{op} {args[1]}: a named waypoint needs BlueSky's navigation "
                        "database; give lat,lon"
                    ) from None
                alt = _alt_ft(args[3]) if len(args) > 3 and op == "ADDWPT" else ac.alt_ft
                if len(args) > 4 and op == "ADDWPT":
                    ac.speeds.append(_speed_kt(args[4]))
                elif ac.spd_kt is not None:
                    ac.speeds.append(ac.spd_kt)
                ac.points.append({"lat": lat, "lng": lon, "alt": alt})
                if op == "DEST":
                    ac.done = True
        except (ValueError, IndexError) as exc:
            skipped.append(f"line {lineno}: {exc}")
    entries = []
    for ac in aircraft.values():
        if len(ac.points) < 2:
            skipped.append(f"line {ac.line}: {ac.uid}: no waypoint with a position after CRE")
            continue
        speeds = ac.speeds or ([ac.spd_kt] if ac.spd_kt else [])
        if not speeds:
            skipped.append(f"line {ac.line}: {ac.uid}: no speed (CRE, SPD or ADDWPT)")
            continue
        entries.append({
            "uid": ac.uid, "startTime": round(ac.start_s, 3),
            "speed": round(sum(speeds) / len(speeds) * KT_MPS, 3),
            "waypoints": [{"lng": round(p["lng"], 7), "lat": round(p["lat"], 7),
                           "alt": round(max(p["alt"], 0.0) * FT_M, 1)} for p in ac.points],
        })  # fmt: skip
    return ScnImport(entries, skipped, ignored, n)
