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
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry.polygon import orient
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

FORMATS = ("geojson", "yaixm", "openair", "kml", "kmz", "ed269", "ed318")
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
    #: Interior rings (holes), lng/lat, closed: the scenario format keeps them.
    holes: tuple[tuple[tuple[float, float], ...], ...] = ()

    def polygon(self) -> shapely.Polygon:
        return shapely.Polygon(self.ring, list(self.holes))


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
    #: Parts of the file left out by design, not as errors (a KML volume's wall
    #: polygons, an OpenAIR airway...), by kind: see ``docs/data.md``.
    dropped: Counter[str] = field(default_factory=Counter)

    def summary(self) -> str:
        kept = Counter(f["properties"]["type"] for f in self.features)
        by_type = ", ".join(f"{k} {v}" for k, v in sorted(kept.items())) or "none"
        other = ", ".join(f"{k} {v}" for k, v in sorted(self.other_types.items())) or "none"
        text = (
            f"{self.read} volume(s) read; {len(self.features)} no-fly zone(s) written "
            f"({by_type}); {sum(self.other_types.values())} of other types left out ({other}); "
            f"{self.outside_bbox} outside the bounding box; {len(self.skipped)} skipped as bad"
        )
        if self.dropped:
            text += "; not volumes, left out: " + ", ".join(
                f"{v} {k}" for k, v in sorted(self.dropped.items())
            )
        return text


# ------------------------------------------------------------------------------------------
# altitudes


_ALT = re.compile(
    r"^\s*(?P<num>[0-9]+(?:\.[0-9]+)?)\s*(?P<unit>FT|F|M)?\s*"
    r"(?P<ref>AGL|AGND|GND|SFC|ASFC|AAL|AMSL|MSL|ALT|STD)?\s*$"
)
_FL = re.compile(r"^\s*FL\s*(?P<num>[0-9]+)\s*$")


