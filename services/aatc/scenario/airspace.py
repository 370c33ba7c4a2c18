"""Published airspace in, no-fly zones out: YAIXM, OpenAIR, KML and GeoJSON readers.

Each reader turns a file into airspace *volumes* (a name, a type, lower and
upper limits, a lng/lat polygon); :func:`import_airspace` then keeps the
volumes of the wanted types that meet a bounding box and writes them as the
GeoJSON Features a scenario's ``noFlyZones`` holds (``docs/data.md``).

* Limits are converted to metres and keep their datum in ``properties``:
  ``lowerM``/``upperM`` (numbers; ``upperM`` is absent for an unlimited
  ceiling), ``lowerDatum``/``upperDatum`` (``SFC``, ``AGL``, ``AMSL`` or
  ``FL``) and the published text ``lower``/``upper``.  A flight level is its
  pressure altitude (``FL65`` = 6,500 ft = 1,981.2 m).
* Arcs and circles are densified by ``aatc.geo.curves`` so that no chord is
  farther than ``tolerance_m`` (2 m by default) from the true curve.
* Bad records never stop an import: a volume that cannot be read (an
  unparseable altitude, an unclosed ring, a broken arc...) is skipped with a
  message naming its index and name, and the counts are reported.  A file in
  the wrong format (or that is not the format asked for) is an
  :class:`AirspaceError`.

Pure functions over text: reading files is left to the command line.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.validation import explain_validity

from aatc.geo.curves import DEFAULT_TOLERANCE_M, arc_points, circle_points

__all__ = [
    "DEFAULT_NFZ_TYPES",
    "FORMATS",
    "AirspaceError",
    "AirspaceImport",
    "Volume",
    "import_airspace",
    "parse_altitude",
    "read_volumes",
]

FORMATS = ("geojson", "yaixm", "openair", "kml")
#: Airspace types that become no-fly zones unless ``types`` says otherwise: prohibited,
#: restricted and danger areas, aerodrome traffic zones and flight-restriction zones.
#: Controlled airspace (CTR, CTA, TMA) is controlled, not forbidden: not by default.
DEFAULT_NFZ_TYPES = ("P", "R", "D", "ATZ", "FRZ")

FT_M = 0.3048
NM_M = 1852.0


class AirspaceError(ValueError):
    """The file cannot be read as airspace at all (wrong format, not text, no volumes)."""


@dataclass(frozen=True)
class Volume:
    """One airspace volume: a polygon with limits, as published."""

    name: str
    type: str
    lower: str
    upper: str
    #: Exterior ring, lng/lat, closed.
    ring: tuple[tuple[float, float], ...]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class AirspaceImport:
    """What an import produced: the features, and what was left out and why."""

    features: list[dict[str, Any]]
    #: Volumes read from the file (after splitting multi-part volumes).
    read: int
    #: One line per record that could not be read, naming its index and name.
    skipped: list[str]
    #: Volumes of a type not asked for, by type.
    other_types: Counter[str]
    #: Volumes of a wanted type wholly outside the bounding box.
    outside_bbox: int

    def summary(self) -> str:
        kept = Counter(f["properties"]["type"] for f in self.features)
        by_type = ", ".join(f"{k} {v}" for k, v in sorted(kept.items())) or "none"
        other = ", ".join(f"{k} {v}" for k, v in sorted(self.other_types.items())) or "none"
        return (
            f"{self.read} volume(s) read; {len(self.features)} no-fly zone(s) written "
            f"({by_type}); {sum(self.other_types.values())} of other types left out ({other}); "
            f"{self.outside_bbox} outside the bounding box; {len(self.skipped)} skipped as bad"
        )


# ------------------------------------------------------------------------------------------
# altitudes


_ALT = re.compile(
    r"^\s*(?P<num>[0-9]+(?:\.[0-9]+)?)\s*(?P<unit>FT|F|M)?\s*(?P<ref>AGL|AGND|GND|SFC|AMSL|MSL|ALT)?\s*$"
)
_FL = re.compile(r"^\s*FL\s*(?P<num>[0-9]+)\s*$")


def parse_altitude(text: object, upper: bool = False) -> tuple[float | None, str]:
    """An airspace limit -> (metres or None for unlimited, datum).

    Accepts ``SFC``/``GND`` (0, SFC), ``FL65`` (pressure altitude, FL), ``1500 ft`` /
    ``1500ft AMSL`` / ``1500 MSL`` / ``1500`` (feet AMSL), ``500 ft AGL`` (AGL), ``300 m``
    (metres) and, for a ceiling, ``UNL``/``UNLIM``/``UNLTD``.  Raises ValueError otherwise.
    """
    if isinstance(text, bool) or text is None:
        raise ValueError(f"unparseable altitude {text!r}")
    if isinstance(text, int | float):
        if not math.isfinite(text):
            raise ValueError(f"unparseable altitude {text!r}")
        return float(text) * FT_M, "AMSL"
    t = str(text).strip().upper()
    if t in ("SFC", "GND", "GROUND", "SURFACE", "0"):
        return 0.0, "SFC"
    if t in ("UNL", "UNLIM", "UNLTD", "UNLIMITED"):
        if not upper:
            raise ValueError(f"unlimited {text!r} is not a lower limit")
        return None, "UNL"
    m = _FL.match(t)
    if m:
        return float(m["num"]) * 100.0 * FT_M, "FL"
    m = _ALT.match(t)
    if m:
        x = float(m["num"])
        metres = x if m["unit"] == "M" else x * FT_M
        ref = m["ref"]
        datum = "AGL" if ref in ("AGL", "AGND", "GND", "SFC") else "AMSL"
        return metres, datum
    raise ValueError(f"unparseable altitude {text!r}")


# ------------------------------------------------------------------------------------------
# coordinates


_DMS = re.compile(
    r"^\s*(?P<lat>\d{6}(?:\.\d+)?)(?P<ns>[NS])\s+(?P<lng>\d{7}(?:\.\d+)?)(?P<ew>[EW])\s*$"
)
_OPENAIR_LL = re.compile(
    r"^\s*(?P<lat>[0-9:.]+)\s*(?P<ns>[NS])\s*,?\s*(?P<lng>[0-9:.]+)\s*(?P<ew>[EW])\s*$", re.I
)


def _dms_packed(text: str) -> tuple[float, float]:
    """YAIXM ``513547N 0001221W`` -> (lng, lat)."""
    m = _DMS.match(text)
    if not m:
        raise ValueError(f"bad coordinate {text!r} (want DDMMSSN DDDMMSSW)")

    def conv(s: str, deg_digits: int) -> float:
        d, mi, se = (
            float(s[:deg_digits]),
            float(s[deg_digits : deg_digits + 2]),
            float(s[deg_digits + 2 :]),
        )
        if mi >= 60 or se >= 60:
            raise ValueError(f"bad coordinate {text!r}: minutes/seconds must be < 60")
        return d + mi / 60.0 + se / 3600.0

    lat = conv(m["lat"], 2) * (1 if m["ns"] == "N" else -1)
    lng = conv(m["lng"], 3) * (1 if m["ew"] == "E" else -1)
    if abs(lat) > 90 or abs(lng) > 180:
        raise ValueError(f"bad coordinate {text!r}: out of range")
    return lng, lat


def _dms_colon(text: str) -> tuple[float, float]:
    """OpenAIR ``51:35:47 N 000:12:21 W`` (or decimal ``51.5963 N 0.2058 W``) -> (lng, lat)."""
    m = _OPENAIR_LL.match(text)
    if not m:
        raise ValueError(f"bad coordinate {text!r} (want DD:MM:SS N DDD:MM:SS W)")

    def conv(s: str) -> float:
        parts = [float(p) for p in s.split(":")]
        if len(parts) > 3 or any(p >= 60 for p in parts[1:]):
            raise ValueError(f"bad coordinate {text!r}")
        return sum(p / 60.0**k for k, p in enumerate(parts))

    lat = conv(m["lat"]) * (1 if m["ns"].upper() == "N" else -1)
    lng = conv(m["lng"]) * (1 if m["ew"].upper() == "E" else -1)
    if abs(lat) > 90 or abs(lng) > 180:
        raise ValueError(f"bad coordinate {text!r}: out of range")
    return lng, lat


def _distance(text: object, default_unit: str = "NM") -> float:
    """``2 nm`` / ``2.5 NM`` / ``5 km`` / ``900 m`` -> metres."""
    m = re.match(r"^\s*([0-9]+(?:\.[0-9]+)?)\s*(NM|KM|M|FT)?\s*$", str(text).strip(), re.I)
    if not m:
        raise ValueError(f"bad distance {text!r}")
    x = float(m[1])
    unit = (m[2] or default_unit).upper()
    return x * {"NM": NM_M, "KM": 1000.0, "M": 1.0, "FT": FT_M}[unit]


def _close(points: list[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Drop consecutive duplicates and close the ring (formats that close implicitly)."""
    out: list[tuple[float, float]] = []
    for p in points:
        p = (float(p[0]), float(p[1]))
        if not out or p != out[-1]:
            out.append(p)
    if out and out[0] != out[-1]:
        out.append(out[0])
    return tuple(out)


