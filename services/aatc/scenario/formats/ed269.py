"""EUROCAE ED-269 and ED-318 UAS geographical zones (the EU's drone geofences).

**ED-269** is a JSON object whose ``features`` are zones (not GeoJSON
Features): each has a ``name``, ``identifier``, ``restriction``,
``applicability`` and a list ``geometry`` of parts, each part a
``horizontalProjection`` (a GeoJSON-like Polygon, or a ``Circle`` with
``center`` [lng, lat] and ``radius``) with ``lowerLimit``/``upperLimit`` in
``uomDimensions`` (M or FT) above ``lower``/``upperVerticalReference`` (AGL,
AMSL, WGS84).

**ED-318**, its successor, is a GeoJSON FeatureCollection whose geometries
carry their band in a ``layer`` (``lower``, ``upper``, ``lowerReference``,
``upperReference``, ``uom``), a circle being a Point with an ``extent``
(``subType`` Circle, ``radius``); the zone's times are in
``limitedApplicability``.

Each part becomes one volume.  What is kept, and how:

* the type from ``restriction``: PROHIBITED -> P, REQ_AUTHORISATION -> R,
  CONDITIONAL -> COND, NO_RESTRICTION -> INFO (only P and R are no-fly zones
  by default; ``--types`` chooses);
* limits as text in metres with the datum (``120 M AGL``); a WGS84 (ellipsoid)
  height is read as AMSL and the original reference kept in the properties,
  since the scenario has no geoid model (the two differ by the local geoid
  height, tens of metres);
* circles as polygons whose chords stay within 1 m of the circle;
* applicability: ``startTime``/``endTime`` (ISO-8601 UTC) spanning every
  window given; weekly ``schedule`` entries are kept verbatim as
  ``applicability`` (not applied);
* ``identifier``, ``country``, ``restriction``, ``reason``, ``message`` as
  properties.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from datetime import UTC, datetime
from typing import Any

from aatc.geo.curves import circle_points
from aatc.scenario.airspace import AirspaceError, Volume, parse_altitude

__all__ = ["read_ed269", "read_ed318", "sniff_json"]

#: The issue's promise: a circle's polygon within 1 m of the circle.
CIRCLE_TOLERANCE_M = 1.0
_TYPES = {"PROHIBITED": "P", "REQ_AUTHORISATION": "R", "CONDITIONAL": "COND",
          "NO_RESTRICTION": "INFO"}  # fmt: skip
_KEEP = ("identifier", "country", "restriction", "reason", "otherReasonInfo", "message",
         "region", "variant")  # fmt: skip

Ring = tuple[tuple[float, float], ...]


def sniff_json(text: str) -> str:
    """``ed269``, ``ed318`` or ``geojson``: which airspace JSON this is."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        return "geojson"  # its reader reports the JSON error
    feats = doc.get("features") if isinstance(doc, dict) else None
    first = feats[0] if isinstance(feats, list) and feats else None
    if not isinstance(first, dict):
        return "geojson"
    if isinstance(first.get("geometry"), list):
        return "ed269"
    geom = first.get("geometry")
    props = first.get("properties")
    if isinstance(geom, dict) and (
        "layer" in geom
        or "extent" in geom
        or any("layer" in g for g in geom.get("geometries", []) if isinstance(g, dict))
    ):
        return "ed318"
    if isinstance(props, dict) and ("limitedApplicability" in props or "zoneAuthority" in props):
        return "ed318"
    return "geojson"