def parse_altitude(text: object, upper: bool = False) -> tuple[float | None, str]:
    """An airspace limit -> (metres or None for unlimited, datum).

    Accepts ``SFC``/``GND`` (0, SFC), ``FL65`` / ``FL 65`` / ``6500ft STD`` (pressure
    altitude, FL), ``1500 ft`` /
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
    if t == "MSL":
        return 0.0, "AMSL"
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
        if ref == "STD":  # feet on the standard pressure setting: a flight level
            return metres, "FL"
        # AAL (above aerodrome level) is read as above ground: the aerodrome is the ground.
        datum = "AGL" if ref in ("AGL", "AGND", "GND", "SFC", "ASFC", "AAL") else "AMSL"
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


def _read_yaixm(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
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


def _read_openair(
    text: str, tol_m: float, skipped: list[str], dropped: Counter[str]
) -> list[Volume]:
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
            if cur["airway"]:
                if cur["points"] or cur["circle"] is not None:
                    raise ValueError("an airway (DY) cannot also have DP/DA/DB/DC records")
                ring = _airway_ring(cur["airway"], cur["width_m"], tol_m)
            elif cur["circle"] is not None:
                ring = cur["circle"]
            else:
                ring = _close(cur["points"])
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
                "airway": [],
                "width_m": None,
            }
            continue
        if cur is None:
            if key in ("AN", "AL", "AH", "DP", "DC", "DA", "DB", "DY", "V", "AY"):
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
                elif var == "W":  # airway width, nautical miles
                    cur["width_m"] = _distance(val)
                else:  # V Z= (display zoom) and others carry no geometry
                    dropped[f"OpenAIR V {var}= records"] += 1
            elif key == "DY":
                cur["airway"].append(_dms_colon(rest))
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
            elif key in ("AT", "SP", "SB", "AF", "AG"):
                # label positions, pen and brush styles, frequencies: display only
                dropped[f"OpenAIR {key} records"] += 1
            else:
                dropped[f"unknown OpenAIR {key} records"] += 1
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            cur["error"] = msg if msg.startswith("line ") else f"line {lineno}: {msg}"
    finish()
    if not seen_ac:
        raise AirspaceError("not OpenAIR: no 'AC' record")
    return out


def _airway_ring(
    points: list[tuple[float, float]], width_m: float | None, tol_m: float
) -> tuple[tuple[float, float], ...]:
    """An OpenAIR airway (``DY`` points, ``V W=`` width): the corridor ``width_m`` wide,
    centred on the polyline, with flat ends at the first and last points."""
    from aatc.geo.frame import LocalFrame

    if width_m is None:
        raise ValueError("an airway (DY) needs its width (V W=nm) before the points")
    if len(points) < 2:
        raise ValueError(f"an airway needs at least 2 DY points, got {len(points)}")
    a = np.asarray(points)
    frame = LocalFrame.around(float(a[:, 0].mean()), float(a[:, 1].mean()))
    line = shapely.LineString(frame.xy(a[:, 0], a[:, 1]))
    # Round joins keep the corridor's width at the bends; quad_segs from the chord tolerance.
    half = width_m / 2.0
    quad = max(2, math.ceil(math.pi / 4 / math.acos(max(1e-9, 1 - tol_m / half))))
    poly = line.buffer(half, quad_segs=quad, cap_style="flat", join_style="round")
    if not isinstance(poly, shapely.Polygon):
        raise ValueError("the airway's corridor is not one polygon")
    lla = frame.to_lnglatalt(np.asarray(poly.exterior.coords))
    return _close([(float(x), float(y)) for x, y, _ in lla])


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
# GeoJSON


def _read_geojson(
    text: str, tol_m: float, skipped: list[str], dropped: Counter[str]
) -> list[Volume]:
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
        for k, (ring, holes) in enumerate(rings):
            vname = name if len(rings) == 1 else f"{name} #{k + 1}"
            vtype = str(props.get("type", "")).upper()
            out.append(Volume(vname, vtype, str(lower), str(upper), ring, keep, holes))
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


Ring = tuple[tuple[float, float], ...]


def _geojson_ring(coords: object, what: str) -> Ring:
    if not isinstance(coords, list):
        raise ValueError(f"{what}: a ring must be an array of positions")
    ring = [(float(p[0]), float(p[1])) for p in coords]
    if len(ring) < 4:
        raise ValueError(f"{what}: a ring needs at least 4 positions, got {len(ring)}")
    if ring[0] != ring[-1]:
        raise ValueError(
            f"{what}: the ring is not closed: first {list(ring[0])} differs from last "
            f"{list(ring[-1])}"
        )
    return tuple(ring)


def _geojson_rings(
    geom: dict[str, Any], props: dict[str, Any], tol_m: float
) -> list[tuple[Ring, tuple[Ring, ...]]]:
    """Each polygon of a geometry as (exterior, holes); a MultiPolygon gives one per part."""
    gtype = geom.get("type")
    coords = geom.get("coordinates")
    if gtype == "Point" and ("radiusM" in props or "radius" in props):
        r = props.get("radiusM", props.get("radius"))
        if isinstance(r, bool) or not isinstance(r, int | float) or not r > 0:
            raise ValueError(f"bad circle radius {r!r} (radiusM, metres)")
        c = (float(coords[0]), float(coords[1]))  # type: ignore[index]
        return [(tuple(map(tuple, circle_points(c, float(r), tol_m).tolist())), ())]  # type: ignore[list-item]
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
    for k, poly in enumerate(polys):
        if not isinstance(poly, list) or not poly:
            raise ValueError("a polygon must be an array of rings")
        part = f"polygon {k}" if len(polys) > 1 else "exterior"
        exterior = _geojson_ring(poly[0], part)
        holes = tuple(_geojson_ring(h, f"{part} hole {j}") for j, h in enumerate(poly[1:]))
        rings.append((exterior, holes))
    return rings


def _read_kml(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
    from aatc.scenario.formats.kml import read_kml

    return read_kml(text, tol_m, skipped, dropped)


def _read_ed269(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
    from aatc.scenario.formats.ed269 import read_ed269

    return read_ed269(text, tol_m, skipped, dropped)


def _read_ed318(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
    from aatc.scenario.formats.ed269 import read_ed318

    return read_ed318(text, tol_m, skipped, dropped)


_READERS = {
    "yaixm": _read_yaixm,
    "openair": _read_openair,
    "kml": _read_kml,
    # A KMZ is unzipped to its KML by the caller (bytes, not text): see formats.kml.kmz_to_kml.
    "kmz": _read_kml,
    "geojson": _read_geojson,
    "ed269": _read_ed269,
    "ed318": _read_ed318,
}


def guess_format(filename: str, text: str) -> str:
    """The format from the file name's extension, else from its first characters."""
    low = filename.lower()
    for ext, fmt in (
        (".yaml", "yaixm"), (".yml", "yaixm"), (".txt", "openair"), (".air", "openair"),
        (".openair", "openair"), (".kml", "kml"), (".kmz", "kmz"),
    ):  # fmt: skip
        if low.endswith(ext):
            return fmt
    head = text.lstrip()[:200]
    if head.startswith("<"):
        return "kml"
    if head.startswith(("{", "[")) or low.endswith((".json", ".geojson")):
        from aatc.scenario.formats.ed269 import sniff_json

        return sniff_json(text)
    if re.search(r"^\s*AC\s", text, re.M):
        return "openair"
    return "yaixm"


