"""Flown tracks out, for GIS and other viewers: GeoJSON, KML, CZML and CSV.

The input is the event log ``aatc run`` writes (``events.json``): per
scenario, a frame per tick with every drone's position and state and every
manned aircraft's position.  Each drone and each manned aircraft becomes
one track: its positions with their times, from its first frame in the air
to its last (a drone before its start or after landing is where it stands).

Times in the log are seconds from the scenario's start; the formats that
want calendar times (KML ``when``, CZML) count them from ``start`` (an
ISO-8601 UTC time, 2000-01-01T00:00:00Z unless given).  No-fly zones go out
too, as polygons with their altitude band where the format has one (KML
extruded polygons, CZML ``height``/``extrudedHeight``).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

__all__ = ["DEFAULT_START", "ExportError", "Track", "to_csv", "to_czml", "to_geojson", "to_kml",
           "tracks_from_log"]  # fmt: skip

DEFAULT_START = "2000-01-01T00:00:00Z"
EXPORT_FORMATS = ("geojson", "kml", "czml", "csv")


class ExportError(ValueError):
    """The input is not an event log that can be exported."""


@dataclass(frozen=True)
class Track:
    scenario: str
    uid: str
    kind: str  # "drone" or "manned"
    t_s: np.ndarray  # (N,)
    lla: np.ndarray  # (N, 3) lng, lat, alt (m)
    state: tuple[str, ...]  # per point; "" for manned aircraft


@dataclass(frozen=True)
class Zone:
    scenario: str
    name: str
    rings: list[list[list[float]]]
    lower_m: float | None
    upper_m: float | None


def _scenarios(doc: Any) -> list[dict[str, Any]]:
    if isinstance(doc, dict) and isinstance(doc.get("scenarios"), list):
        return doc["scenarios"]
    raise ExportError("not an event log: want the events.json that `aatc run` writes")


def tracks_from_log(doc: Any) -> tuple[list[Track], list[Zone]]:
    """Every drone and manned track of every scenario in an event log, and its zones."""
    tracks: list[Track] = []
    zones: list[Zone] = []
    for i, sc in enumerate(_scenarios(doc)):
        name = str(sc.get("name", f"scenario {i}"))
        frames = sc.get("frames")
        if not isinstance(frames, list) or not frames:
            raise ExportError(f"scenarios[{i}] ({name!r}): no frames (run without frames?)")
        uids = [str(d.get("uid")) for d in sc.get("drones", [])]
        manned = [str(u) for u in sc.get("manned", [])]
        states = list(sc.get("state_names", []))
        t = np.array([float(f["t"]) for f in frames])
        try:
            pos = np.array([f["drones"] for f in frames], dtype=float).reshape(len(frames), -1, 6)
            st = np.array([f.get("state", [0] * len(uids)) for f in frames], dtype=int)
        except (KeyError, ValueError, TypeError) as exc:
            raise ExportError(f"scenarios[{i}] ({name!r}): bad frames: {exc}") from None
        if pos.shape[1] != len(uids):
            raise ExportError(f"scenarios[{i}] ({name!r}): frames and drones disagree")
        for k, uid in enumerate(uids):
            names = [states[s] if 0 <= s < len(states) else str(s) for s in st[:, k]]
            keep = _moving(pos[:, k, :3], names)
            tracks.append(
                Track(
                    name,
                    uid,
                    "drone",
                    t[keep],
                    pos[keep, k, :3],
                    tuple(n for n, m in zip(names, keep, strict=True) if m),
                )
            )
        for k, uid in enumerate(manned):
            rows = [(tt, f["manned"][k]) for tt, f in zip(t, frames, strict=True)
                    if f.get("manned") and f["manned"][k] is not None]  # fmt: skip
            if rows:
                tracks.append(Track(name, uid, "manned", np.array([r[0] for r in rows]),
                                    np.array([r[1] for r in rows], dtype=float),
                                    ("",) * len(rows)))  # fmt: skip
        for z in sc.get("scenario", {}).get("noFlyZones", []):
            p = z.get("properties", {})
            g = z.get("geometry", {})
            polys = [g["coordinates"]] if g.get("type") == "Polygon" else g.get("coordinates", [])
            for rings in polys:
                zones.append(Zone(name, str(p.get("name", "")), rings, p.get("lowerM"),
                                  p.get("upperM")))  # fmt: skip
    return tracks, zones


def _moving(xyz: np.ndarray, states: list[str]) -> np.ndarray:
    """Frames worth writing: drop the repeats before the first change (of position or
    state) and after the last (a drone waiting for its start time, or landed)."""
    n = len(xyz)
    if n < 2:
        return np.ones(n, bool)
    st = np.array(states)
    moved = np.flatnonzero(
        np.any(np.abs(np.diff(xyz, axis=0)) > 1e-9, axis=1) | (st[1:] != st[:-1])
    )
    keep = np.zeros(n, bool)
    if not len(moved):
        keep[[0, -1]] = True
        return keep
    keep[moved[0] : moved[-1] + 2] = True
    return keep


def _when(start: datetime, t: float) -> str:
    return (start + timedelta(seconds=float(t))).isoformat().replace("+00:00", "Z")


def parse_start(text: str) -> datetime:
    try:
        d = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise ExportError(f"--start: not an ISO-8601 time: {text!r}") from None
    return d if d.tzinfo else d.replace(tzinfo=UTC)


def to_geojson(tracks: list[Track], zones: list[Zone], start: datetime) -> dict[str, Any]:
    """A FeatureCollection: a LineString [lng, lat, alt] per track with ``times`` (seconds)
    and ``whens`` (ISO) per vertex, and a Polygon per zone."""
    feats: list[dict[str, Any]] = []
    for tr in tracks:
        feats.append({"type": "Feature", "properties": {
            "scenario": tr.scenario, "uid": tr.uid, "kind": tr.kind,
            "times": [round(float(t), 3) for t in tr.t_s],
            "whens": [_when(start, t) for t in tr.t_s],
            **({"states": list(tr.state)} if tr.kind == "drone" else {}),
        }, "geometry": {"type": "LineString" if len(tr.t_s) > 1 else "Point",
                        "coordinates": _coords(tr.lla) if len(tr.t_s) > 1 else
                        _coords(tr.lla)[0]}})  # fmt: skip
    for z in zones:
        props = {"scenario": z.scenario, "name": z.name, "kind": "noFlyZone"}
        props.update(
            {k: v for k, v in (("lowerM", z.lower_m), ("upperM", z.upper_m)) if v is not None}
        )
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "Polygon", "coordinates": z.rings}})  # fmt: skip
    return {"type": "FeatureCollection", "features": feats}


def _coords(lla: np.ndarray) -> list[list[float]]:
    return [[round(float(a), 7), round(float(b), 7), round(float(c), 2)] for a, b, c in lla]


def to_csv(tracks: list[Track], start: datetime) -> str:
    """One row per track point: scenario, uid, kind, t (s), time (ISO), lng, lat, alt, state."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "uid", "kind", "t", "time", "lng", "lat", "alt_m", "state"])
    for tr in tracks:
        for t, (a, b, c), s in zip(tr.t_s, tr.lla, tr.state, strict=True):
            w.writerow([tr.scenario, tr.uid, tr.kind, f"{t:.3f}", _when(start, t), f"{a:.7f}",
                        f"{b:.7f}", f"{c:.2f}", s])  # fmt: skip
    return buf.getvalue()