def _load(text: str, what: str) -> list[Any]:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AirspaceError(f"not JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        raise AirspaceError(f"not {what}: want an object with a 'features' array")
    return feats


def _limit(value: object, uom: str, ref: object, which: str) -> str:
    """One limit as parse_altitude text, metres with its datum."""
    if value is None:
        return "SFC" if which == "lower" else "UNL"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{which} limit: want a number, got {value!r}")
    unit = str(uom).upper()
    if unit not in ("M", "FT"):
        raise ValueError(f"uom: want M or FT, got {uom!r}")
    metres = float(value) * (0.3048 if unit == "FT" else 1.0)
    datum = str(ref or "AMSL").upper()
    if datum not in ("AGL", "AMSL", "WGS84"):
        raise ValueError(f"{which} vertical reference: want AGL, AMSL or WGS84, got {ref!r}")
    if datum == "AGL" and metres == 0:
        return "SFC"
    text = f"{metres:g} M {'AGL' if datum == 'AGL' else 'AMSL'}"
    parse_altitude(text, upper=which == "upper")
    return text


def _circle(centre: object, radius: object, uom: str, tol_m: float) -> Ring:
    if (
        not isinstance(centre, list | tuple)
        or len(centre) < 2
        or not all(isinstance(c, int | float) for c in centre[:2])
    ):
        raise ValueError(f"circle centre: want [lng, lat], got {centre!r}")
    if isinstance(radius, bool) or not isinstance(radius, int | float) or not radius > 0:
        raise ValueError(f"circle radius: want a positive number, got {radius!r}")
    r_m = float(radius) * (0.3048 if str(uom).upper() == "FT" else 1.0)
    pts = circle_points((float(centre[0]), float(centre[1])), r_m, min(tol_m, CIRCLE_TOLERANCE_M))
    return tuple((float(x), float(y)) for x, y in pts.tolist())


def _ring(coords: object, what: str) -> Ring:
    if not isinstance(coords, list):
        raise ValueError(f"{what}: want an array of positions")
    ring = tuple((float(p[0]), float(p[1])) for p in coords)
    if len(ring) < 4 or ring[0] != ring[-1]:
        raise ValueError(f"{what}: a closed ring of at least 4 positions is needed")
    return ring


def _polygons(geom: dict[str, Any], what: str) -> list[tuple[Ring, tuple[Ring, ...]]]:
    gtype = geom.get("type")
    coords = geom.get("coordinates")
    if gtype == "Polygon":
        polys = [coords]
    elif gtype == "MultiPolygon" and isinstance(coords, list):
        polys = coords
    else:
        raise ValueError(f"{what}: want a Polygon, MultiPolygon or Circle, got {gtype!r}")
    out = []
    for k, p in enumerate(polys):
        if not isinstance(p, list) or not p:
            raise ValueError(f"{what}: polygon {k} has no rings")
        out.append(
            (_ring(p[0], f"{what} exterior"),
             tuple(_ring(h, f"{what} hole {j}") for j, h in enumerate(p[1:])))
        )  # fmt: skip
    return out


def _iso(v: object, what: str) -> datetime:
    try:
        t = datetime.fromisoformat(str(v).replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"{what}: not an ISO-8601 time: {v!r}") from None
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def _times(windows: object, what: str) -> dict[str, Any]:
    """startTime/endTime spanning the windows that have both (else nothing: permanent)."""
    if not isinstance(windows, list) or not windows:
        return {}
    starts, ends = [], []
    for k, w in enumerate(windows):
        if not isinstance(w, dict):
            raise ValueError(f"{what}[{k}]: want an object")
        if str(w.get("permanent", "NO")).upper() == "YES":
            return {"applicability": windows}
        if w.get("startDateTime") and w.get("endDateTime"):
            s = _iso(w["startDateTime"], f"{what}[{k}].startDateTime")
            e = _iso(w["endDateTime"], f"{what}[{k}].endDateTime")
            if e <= s:
                raise ValueError(f"{what}[{k}]: endDateTime is not after startDateTime")
            starts.append(s)
            ends.append(e)
    out: dict[str, Any] = {"applicability": windows}
    if starts:
        out["startTime"] = min(starts).astimezone(UTC).isoformat().replace("+00:00", "Z")
        out["endTime"] = max(ends).astimezone(UTC).isoformat().replace("+00:00", "Z")
    return out


def _zone_props(z: dict[str, Any], windows_key: str) -> tuple[str, str, dict[str, Any]]:
    name = str(z.get("name") or z.get("identifier") or "")
    restriction = str(z.get("restriction", "")).upper()
    extra = {k: z[k] for k in _KEEP if k in z}
    extra.update(_times(z.get(windows_key), windows_key))
    return name, _TYPES.get(restriction, restriction), extra


def read_ed269(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
    """Every part of every ED-269 zone as a volume (see the module docstring)."""
    out: list[Volume] = []
    for i, z in enumerate(_load(text, "ED-269")):
        label = f"features[{i}]"
        if not isinstance(z, dict) or not isinstance(z.get("geometry"), list):
            skipped.append(f"{label}: an ED-269 zone needs a 'geometry' array")
            continue
        label = f"features[{i}] ({z.get('name') or z.get('identifier') or ''!r})"
        try:
            name, vtype, extra = _zone_props(z, "applicability")
        except ValueError as exc:
            skipped.append(f"{label}: {exc}")
            continue
        parts = z["geometry"]
        for j, g in enumerate(parts):
            what = f"geometry[{j}]"
            try:
                if not isinstance(g, dict) or not isinstance(g.get("horizontalProjection"), dict):
                    raise ValueError(f"{what}: needs a horizontalProjection object")
                uom = str(g.get("uomDimensions", "M"))
                lower = _limit(g.get("lowerLimit"), uom, g.get("lowerVerticalReference"), "lower")
                upper = _limit(g.get("upperLimit"), uom, g.get("upperVerticalReference"), "upper")
                hp = g["horizontalProjection"]
                if hp.get("type") == "Circle":
                    polys = [(_circle(hp.get("center"), hp.get("radius"), uom, tol_m), ())]
                else:
                    polys = _polygons(hp, f"{what}.horizontalProjection")
            except (ValueError, TypeError, IndexError) as exc:
                skipped.append(f"{label}: {exc}")
                continue
            refs = {k: g[k] for k in ("lowerVerticalReference", "upperVerticalReference") if k in g}
            for k, (ring, holes) in enumerate(polys):
                n = len(parts) * len(polys)
                vname = name if n == 1 else f"{name} #{j * len(polys) + k + 1}"
                out.append(Volume(vname, vtype, lower, upper, ring, {**extra, **refs}, holes))
    return out


def _layered(
    geom: object, what: str, tol_m: float
) -> list[tuple[Ring, tuple[Ring, ...], str, str]]:
    """A LayeredGeoJSON geometry -> (exterior, holes, lower, upper) per polygon."""
    if not isinstance(geom, dict):
        raise ValueError(f"{what}: no geometry")
    if geom.get("type") == "GeometryCollection":
        parts = geom.get("geometries")
        if not isinstance(parts, list) or not parts:
            raise ValueError(f"{what}: an empty GeometryCollection")
        return [p for k, g in enumerate(parts) for p in _layered(g, f"{what}[{k}]", tol_m)]
    layer = geom.get("layer")
    if not isinstance(layer, dict):
        raise ValueError(f"{what}: no 'layer' (the vertical band)")
    uom = str(layer.get("uom", "m"))
    lower = _limit(layer.get("lower"), uom, layer.get("lowerReference"), "lower")
    upper = _limit(layer.get("upper"), uom, layer.get("upperReference"), "upper")
    if geom.get("type") == "Point":
        ext = geom.get("extent")
        if not isinstance(ext, dict) or str(ext.get("subType", "")).lower() != "circle":
            raise ValueError(f"{what}: a Point needs an extent of subType Circle")
        ring = _circle(geom.get("coordinates"), ext.get("radius"), uom, tol_m)
        return [(ring, (), lower, upper)]
    return [(r, h, lower, upper) for r, h in _polygons(geom, what)]


def read_ed318(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
    """Every layered polygon or circle of every ED-318 zone as a volume."""
    out: list[Volume] = []
    for i, f in enumerate(_load(text, "ED-318")):
        props = f.get("properties") if isinstance(f, dict) else None
        props = props if isinstance(props, dict) else {}
        label = f"features[{i}] ({props.get('name') or props.get('identifier') or ''!r})"
        try:
            if not isinstance(f, dict) or f.get("type") != "Feature":
                raise ValueError('must be a GeoJSON Feature ("type": "Feature")')
            name, vtype, extra = _zone_props(props, "limitedApplicability")
            parts = _layered(f.get("geometry"), "geometry", tol_m)
        except (ValueError, TypeError, IndexError) as exc:
            skipped.append(f"{label}: {exc}")
            continue
        for k, (ring, holes, lower, upper) in enumerate(parts):
            vname = name if len(parts) == 1 else f"{name} #{k + 1}"
            out.append(Volume(vname, vtype, lower, upper, ring, dict(extra), holes))
    return out
