"""KML and KMZ airspace: flat polygons and extruded 3-D volumes, with their holes.

Two shapes of file are read:

* **Flat**: a Placemark holds a Polygon whose coordinates have no height (or
  are clamped to the ground); its limits come from ``ExtendedData`` fields
  ``lower``/``upper`` (``SFC``/``UNL`` when absent).
* **3-D**, the common export of national AIPs: a Placemark's MultiGeometry
  holds the volume's horizontal faces (a bottom and a top at their
  altitudes) and its vertical walls.  Faces with the same footprint make one
  volume whose band runs from the lowest face to the highest, in the datum of
  the faces' ``altitudeMode`` (``absolute`` -> AMSL, ``relativeToGround`` ->
  AGL).  A lone face is a volume from the surface to its altitude (what an
  ``extrude`` shows).  The walls carry no information the faces lack: they
  are counted and left out, never reported as bad.

A zone's type comes from, in order: an ``ExtendedData`` ``type``; the
ICAO-style designator at the start of its name (``EG R157 HYDE PARK`` -> R,
``LF D 45`` -> D, ``EDR138`` -> R); a word of its name (``LONDON CTR`` -> CTR,
``DANGER AREA`` -> D); a word of its style (``#restricted`` -> R); a word of
the folders it is in, innermost first (``Restricted areas`` -> R).

XML is parsed by the standard library with document type declarations
refused, so no entity can expand or reach outside the file.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET
import zipfile
from collections import Counter
from typing import Any

import numpy as np
import shapely

from aatc.scenario.airspace import AirspaceError, Volume, parse_altitude

__all__ = ["kmz_to_kml", "parse_xml", "read_kml", "type_from_name"]

#: Two faces are one volume's top and bottom when their footprints differ by
#: less than this share of their area (exports round the two independently).
SAME_FOOTPRINT = 0.01
#: A face is horizontal when its heights span no more than this (metres).
FLAT_M = 1.0
#: A polygon whose footprint is smaller than this (square metres) is a wall.
WALL_AREA_M2 = 1.0

_DESIGNATOR = re.compile(r"^\s*[A-Z]{2}\s*[-_ ]?\s*(?P<t>[PRD])\s*[-_ ]?\s*\d", re.I)
_WORDS = {
    "CTR": "CTR", "CTA": "CTA", "TMA": "TMA", "ATZ": "ATZ", "MATZ": "MATZ", "FRZ": "FRZ",
    "RMZ": "RMZ", "TMZ": "TMZ", "DANGER": "D", "RESTRICTED": "R", "PROHIBITED": "P",
    "AWY": "AWY", "AIRWAY": "AWY",
}  # fmt: skip
_WORD = re.compile(r"[A-Z]+")


def type_from_name(name: str) -> str:
    """The airspace type a name implies: an ICAO-style designator, else a known word."""
    m = _DESIGNATOR.match(name)
    if m:
        return m["t"].upper()
    for w in _WORD.findall(name.upper()):
        if w in _WORDS:
            return _WORDS[w]
    return ""


def parse_xml(text: str, what: str) -> ET.Element:
    """The root element of ``text``; a DOCTYPE (entity declarations) is refused."""
    if re.search(r"<!DOCTYPE|<!ENTITY", text[:100_000], re.I):
        raise AirspaceError(f"{what} with a DOCTYPE or ENTITY declaration is refused (unsafe XML)")
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise AirspaceError(f"not XML: {exc}") from None


def kmz_to_kml(raw: bytes) -> str:
    """The main KML document inside a KMZ (a zip): ``doc.kml``, else the first ``.kml``."""
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            names = [n for n in z.namelist() if n.lower().endswith(".kml")]
            if not names:
                raise AirspaceError("not KMZ: the archive holds no .kml file")
            main = "doc.kml" if "doc.kml" in names else sorted(names)[0]
            data = z.read(main)
    except zipfile.BadZipFile as exc:
        raise AirspaceError(f"not KMZ (a zip archive): {exc}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise AirspaceError(f"{main} in the KMZ is not UTF-8 (bad byte at {exc.start})") from None


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _child(e: ET.Element, name: str) -> ET.Element | None:
    return next((c for c in e if _local(c.tag) == name), None)


def _coords(text: str | None) -> np.ndarray:
    """KML ``lng,lat[,alt]`` tuples -> (N, 3); a missing height is NaN."""
    pts = []
    for tok in (text or "").split():
        parts = tok.split(",")
        if not 2 <= len(parts) <= 3:
            raise ValueError(f"bad KML coordinate {tok!r}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"bad KML coordinate {tok!r}") from None
        pts.append(vals + [float("nan")] * (3 - len(vals)))
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def _ring(e: ET.Element | None, what: str) -> np.ndarray:
    coords = (
        None if e is None else next((c for c in e.iter() if _local(c.tag) == "coordinates"), None)
    )
    if coords is None:
        raise ValueError(f"no {what} coordinates")
    ring = _coords(coords.text)
    if len(ring) < 4:
        raise ValueError(f"a ring needs at least 4 positions, got {len(ring)}")
    if not np.array_equal(ring[0, :2], ring[-1, :2]):
        raise ValueError(
            f"the ring is not closed: first {ring[0, :2].tolist()} differs from last "
            f"{ring[-1, :2].tolist()}"
        )
    return ring


def _area_m2(ring: np.ndarray) -> float:
    """Footprint area of a lng/lat ring, on a local equirectangular plane (enough to
    tell a wall, whose footprint is a line, from a face)."""
    lat0 = float(np.radians(np.mean(ring[:, 1])))
    x = np.radians(ring[:, 0]) * 6_371_000.0 * np.cos(lat0)
    y = np.radians(ring[:, 1]) * 6_371_000.0
    return float(abs(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])) / 2.0)


class _Face:
    def __init__(self, ring: np.ndarray, holes: list[np.ndarray], mode: str, extrude: bool):
        self.ring, self.holes, self.mode, self.extrude = ring, holes, mode, extrude
        z = ring[:, 2]
        self.z: float | None = float(np.max(z)) if np.isfinite(z).all() else None
        self.poly = shapely.Polygon(ring[:, :2], [h[:, :2] for h in holes])


def _placemark_fields(pm: ET.Element) -> tuple[str, dict[str, str], str]:
    name = ""
    data: dict[str, str] = {}
    style = ""
    for e in pm.iter():
        tag = _local(e.tag)
        if tag == "name" and not name:
            name = (e.text or "").strip()
        elif tag == "styleUrl" and not style:
            style = (e.text or "").strip()
        elif tag == "Data":
            val = _child(e, "value")
            data[e.get("name", "").lower()] = (val.text or "").strip() if val is not None else ""
        elif tag == "SimpleData":
            data[e.get("name", "").lower()] = (e.text or "").strip()
    return name, data, style


def _altitude_mode(poly: ET.Element) -> str:
    # KML's altitudeMode and Google's gx:altitudeMode share the local name.
    mode = next((c.text or "" for c in poly if _local(c.tag) == "altitudeMode"), "")
    return mode.strip() or "clampToGround"  # KML's default


def read_kml(text: str, tol_m: float, skipped: list[str], dropped: Counter[str]) -> list[Volume]:
    """Every volume of a KML document (see the module docstring)."""
    root = parse_xml(text, "KML")
    if _local(root.tag) != "kml":
        raise AirspaceError(f"not KML: the root element is <{_local(root.tag)}>")
    out: list[Volume] = []
    folder_of = _folders(root)
    placemarks = [e for e in root.iter() if _local(e.tag) == "Placemark"]
    for i, pm in enumerate(placemarks):
        name, data, style = _placemark_fields(pm)
        label = f"Placemark {i} ({name!r})"
        polys = [e for e in pm.iter() if _local(e.tag) == "Polygon"]
        if not polys:
            # Points (labels), LineStrings (boundaries drawn as lines): not volumes.
            dropped["KML placemarks without a polygon"] += 1
            continue
        faces: list[_Face] = []
        for k, poly in enumerate(polys):
            plabel = label if len(polys) == 1 else f"{label} polygon {k}"
            try:
                ring = _ring(_child(poly, "outerBoundaryIs"), "outerBoundaryIs")
                holes = [
                    _ring(h, "innerBoundaryIs") for h in poly if _local(h.tag) == "innerBoundaryIs"
                ]
            except ValueError as exc:
                skipped.append(f"{plabel}: {exc}")
                continue
            mode = _altitude_mode(poly)
            ext = _child(poly, "extrude")
            extrude = ext is not None and (ext.text or "").strip() in ("1", "true")
            z = ring[:, 2]
            flat2d = len({(float(x), float(y)) for x, y in ring[:, :2]}) < 3
            if flat2d or _area_m2(ring) < WALL_AREA_M2:
                dropped["KML wall polygons (the faces give the band)"] += 1
                continue
            if np.isfinite(z).all() and mode != "clampToGround" and np.ptp(z) > FLAT_M:
                skipped.append(
                    f"{plabel}: neither a horizontal face nor a vertical wall (heights "
                    f"{np.min(z):g}..{np.max(z):g} m)"
                )
                continue
            faces.append(_Face(ring, holes, mode, extrude))
        groups: list[list[_Face]] = []
        for f in faces:
            for g in groups:
                a = g[0].poly
                if a.symmetric_difference(f.poly).area <= SAME_FOOTPRINT * max(a.area, f.poly.area):
                    g.append(f)
                    break
            else:
                groups.append([f])
        vtype = (
            data.get("type", "").upper()
            or type_from_name(name)
            or _style_type(style)
            or _folder_type(folder_of.get(id(pm), []))
        )
        for k, g in enumerate(groups):
            vlabel = label if len(groups) == 1 else f"{label} volume {k + 1}"
            try:
                lower, upper = _band(g, data)
                parse_altitude(lower)
                parse_altitude(upper, upper=True)
            except ValueError as exc:
                skipped.append(f"{vlabel}: {exc}")
                continue
            if len(g) > 2:
                dropped["KML faces inside a volume's band"] += len(g) - 2
            top = max(g, key=lambda f: f.z if f.z is not None else 0.0)
            extra: dict[str, Any] = {}
            if style:
                extra["style"] = style
            out.append(
                Volume(
                    name if len(groups) == 1 else f"{name} #{k + 1}",
                    vtype,
                    lower,
                    upper,
                    tuple((float(x), float(y)) for x, y in top.ring[:, :2]),
                    extra,
                    tuple(tuple((float(x), float(y)) for x, y in h[:, :2]) for h in top.holes),
                )
            )
    return out


_DATUM = {"absolute": "AMSL", "relativeToGround": "AGL"}


def _band(faces: list[_Face], data: dict[str, str]) -> tuple[str, str]:
    """(lower, upper) limit text of a volume made of ``faces``."""
    with_z = [f for f in faces if f.z is not None and f.mode in _DATUM]
    if not with_z:  # flat or clamped: the limits are in the data, if anywhere
        return data.get("lower", "SFC"), data.get("upper", "UNL")
    datum = _DATUM[with_z[0].mode]
    if any(_DATUM[f.mode] != datum for f in with_z):
        raise ValueError("the faces mix altitude modes (absolute and relativeToGround)")
    zs = [f.z for f in with_z if f.z is not None]
    hi = max(zs)
    if len(with_z) == 1:
        # A lone face: the volume stands on the surface (an extrude down to it).
        if "lower" in data or "upper" in data:
            return data.get("lower", "SFC"), data.get("upper", f"{hi:g} M {datum}")
        if hi <= 0:
            raise ValueError(f"a single face at {hi:g} m encloses no volume")
        return "SFC", f"{hi:g} M {datum}"
    lo = min(zs)
    if hi - lo <= FLAT_M:
        raise ValueError(f"its faces are all at {hi:g} m: no height")
    lower = "SFC" if lo <= 0 and datum == "AGL" else f"{lo:g} M {datum}"
    return lower, f"{hi:g} M {datum}"


def _style_type(style: str) -> str:
    return type_from_name(style.lstrip("#").replace("_", " ").replace("-", " "))


def _folders(root: ET.Element) -> dict[int, list[str]]:
    """Each Placemark's enclosing Folder/Document names, innermost first (by ``id``)."""
    out: dict[int, list[str]] = {}

    def walk(e: ET.Element, names: list[str]) -> None:
        tag = _local(e.tag)
        if tag == "Placemark":
            out[id(e)] = names
            return
        if tag in ("Folder", "Document"):
            n = _child(e, "name")
            names = [(n.text or "").strip(), *names] if n is not None else names
        for c in e:
            walk(c, names)

    walk(root, [])
    return out


def _folder_type(names: list[str]) -> str:
    # A folder is a group ("Danger Areas", "CTR"): only its words count, not a designator.
    for n in names:
        for w in _WORD.findall(n.upper()):
            if w in _WORDS:
                return _WORDS[w]
    return ""