# ------------------------------------------------------------------------------------------
# YAIXM


def _yaixm_boundary(boundary: object, tol_m: float) -> tuple[tuple[float, float], ...]:
    if not isinstance(boundary, list) or not boundary:
        raise ValueError("boundary must be a non-empty list of line/arc/circle segments")
    pts: list[tuple[float, float]] = []
    for k, seg in enumerate(boundary):
        if not isinstance(seg, dict) or len(seg) != 1:
            raise ValueError(f"boundary[{k}]: must be one of line, arc, circle")
        kind, body = next(iter(seg.items()))
        if kind == "circle":
            if len(boundary) != 1:
                raise ValueError(f"boundary[{k}]: a circle must be the whole boundary")
            centre = _dms_packed(str(body["centre"]))
            ring = circle_points(centre, _distance(body["radius"]), tol_m)
            return tuple(map(tuple, ring.tolist()))  # type: ignore[arg-type]
        if kind == "line":
            if not isinstance(body, list) or not body:
                raise ValueError(f"boundary[{k}].line: must be a list of points")
            pts.extend(_dms_packed(str(p)) for p in body)
        elif kind == "arc":
            if not pts:
                raise ValueError(f"boundary[{k}].arc: an arc needs a point before it")
            if not isinstance(body, dict) or not {"dir", "centre", "to"} <= body.keys():
                raise ValueError(f"boundary[{k}].arc: needs dir, centre and to")
            d = str(body["dir"]).lower()
            if d not in ("cw", "ccw"):
                raise ValueError(f"boundary[{k}].arc.dir: must be cw or ccw, got {d!r}")
            if "radius" in body:
                _distance(body["radius"])  # checked; the end points fix the radius
            arc = arc_points(
                _dms_packed(str(body["centre"])),
                pts[-1],
                _dms_packed(str(body["to"])),
                clockwise=d == "cw",
                tolerance_m=tol_m,
            )
            pts.extend(map(tuple, arc[1:].tolist()))  # type: ignore[arg-type]
        else:
            raise ValueError(f"boundary[{k}]: unknown segment {kind!r}")
    return _close(pts)