def to_kml(tracks: list[Track], zones: list[Zone], start: datetime) -> str:
    """A KML document: a ``gx:Track`` per track (plays in Google Earth's time slider) and an
    extruded polygon per zone (absolute altitudes; a zone from the ground is clamped)."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2">',
           "<Document><name>AATC tracks</name>"]  # fmt: skip
    for tr in tracks:
        whens = "".join(f"<when>{_when(start, t)}</when>" for t in tr.t_s)
        coords = "".join(f"<gx:coord>{a:.7f} {b:.7f} {c:.2f}</gx:coord>" for a, b, c in tr.lla)
        out.append(
            f"<Placemark><name>{escape(tr.uid)}</name><description>{escape(tr.kind)} in "
            f"{escape(tr.scenario)}</description><gx:Track><altitudeMode>absolute</altitudeMode>"
            f"{whens}{coords}</gx:Track></Placemark>"
        )
    for z in zones:
        top = z.upper_m if z.upper_m is not None else 10_000.0
        lower = z.lower_m or 0.0
        rings = []
        for k, r in enumerate(z.rings):
            tag = "outerBoundaryIs" if k == 0 else "innerBoundaryIs"
            c = " ".join(f"{p[0]:.7f},{p[1]:.7f},{top:.1f}" for p in r)
            rings.append(f"<{tag}><LinearRing><coordinates>{c}</coordinates></LinearRing></{tag}>")
        out.append(
            f"<Placemark><name>{escape(z.name)}</name><description>no-fly zone "
            f"{lower:g}..{'UNL' if z.upper_m is None else f'{top:g}'} m</description>"
            f"<Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode>{''.join(rings)}"
            "</Polygon></Placemark>"
        )
    out.append("</Document></kml>")
    return "\n".join(out) + "\n"


def to_czml(tracks: list[Track], zones: list[Zone], start: datetime) -> list[dict[str, Any]]:
    """CZML packets: a document with the clock over the whole run, a moving point with its
    path per track (sampled positions, linear between them) and a polygon per zone."""
    if not tracks:
        raise ExportError("no track to export")
    t0 = min(float(tr.t_s[0]) for tr in tracks)
    t1 = max(float(tr.t_s[-1]) for tr in tracks)
    interval = f"{_when(start, t0)}/{_when(start, t1)}"
    doc: list[dict[str, Any]] = [{
        "id": "document", "name": "AATC tracks", "version": "1.0",
        "clock": {"interval": interval, "currentTime": _when(start, t0), "multiplier": 10,
                  "range": "LOOP_STOP", "step": "SYSTEM_CLOCK_MULTIPLIER"},
    }]  # fmt: skip
    colours = {"drone": [0, 160, 255, 255], "manned": [255, 80, 0, 255]}
    for tr in tracks:
        samples: list[float] = []
        for t, (a, b, c) in zip(tr.t_s, tr.lla, strict=True):
            samples += [round(float(t - t0), 3), round(float(a), 7), round(float(b), 7),
                        round(float(c), 2)]  # fmt: skip
        doc.append({
            "id": f"{tr.scenario}/{tr.kind}/{tr.uid}", "name": tr.uid,
            "availability": f"{_when(start, tr.t_s[0])}/{_when(start, tr.t_s[-1])}",
            "position": {"epoch": _when(start, t0), "cartographicDegrees": samples,
                         "interpolationAlgorithm": "LINEAR"},
            "point": {"pixelSize": 6 if tr.kind == "drone" else 10,
                      "color": {"rgba": colours[tr.kind]}},
            "path": {"width": 1, "leadTime": 0, "trailTime": 60,
                     "material": {"solidColor": {"color": {"rgba": colours[tr.kind]}}}},
        })  # fmt: skip
    for k, z in enumerate(zones):
        flat = [v for p in z.rings[0] for v in (round(float(p[0]), 7), round(float(p[1]), 7), 0.0)]
        poly: dict[str, Any] = {
            "positions": {"cartographicDegrees": flat},
            "height": float(z.lower_m or 0.0),
            "extrudedHeight": float(z.upper_m if z.upper_m is not None else 10_000.0),
            "material": {"solidColor": {"color": {"rgba": [255, 0, 0, 80]}}},
            "outline": True,
        }
        if len(z.rings) > 1:
            poly["holes"] = {"cartographicDegrees": [
                [v for p in h for v in (round(float(p[0]), 7), round(float(p[1]), 7), 0.0)]
                for h in z.rings[1:]]}  # fmt: skip
        doc.append({"id": f"{z.scenario}/zone/{k}", "name": z.name, "polygon": poly})
    return doc


def export_log(doc: Any, fmt: str, start: str = DEFAULT_START) -> str:
    """An event log as the text of ``fmt`` (one of geojson, kml, czml, csv)."""
    when = parse_start(start)
    tracks, zones = tracks_from_log(doc)
    if fmt == "geojson":
        return json.dumps(to_geojson(tracks, zones, when)) + "\n"
    if fmt == "kml":
        return to_kml(tracks, zones, when)
    if fmt == "czml":
        return json.dumps(to_czml(tracks, zones, when)) + "\n"
    if fmt == "csv":
        return to_csv(tracks, when)
    raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(EXPORT_FORMATS)}")
