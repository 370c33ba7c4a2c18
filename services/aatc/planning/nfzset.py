"""A set of no-fly zones for global navigation: read from GeoJSON, hashed, made up for tests.

``load_nfz_file`` reads a GeoJSON ``FeatureCollection`` (or a bare list of features, or a
scenario document's ``noFlyZones``) of ``Polygon`` / ``MultiPolygon`` features in lng/lat;
every zone is forbidden at every altitude (altitude limits in ``properties`` are not
applied by the patch matrices: a zone with a floor or ceiling is treated as full height,
the safe side).  A bad feature is an error naming the file and the feature index.

``synthetic_nfz`` makes a reproducible set of zones over a box (circles, rectangles and
L-shapes of 0.3-4 km, plus a few long thin "corridor" zones), used until real airspace is
imported, and by the tests.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from typing import Any

import numpy as np
import shapely

__all__ = ["NfzError", "load_nfz_file", "nfz_hash", "parse_nfz", "synthetic_nfz", "write_nfz"]


class NfzError(ValueError):
    """The NFZ file is unreadable or a feature is malformed; the message names it."""


def parse_nfz(doc: Any, source: str = "<nfz>") -> list[shapely.Geometry]:
    """GeoJSON -> valid lng/lat polygons (see the module docstring)."""
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        feats = doc.get("features")
        where = "features"
    elif isinstance(doc, dict) and "noFlyZones" in doc:
        feats = doc["noFlyZones"]
        where = "noFlyZones"
    elif isinstance(doc, list):
        feats = doc
        where = ""
    else:
        raise NfzError(
            f"{source}: expected a GeoJSON FeatureCollection, a list of features or a "
            "scenario with noFlyZones"
        )
    if not isinstance(feats, list):
        raise NfzError(f"{source}: {where or 'the document'} must be an array of features")
    out: list[shapely.Geometry] = []
    for i, f in enumerate(feats):
        path = f"{source}: {where}[{i}]" if where else f"{source}: [{i}]"
        if not isinstance(f, dict):
            raise NfzError(f"{path}: must be a GeoJSON Feature object")
        geom = f.get("geometry", f if "coordinates" in f else None)
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            raise NfzError(f"{path}.geometry: must be a Polygon or MultiPolygon")
        try:
            g = shapely.geometry.shape(geom)
        except Exception as exc:  # shapely raises several types for bad coordinates
            raise NfzError(f"{path}.geometry: malformed coordinates ({exc})") from None
        coords = shapely.get_coordinates(g)
        if not len(coords) or not np.isfinite(coords).all():
            raise NfzError(f"{path}.geometry: coordinates must be finite numbers")
        if (np.abs(coords[:, 0]) > 180.0).any() or (np.abs(coords[:, 1]) > 90.0).any():
            raise NfzError(f"{path}.geometry: coordinates must be lng -180..180, lat -90..90")
        if not g.is_valid:
            g = shapely.make_valid(g)
        polys = [p for p in getattr(g, "geoms", [g]) if isinstance(p, shapely.Polygon)]
        polys += [
            q
            for p in getattr(g, "geoms", [])
            if isinstance(p, shapely.MultiPolygon)
            for q in p.geoms
        ]
        if not polys or all(p.area == 0.0 for p in polys):
            raise NfzError(f"{path}.geometry: the polygon has no area")
        out.extend(p for p in polys if p.area > 0.0)
    return out


def load_nfz_file(path: str | os.PathLike[str]) -> list[shapely.Geometry]:
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except OSError as exc:
        raise NfzError(f"{path}: cannot read: {exc.strerror}") from None
    except ValueError as exc:
        raise NfzError(f"{path}: not valid JSON: {exc}") from None
    return parse_nfz(doc, str(path))


def nfz_hash(zones: list[shapely.Geometry]) -> str:
    """Content hash of a zone set, independent of the order of its features."""
    h = hashlib.sha256()
    for w in sorted(shapely.to_wkb(shapely.normalize(z), hex=False) for z in zones):
        h.update(len(w).to_bytes(8, "little"))
        h.update(w)
    return h.hexdigest()


def write_nfz(zones: list[shapely.Geometry], path: str | os.PathLike[str]) -> None:
    feats = [
        {
            "type": "Feature",
            "properties": {"name": f"synthetic-{i}"},
            "geometry": json.loads(shapely.to_geojson(z)),
        }
        for i, z in enumerate(zones)
    ]
    with open(path, "w", encoding="utf-8") as fh:
        json.dump({"type": "FeatureCollection", "features": feats}, fh)


def synthetic_nfz(
    bbox: tuple[float, float, float, float],
    zones: int = 60,
    seed: int = 1,
    keep_clear: list[tuple[float, float]] | None = None,
) -> list[shapely.Geometry]:
    """A reproducible made-up zone set over (west, south, east, north), in lng/lat.

    ``keep_clear`` points (lng, lat) stay at least 1 km outside every zone (route ends).
    """
    w, s, e, n = bbox
    rng = np.random.default_rng(seed)
    lat0 = 0.5 * (s + n)
    m_lng = 1.0 / (111_320.0 * math.cos(math.radians(lat0)))
    m_lat = 1.0 / 110_574.0
    clear = [shapely.Point(p) for p in keep_clear or []]
    out: list[shapely.Geometry] = []
    tries = 0
    while len(out) < zones and tries < 50 * zones:
        tries += 1
        cx = rng.uniform(w, e)
        cy = rng.uniform(s, n)
        kind = rng.choice(["circle", "rect", "ell", "bar"], p=[0.4, 0.3, 0.2, 0.1])
        size_m = rng.uniform(300.0, 4000.0)
        if kind == "circle":
            g = shapely.Point(0, 0).buffer(size_m / 2, quad_segs=6)
        elif kind == "rect":
            g = shapely.box(-size_m / 2, -size_m / 3, size_m / 2, size_m / 3)
        elif kind == "ell":
            a = size_m / 2
            g = shapely.Polygon(
                [(-a, -a), (a, -a), (a, -a / 3), (-a / 3, -a / 3), (-a / 3, a), (-a, a)]
            )
        else:
            g = shapely.box(-1.5 * size_m, -150.0, 1.5 * size_m, 150.0)
        g = shapely.affinity.rotate(g, float(rng.uniform(0, 180)), origin=(0, 0))
        g = shapely.transform(g, lambda c, cx=cx, cy=cy: np.column_stack(
            [cx + c[:, 0] * m_lng, cy + c[:, 1] * m_lat]
        ))  # fmt: skip
        if any(g.distance(p) < 1000.0 * max(m_lng, m_lat) for p in clear):
            continue
        out.append(g)
    return out