def _read_yaixm(text: str, tol_m: float, skipped: list[str]) -> list[Volume]:
    import yaml

    try:
        doc = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        raise AirspaceError(f"not YAML: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("airspace"), list):
        raise AirspaceError("not YAIXM: no top-level 'airspace' list")
    out: list[Volume] = []
    for i, feat in enumerate(doc["airspace"]):
        name = str(feat.get("name", "")) if isinstance(feat, dict) else ""
        label = f"airspace[{i}] ({name!r})"
        if not isinstance(feat, dict) or not isinstance(feat.get("geometry"), list):
            skipped.append(f"{label}: needs name, type and a geometry list")
            continue
        parts = feat["geometry"]
        for j, g in enumerate(parts):
            plabel = label if len(parts) == 1 else f"airspace[{i}].geometry[{j}] ({name!r})"
            try:
                if not isinstance(g, dict):
                    raise ValueError("a geometry part must be a mapping")
                ring = _yaixm_boundary(g.get("boundary"), tol_m)
                lower, upper = str(g.get("lower")), str(g.get("upper"))
                parse_altitude(g.get("lower"))
                parse_altitude(g.get("upper"), upper=True)
            except (ValueError, KeyError, TypeError) as exc:
                skipped.append(f"{plabel}: {exc}")
                continue
            pname = name
            if len(parts) > 1:
                pname = f"{name} {g.get('name') or g.get('seq') or j + 1}".strip()
            extra = {k: feat[k] for k in ("id", "localtype", "class", "rules") if k in feat}
            if "class" in g:
                extra["class"] = g["class"]
            out.append(Volume(pname, str(feat.get("type", "")), lower, upper, ring, extra))
    return out


# ------------------------------------------------------------------------------------------
# OpenAIR

#: OpenAIR ``AC`` classes -> the type names used here (Q = danger, GP = glider prohibited).
_OPENAIR_TYPES = {"Q": "D", "GP": "P"}


def _read_openair(text: str, tol_m: float, skipped: list[str]) -> list[Volume]:
    out: list[Volume] = []
    cur: dict[str, Any] | None = None
    seen_ac = False

    def finish() -> None:
        nonlocal cur
        if cur is None:
            return
        label = f"volume {cur['index']} at line {cur['line']} ({cur['name']!r})"
        try:
            if cur["error"]:
                raise ValueError(cur["error"])
            parse_altitude(cur["lower"])
            parse_altitude(cur["upper"], upper=True)
            ring = cur["circle"] if cur["circle"] is not None else _close(cur["points"])
            out.append(Volume(cur["name"], cur["type"], str(cur["lower"]), str(cur["upper"]), ring))
        except ValueError as exc:
            skipped.append(f"{label}: {exc}")
        cur = None

    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("*", 1)[0].strip()
        if not line:
            continue
        key, _, rest = line.partition(" ")
        key = key.upper()
        rest = rest.strip()
        if key == "AC":
            finish()
            seen_ac = True
            t = rest.upper()
            cur = {
                "index": len(out) + len(skipped),
                "line": lineno,
                "name": "",
                "type": _OPENAIR_TYPES.get(t, t),
                "lower": None,
                "upper": None,
                "points": [],
                "circle": None,
                "centre": None,
                "cw": True,
                "error": "",
            }
            continue
        if cur is None:
            if key in ("AN", "AL", "AH", "DP", "DC", "DA", "DB", "V", "AY"):
                raise AirspaceError(f"line {lineno}: {key} before any AC record: not OpenAIR?")
            continue
        if cur["error"]:
            continue
        try:
            if key == "AN":
                cur["name"] = rest
            elif key == "AY":
                cur["type"] = rest.upper()
            elif key == "AL":
                cur["lower"] = rest
            elif key == "AH":
                cur["upper"] = rest
            elif key == "V":
                var, _, val = rest.partition("=")
                var = var.strip().upper()
                if var == "X":
                    cur["centre"] = _dms_colon(val)
                elif var == "D":
                    cur["cw"] = val.strip() != "-"
            elif key == "DP":
                cur["points"].append(_dms_colon(rest))
            elif key == "DC":
                if cur["centre"] is None:
                    raise ValueError(f"line {lineno}: DC without a centre (V X=...)")
                cur["circle"] = tuple(
                    map(tuple, circle_points(cur["centre"], _distance(rest), tol_m).tolist())
                )
            elif key == "DB":
                if cur["centre"] is None:
                    raise ValueError(f"line {lineno}: DB without a centre (V X=...)")
                a, sep, b = rest.partition(",")
                if not sep:
                    raise ValueError(f"line {lineno}: DB needs two points: {rest!r}")
                p0, p1 = _dms_colon(a), _dms_colon(b)
                arc = arc_points(cur["centre"], p0, p1, cur["cw"], tol_m)
                cur["points"].extend(map(tuple, arc.tolist()))
            elif key == "DA":
                if cur["centre"] is None:
                    raise ValueError(f"line {lineno}: DA without a centre (V X=...)")
                r_s, a0_s, a1_s = (x.strip() for x in rest.split(","))
                cur["points"].extend(
                    _openair_da(cur["centre"], _distance(r_s), float(a0_s), float(a1_s),
                                cur["cw"], tol_m)
                )  # fmt: skip
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            cur["error"] = msg if msg.startswith("line ") else f"line {lineno}: {msg}"
    finish()
    if not seen_ac:
        raise AirspaceError("not OpenAIR: no 'AC' record")
    return out


def _openair_da(
    centre: tuple[float, float], r_m: float, a0: float, a1: float, cw: bool, tol_m: float
) -> list[tuple[float, float]]:
    """``DA radius, start, end``: bearings in degrees true (clockwise from north)."""
    from aatc.geo.curves import local_radii_m

    my, mx = local_radii_m(centre[1])

    def at(b: float) -> tuple[float, float]:
        x, y = r_m * math.sin(math.radians(b)), r_m * math.cos(math.radians(b))
        return centre[0] + math.degrees(x / mx), centre[1] + math.degrees(y / my)

    return [tuple(p) for p in arc_points(centre, at(a0), at(a1), cw, tol_m).tolist()]


# ------------------------------------------------------------------------------------------
# KML


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _kml_coords(text: str | None) -> list[tuple[float, float]]:
    pts = []
    for tok in (text or "").split():
        parts = tok.split(",")
        if len(parts) < 2:
            raise ValueError(f"bad KML coordinate {tok!r}")
        pts.append((float(parts[0]), float(parts[1])))
    return pts


def _read_kml(text: str, tol_m: float, skipped: list[str]) -> list[Volume]:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise AirspaceError(f"not XML: {exc}") from None
    if _local(root.tag) != "kml":
        raise AirspaceError(f"not KML: the root element is <{_local(root.tag)}>")
    out: list[Volume] = []
    placemarks = [e for e in root.iter() if _local(e.tag) == "Placemark"]
    for i, pm in enumerate(placemarks):
        name = ""
        data: dict[str, str] = {}
        for e in pm.iter():
            tag = _local(e.tag)
            if tag == "name" and not name:
                name = (e.text or "").strip()
            elif tag == "Data":
                val = next((c for c in e if _local(c.tag) == "value"), None)
                data[e.get("name", "")] = (val.text or "").strip() if val is not None else ""
            elif tag == "SimpleData":
                data[e.get("name", "")] = (e.text or "").strip()
        label = f"Placemark {i} ({name!r})"
        polys = [e for e in pm.iter() if _local(e.tag) == "Polygon"]
        if not polys:
            skipped.append(f"{label}: no Polygon")
            continue
        for k, poly in enumerate(polys):
            plabel = label if len(polys) == 1 else f"{label} polygon {k}"
            try:
                outer = next(e for e in poly.iter() if _local(e.tag) == "outerBoundaryIs")
                coords = next(e for e in outer.iter() if _local(e.tag) == "coordinates")
                ring = _kml_coords(coords.text)
                if len(ring) < 4:
                    raise ValueError(f"a ring needs at least 4 positions, got {len(ring)}")
                if ring[0] != ring[-1]:
                    raise ValueError(
                        f"the ring is not closed: first {list(ring[0])} differs from last "
                        f"{list(ring[-1])}"
                    )
                lower = data.get("lower", "SFC")
                upper = data.get("upper", "UNL")
                parse_altitude(lower)
                parse_altitude(upper, upper=True)
            except StopIteration:
                skipped.append(f"{plabel}: no outerBoundaryIs coordinates")
                continue
            except ValueError as exc:
                skipped.append(f"{plabel}: {exc}")
                continue
            out.append(
                Volume(
                    name if len(polys) == 1 else f"{name} #{k + 1}",
                    data.get("type", "").upper(),
                    lower,
                    upper,
                    tuple(ring),
                )
            )
    return out


# ------------------------------------------------------------------------------------------
# GeoJSON


def _read_geojson(text: str, tol_m: float, skipped: list[str]) -> list[Volume]:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AirspaceError(f"not JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        feats = doc.get("features")
    elif isinstance(doc, dict) and doc.get("type") == "Feature":
        feats = [doc]
    elif isinstance(doc, list):
        feats = doc
    else:
        raise AirspaceError("not GeoJSON: want a FeatureCollection, a Feature or an array of them")
    if not isinstance(feats, list):
        raise AirspaceError("not GeoJSON: 'features' must be an array")
    out: list[Volume] = []
    for i, f in enumerate(feats):
        props = f.get("properties") if isinstance(f, dict) else None
        props = props if isinstance(props, dict) else {}
        name = str(props.get("name", ""))
        label = f"features[{i}] ({name!r})"
        try:
            if not isinstance(f, dict) or f.get("type") != "Feature":
                raise ValueError('must be a GeoJSON Feature ("type": "Feature")')
            geom = f.get("geometry")
            if not isinstance(geom, dict):
                raise ValueError("no geometry")
            rings = _geojson_rings(geom, props, tol_m)
            lower, upper = _geojson_limits(props)
            parse_altitude(lower)
            parse_altitude(upper, upper=True)
        except (ValueError, TypeError) as exc:
            skipped.append(f"{label}: {exc}")
            continue
        keep = {
            k: v
            for k, v in props.items()
            if k not in ("name", "type", "lower", "upper", "lowerM", "upperM")
        }
        for k, ring in enumerate(rings):
            vname = name if len(rings) == 1 else f"{name} #{k + 1}"
            vtype = str(props.get("type", "")).upper()
            out.append(Volume(vname, vtype, str(lower), str(upper), ring, keep))
    return out


def _geojson_limits(props: dict[str, Any]) -> tuple[str, str]:
    """Limits of a GeoJSON feature: ``lower``/``upper`` text, or ED-269's numeric
    ``lowerLimit``/``upperLimit`` with ``uomDimensions`` and ``*VerticalReference``."""
    if "lowerLimit" in props or "upperLimit" in props:
        unit = str(props.get("uomDimensions", "M")).upper()
        unit = "M" if unit in ("M", "METRES", "METERS") else "FT"
        parts = []
        for which in ("lower", "upper"):
            v = props.get(f"{which}Limit")
            ref = str(props.get(f"{which}VerticalReference", "AMSL")).upper()
            if v is None:
                parts.append("SFC" if which == "lower" else "UNL")
                continue
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{which}Limit: unparseable altitude {v!r}")
            ref = {"WGS84": "AMSL", "STD": "AMSL"}.get(ref, ref)
            parts.append(f"{v} {unit} {ref}")
        return parts[0], parts[1]
    return str(props.get("lower", "SFC")), str(props.get("upper", "UNL"))


def _geojson_rings(
    geom: dict[str, Any], props: dict[str, Any], tol_m: float
) -> list[tuple[tuple[float, float], ...]]:
    gtype = geom.get("type")
    coords = geom.get("coordinates")
    if gtype == "Point" and ("radiusM" in props or "radius" in props):
        r = props.get("radiusM", props.get("radius"))
        if isinstance(r, bool) or not isinstance(r, int | float) or not r > 0:
            raise ValueError(f"bad circle radius {r!r} (radiusM, metres)")
        c = (float(coords[0]), float(coords[1]))  # type: ignore[index]
        return [tuple(map(tuple, circle_points(c, float(r), tol_m).tolist()))]  # type: ignore[list-item]
    if gtype == "Polygon":
        polys = [coords]
    elif gtype == "MultiPolygon":
        polys = coords if isinstance(coords, list) else None
    else:
        raise ValueError(
            f"geometry must be a Polygon, MultiPolygon or a Point with radiusM, got {gtype!r}"
        )
    if not polys:
        raise ValueError("empty coordinates")
    rings = []
    for poly in polys:
        if not isinstance(poly, list) or not poly:
            raise ValueError("a polygon must be an array of rings")
        ring = [(float(p[0]), float(p[1])) for p in poly[0]]
        if len(ring) < 4:
            raise ValueError(f"a ring needs at least 4 positions, got {len(ring)}")
        if ring[0] != ring[-1]:
            raise ValueError(
                f"the ring is not closed: first {list(ring[0])} differs from last {list(ring[-1])}"
            )
        rings.append(tuple(ring))
    return rings


_READERS = {
    "yaixm": _read_yaixm,
    "openair": _read_openair,
    "kml": _read_kml,
    "geojson": _read_geojson,
}


def guess_format(filename: str, text: str) -> str:
    """The format from the file name's extension, else from its first characters."""
    low = filename.lower()
    for ext, fmt in (
        (".yaml", "yaixm"), (".yml", "yaixm"), (".txt", "openair"), (".air", "openair"),
        (".openair", "openair"), (".kml", "kml"), (".geojson", "geojson"), (".json", "geojson"),
    ):  # fmt: skip
        if low.endswith(ext):
            return fmt
    head = text.lstrip()[:200]
    if head.startswith("<"):
        return "kml"
    if head.startswith(("{", "[")):
        return "geojson"
    if re.search(r"^\s*AC\s", text, re.M):
        return "openair"
    return "yaixm"


def read_volumes(
    text: str, fmt: str, tolerance_m: float = DEFAULT_TOLERANCE_M
) -> tuple[list[Volume], list[str]]:
    """Every readable volume of the file, and one message per record skipped."""
    if fmt not in _READERS:
        raise AirspaceError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    skipped: list[str] = []
    vols = _READERS[fmt](text, tolerance_m, skipped)
    good: list[Volume] = []
    for v in vols:
        poly = shapely.Polygon(v.ring)
        if not poly.is_valid:
            skipped.append(f"volume {v.name!r}: invalid polygon: {explain_validity(poly)}")
        elif not poly.area > 0:
            skipped.append(f"volume {v.name!r}: invalid polygon: its area is zero")
        else:
            good.append(v)
    return good, skipped


def volume_feature(v: Volume, source: str) -> dict[str, Any]:
    """The GeoJSON Feature (a scenario NFZ) of one volume, limits in metres with datums."""
    lo_m, lo_d = parse_altitude(v.lower)
    hi_m, hi_d = parse_altitude(v.upper, upper=True)
    props: dict[str, Any] = {"name": v.name, "type": v.type}
    props.update({k: val for k, val in v.extra.items() if k not in props})
    props.update(lower=v.lower, lowerDatum=lo_d, lowerM=round(float(lo_m or 0.0), 2))
    props.update(upper=v.upper, upperDatum=hi_d)
    if hi_m is not None:
        props["upperM"] = round(hi_m, 2)
    props["source"] = source
    ring = shapely.Polygon(v.ring)
    if not ring.exterior.is_ccw:  # GeoJSON's right-hand rule
        ring = shapely.Polygon(list(ring.exterior.coords)[::-1])
    coords = [[round(x, 7), round(y, 7)] for x, y in ring.exterior.coords]
    coords[-1] = coords[0]
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "Polygon", "coordinates": [coords]}}  # fmt: skip