def read_volumes(
    text: str,
    fmt: str,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    dropped: Counter[str] | None = None,
) -> tuple[list[Volume], list[str]]:
    """Every readable volume of the file, and one message per record skipped; parts left
    out by design (not errors) are counted into ``dropped`` by kind."""
    if fmt not in _READERS:
        raise AirspaceError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    skipped: list[str] = []
    counts: Counter[str] = Counter() if dropped is None else dropped
    vols = _READERS[fmt](text, tolerance_m, skipped, counts)
    good: list[Volume] = []
    for v in vols:
        poly = v.polygon()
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
    # GeoJSON's right-hand rule: exterior counter-clockwise, holes clockwise.
    poly = orient(v.polygon(), sign=1.0)

    def ring_json(ring: Any) -> list[list[float]]:
        coords = [[round(x, 7), round(y, 7)] for x, y in ring.coords]
        coords[-1] = coords[0]
        return coords

    rings = [ring_json(poly.exterior), *(ring_json(h) for h in poly.interiors)]
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "Polygon", "coordinates": rings}}  # fmt: skip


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
    dropped: Counter[str] = Counter()
    vols, skipped = read_volumes(text, fmt, tolerance_m, dropped)
    wanted = {t.upper() for t in (types or DEFAULT_NFZ_TYPES)}
    box = shapely.box(*bbox) if bbox is not None else None
    feats: list[dict[str, Any]] = []
    other: Counter[str] = Counter()
    outside = 0
    for v in vols:
        if "ALL" not in wanted and v.type.upper() not in wanted:
            other[v.type or "(none)"] += 1
            continue
        if box is not None and not box.intersects(v.polygon()):
            outside += 1
            continue
        try:
            feats.append(volume_feature(v, source))
        except ValueError as exc:  # already checked by the readers; kept as a safety net
            skipped.append(f"volume {v.name!r}: {exc}")
    return AirspaceImport(feats, len(vols) + len(skipped), skipped, other, outside, dropped)


def feature_bounds(features: list[dict[str, Any]]) -> np.ndarray:
    """(F, 4) lng/lat bounds of features, for summaries and tests."""
    return np.array(
        [shapely.Polygon(f["geometry"]["coordinates"][0]).bounds for f in features]
    ).reshape(-1, 4)