def import_airspace(
    text: str,
    fmt: str,
    *,
    bbox: Sequence[float] | None = None,
    types: Iterable[str] | None = None,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    source: str = "",
) -> AirspaceImport:
    """Read ``text`` in ``fmt`` and keep the volumes of ``types`` (default
    :data:`DEFAULT_NFZ_TYPES`; ``["ALL"]`` for every type) that meet ``bbox`` (W, S, E, N)."""
    vols, skipped = read_volumes(text, fmt, tolerance_m)
    wanted = {t.upper() for t in (types or DEFAULT_NFZ_TYPES)}
    box = shapely.box(*bbox) if bbox is not None else None
    feats: list[dict[str, Any]] = []
    other: Counter[str] = Counter()
    outside = 0
    for v in vols:
        if "ALL" not in wanted and v.type.upper() not in wanted:
            other[v.type or "(none)"] += 1
            continue
        if box is not None and not box.intersects(shapely.Polygon(v.ring)):
            outside += 1
            continue
        try:
            feats.append(volume_feature(v, source))
        except ValueError as exc:  # already checked by the readers; kept as a safety net
            skipped.append(f"volume {v.name!r}: {exc}")
    return AirspaceImport(feats, len(vols) + len(skipped), skipped, other, outside)


def feature_bounds(features: list[dict[str, Any]]) -> np.ndarray:
    """(F, 4) lng/lat bounds of features, for summaries and tests."""
    return np.array(
        [shapely.Polygon(f["geometry"]["coordinates"][0]).bounds for f in features]
    ).reshape(-1, 4)
