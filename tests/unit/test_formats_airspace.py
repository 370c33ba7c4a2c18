"""Airspace formats: 3-D KML/KMZ volumes, holes, ED-269/ED-318, OpenAIR forms, the CLI."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import shapely

from aatc.geo.frame import LocalFrame
from aatc.scenario.airspace import AirspaceError, guess_format, import_airspace, parse_altitude
from aatc.scenario.formats.kml import type_from_name
from aatc.scenario.io import parse_scenario

KML_HEAD = '<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2">'


def _square(lng: float, lat: float, d: float) -> list[tuple[float, float]]:
    return [(lng, lat), (lng + d, lat), (lng + d, lat + d), (lng, lat + d), (lng, lat)]


def _coords(ring: list[tuple[float, float]], z: float) -> str:
    return " ".join(f"{x:.6f},{y:.6f},{z:g}" for x, y in ring)


def _face(ring: list[tuple[float, float]], z: float, mode: str, hole=None) -> str:
    inner = ""
    if hole is not None:
        inner = (
            "<innerBoundaryIs><LinearRing><coordinates>"
            f"{_coords(hole, z)}</coordinates></LinearRing></innerBoundaryIs>"
        )
    return (
        f"<Polygon><altitudeMode>{mode}</altitudeMode><outerBoundaryIs><LinearRing>"
        f"<coordinates>{_coords(ring, z)}</coordinates></LinearRing></outerBoundaryIs>"
        f"{inner}</Polygon>"
    )


def _wall(a: tuple[float, float], b: tuple[float, float], lo: float, hi: float, mode: str) -> str:
    pts = [(*a, lo), (*b, lo), (*b, hi), (*a, hi), (*a, lo)]
    c = " ".join(f"{x:.6f},{y:.6f},{z:g}" for x, y, z in pts)
    return (
        f"<Polygon><altitudeMode>{mode}</altitudeMode><outerBoundaryIs><LinearRing>"
        f"<coordinates>{c}</coordinates></LinearRing></outerBoundaryIs></Polygon>"
    )


def volume_placemark(name, ring, lo, hi, mode="absolute", hole=None, style="") -> str:
    """One volume as national 3-D exports write it: bottom and top faces plus a wall a side."""
    walls = "".join(_wall(ring[k], ring[k + 1], lo, hi, mode) for k in range(len(ring) - 1))
    su = f"<styleUrl>{style}</styleUrl>" if style else ""
    return (
        f"<Placemark><name>{name}</name>{su}<MultiGeometry>"
        f"{_face(ring, lo, mode, hole)}{_face(ring, hi, mode, hole)}{walls}"
        "</MultiGeometry></Placemark>"
    )


def national_kml(placemarks: list[str]) -> str:
    return KML_HEAD + "<Document>" + "".join(placemarks) + "</Document></kml>"


HOLE = [(-0.145, 51.505), (-0.145, 51.508), (-0.142, 51.508), (-0.142, 51.505), (-0.145, 51.505)]
VOLUMES = [
    volume_placemark("EG R157 HYDE PARK", _square(-0.15, 51.50, 0.01), 0, 426.72, hole=HOLE),
    volume_placemark("EG D005A PREDANNACK", _square(-5.2, 50.0, 0.05), 0, 1524),
    volume_placemark("EG P111 CITY", _square(-0.1, 51.51, 0.005), 0, 762, "relativeToGround"),
    volume_placemark("LONDON CITY CTR", _square(0.0, 51.48, 0.05), 0, 762),
    volume_placemark("STAPLEFORD ATZ", _square(0.15, 51.65, 0.02), 0, 609.6, style="#atz"),
    volume_placemark("AREA 51", _square(0.3, 51.3, 0.02), 100, 500, style="#restricted"),
    volume_placemark("SOMEWHERE", _square(0.5, 51.3, 0.02), 100, 500),
]


def test_a_3d_national_kml_makes_one_zone_per_volume_with_its_band_and_hole() -> None:
    res = import_airspace(national_kml(VOLUMES), "kml", types=["ALL"])
    assert res.read == 7 and not res.skipped
    assert res.dropped["KML wall polygons (the faces give the band)"] == 7 * 4
    by = {f["properties"]["name"]: f["properties"] for f in res.features}
    assert {k: v["type"] for k, v in by.items()} == {
        "EG R157 HYDE PARK": "R", "EG D005A PREDANNACK": "D", "EG P111 CITY": "P",
        "LONDON CITY CTR": "CTR", "STAPLEFORD ATZ": "ATZ", "AREA 51": "R", "SOMEWHERE": "",
    }  # fmt: skip
    hp = by["EG R157 HYDE PARK"]
    assert hp["lowerM"] == 0 and hp["upperM"] == pytest.approx(426.72)
    assert hp["upperDatum"] == "AMSL"
    assert by["EG P111 CITY"]["upperDatum"] == "AGL" and by["EG P111 CITY"]["lowerDatum"] == "SFC"
    assert by["AREA 51"]["lowerM"] == 100 and by["AREA 51"]["upperM"] == 500
    hyde = next(f for f in res.features if f["properties"]["name"] == "EG R157 HYDE PARK")
    rings = hyde["geometry"]["coordinates"]
    assert len(rings) == 2  # the exterior and its hole
    assert shapely.Polygon(rings[0], rings[1:]).area == pytest.approx(0.01**2 - 0.003**2)
    assert "3 of other types" not in res.summary() and "28 KML wall polygons" in res.summary()
    # The default types: P, R, D, ATZ, FRZ (the CTR and the untyped volume left out).
    res = import_airspace(national_kml(VOLUMES), "kml")
    assert len(res.features) == 5 and res.other_types == {"CTR": 1, "(none)": 1}
    # The hole survives into a scenario: a drone may start inside it.
    wps = [{"lng": -0.1435, "lat": 51.5065, "alt": 50}, {"lng": -0.1431, "lat": 51.5069, "alt": 50}]
    drone = {"uid": "d", "startTime": 0, "waypoints": wps}
    doc = {"name": "hole", "timeLimit": 60, "noFlyZones": [hyde], "drones": [drone]}
    sc = parse_scenario(doc)
    assert len(sc.no_fly_zones[0].holes) == 1


def test_a_file_of_many_volumes_counts_match() -> None:
    rng = np.random.default_rng(3)
    marks = []
    for k in range(120):
        prefix = ("EG R", "EG D", "LF R", "ED R")[k % 4]
        lng, lat = rng.uniform(-3, 3), rng.uniform(48, 54)
        marks.append(volume_placemark(f"{prefix}{100 + k} X", _square(lng, lat, 0.02), 0, 300))
    res = import_airspace(national_kml(marks), "kml")
    assert res.read == 120 and len(res.features) == 120 and not res.skipped
    assert res.dropped == {"KML wall polygons (the faces give the band)": 480}
    kinds = {f["properties"]["type"] for f in res.features}
    assert kinds == {"R", "D"}


def test_types_from_the_folders_a_volume_is_in() -> None:
    marks = "".join(volume_placemark(f"AREA {k}", _square(k, 51, 0.01), 0, 300) for k in range(3))
    misc = volume_placemark("EG R1 X", _square(5, 51, 0.01), 0, 300) + volume_placemark(
        "OTHER", _square(6, 51, 0.01), 0, 300
    )
    kml = (
        f"{KML_HEAD}<Document><name>UK airspace</name><Folder><name>Danger Areas</name>{marks}"
        f"</Folder><Folder><name>Misc</name>{misc}</Folder></Document></kml>"
    )
    res = import_airspace(kml, "kml", types=["ALL"])
    assert [f["properties"]["type"] for f in res.features] == ["D", "D", "D", "R", ""]


def test_flat_kml_extruded_face_sloped_polygon_and_unsafe_xml() -> None:
    flat = (
        KML_HEAD + "<Document><Placemark><name>Lone top</name><Polygon><extrude>1</extrude>"
        "<altitudeMode>relativeToGround</altitudeMode><outerBoundaryIs><LinearRing><coordinates>"
        + _coords(_square(0, 51, 0.01), 120)
        + "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        "<Placemark><name>Ramp</name><Polygon><altitudeMode>absolute</altitudeMode>"
        "<outerBoundaryIs><LinearRing><coordinates>0,52,0 0.01,52,0 0.01,52.01,300 0,52.01,300 "
        "0,52,0</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        "<Placemark><name>Label</name><Point><coordinates>0,51</coordinates></Point></Placemark>"
        "</Document></kml>"
    )
    res = import_airspace(flat, "kml", types=["ALL"])
    assert [f["properties"]["name"] for f in res.features] == ["Lone top"]
    p = res.features[0]["properties"]
    assert p["lowerDatum"] == "SFC" and p["upperM"] == 120 and p["upperDatum"] == "AGL"
    assert len(res.skipped) == 1 and "'Ramp'" in res.skipped[0] and "neither" in res.skipped[0]
    assert res.dropped["KML placemarks without a polygon"] == 1
    bomb = '<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY a "aaaa">]><kml>&a;</kml>'
    with pytest.raises(AirspaceError, match="DOCTYPE"):
        import_airspace(bomb, "kml")


def _kmz(kml: str) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("doc.kml", kml)
        z.writestr("files/icon.png", b"\x89PNG")
    return buf.getvalue()


def _aatc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_kmz_types_and_nothing_kept(tmp_path: Path) -> None:
    src = tmp_path / "uk.kmz"
    src.write_bytes(_kmz(national_kml(VOLUMES)))
    out = tmp_path / "nfz.geojson"
    proc = _aatc("import", "airspace", str(src), "--types", "R,CTR", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "kmz:" in proc.stdout and "3 no-fly zone(s) written (CTR 1, R 2)" in proc.stdout
    assert "28 KML wall polygons" in proc.stdout
    names = sorted(f["properties"]["name"] for f in json.loads(out.read_text())["features"])
    assert names == ["AREA 51", "EG R157 HYDE PARK", "LONDON CITY CTR"]
    # A box over nothing: exit 2, the reason, and no file written.
    out2 = tmp_path / "none.geojson"
    proc = _aatc("import", "airspace", str(src), "--bbox", "10,10,11,11", "-o", str(out2))
    assert proc.returncode == 2 and "no zone kept" in proc.stderr and "--bbox" in proc.stderr
    assert not out2.exists()
    broken = tmp_path / "broken.kmz"
    broken.write_bytes(b"PK\x03\x04garbage")
    proc = _aatc("import", "airspace", str(broken), "-o", str(out2))
    assert proc.returncode == 2 and "broken.kmz" in proc.stderr and "Traceback" not in proc.stderr


def test_type_from_name() -> None:
    assert type_from_name("EG R157 HYDE PARK") == "R"
    assert type_from_name("EGD005A") == "D"
    assert type_from_name("LF-R 45 A") == "R"
    assert type_from_name("ED R-138") == "R"
    assert type_from_name("EGLL LONDON HEATHROW CTR") == "CTR"
    assert type_from_name("EDDF") == ""


# ------------------------------------------------------------------------------------------
# GeoJSON holes and MultiPolygons


def test_geojson_holes_and_multipolygon_parts_are_kept() -> None:
    outer = [[0, 51], [0.1, 51], [0.1, 51.1], [0, 51.1], [0, 51]]
    hole = [[0.02, 51.02], [0.02, 51.05], [0.05, 51.05], [0.05, 51.02], [0.02, 51.02]]
    far = [[1, 51], [1.1, 51], [1.1, 51.1], [1, 51.1], [1, 51]]
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "ring", "type": "R"},
         "geometry": {"type": "Polygon", "coordinates": [outer, hole]}},
        {"type": "Feature", "properties": {"name": "two", "type": "P"},
         "geometry": {"type": "MultiPolygon", "coordinates": [[outer, hole], [far]]}},
        {"type": "Feature", "properties": {"name": "badhole", "type": "P"},
         "geometry": {"type": "Polygon", "coordinates": [outer, hole[:-1]]}},
    ]}  # fmt: skip
    res = import_airspace(json.dumps(doc), "geojson")
    names = [f["properties"]["name"] for f in res.features]
    assert names == ["ring", "two #1", "two #2"]
    assert [len(f["geometry"]["coordinates"]) for f in res.features] == [2, 2, 1]
    assert len(res.skipped) == 1 and "badhole" in res.skipped[0] and "hole 0" in res.skipped[0]
    # GeoJSON's right-hand rule on the way out: exterior ccw, hole cw.
    ext, h = res.features[0]["geometry"]["coordinates"]
    assert shapely.LinearRing(ext).is_ccw and not shapely.LinearRing(h).is_ccw


# ------------------------------------------------------------------------------------------
# ED-269 and ED-318

ED269 = {
    "title": "test zones",
    "features": [
        {
            "identifier": "UK-001", "country": "GBR", "name": "Stadium", "type": "COMMON",
            "restriction": "PROHIBITED", "reason": ["SENSITIVE"],
            "applicability": [{"permanent": "NO", "startDateTime": "2026-06-01T12:00:00Z",
                               "endDateTime": "2026-06-01T18:00:00Z"}],
            "geometry": [{"uomDimensions": "M", "lowerLimit": 0, "lowerVerticalReference": "AGL",
                          "upperLimit": 120, "upperVerticalReference": "AGL",
                          "horizontalProjection": {"type": "Circle", "center": [-0.28, 51.556],
                                                   "radius": 800}}],
        },
        {
            "identifier": "UK-002", "country": "GBR", "name": "Prison", "type": "COMMON",
            "restriction": "REQ_AUTHORISATION",
            "applicability": [{"permanent": "YES"}],
            "geometry": [{"uomDimensions": "FT", "lowerLimit": 0, "lowerVerticalReference": "AGL",
                          "upperLimit": 400, "upperVerticalReference": "AMSL",
                          "horizontalProjection": {"type": "Polygon", "coordinates": [
                              [[-0.2, 51.5], [-0.19, 51.5], [-0.19, 51.51], [-0.2, 51.51],
                               [-0.2, 51.5]]]}},
                         {"uomDimensions": "M", "lowerLimit": 50, "lowerVerticalReference": "WGS84",
                          "upperLimit": 200, "upperVerticalReference": "WGS84",
                          "horizontalProjection": {"type": "Polygon", "coordinates": [
                              [[-0.3, 51.5], [-0.29, 51.5], [-0.29, 51.51], [-0.3, 51.51],
                               [-0.3, 51.5]]]}}],
        },
        {"identifier": "UK-003", "name": "Bad", "restriction": "PROHIBITED",
         "geometry": [{"uomDimensions": "YARDS", "lowerLimit": 0, "upperLimit": 10,
                       "horizontalProjection": {"type": "Circle", "center": [0, 51],
                                                "radius": 5}}]},
        {"identifier": "UK-004", "name": "Info", "restriction": "NO_RESTRICTION",
         "geometry": [{"uomDimensions": "M", "lowerLimit": 0, "upperLimit": 10,
                       "horizontalProjection": {"type": "Circle", "center": [0, 51],
                                                "radius": 50}}]},
    ],
}  # fmt: skip


def test_ed269_circles_polygons_bands_and_times() -> None:
    text = json.dumps(ED269)
    assert guess_format("zones.json", text) == "ed269"
    res = import_airspace(text, "ed269")
    by = {f["properties"]["name"]: f for f in res.features}
    assert sorted(by) == ["Prison #1", "Prison #2", "Stadium"]
    st = by["Stadium"]["properties"]
    assert st["type"] == "P" and st["upperM"] == 120 and st["upperDatum"] == "AGL"
    assert st["startTime"] == "2026-06-01T12:00:00Z" and st["endTime"] == "2026-06-01T18:00:00Z"
    assert st["identifier"] == "UK-001" and st["country"] == "GBR"
    # The circle's polygon stays within 1 m of the 800 m circle.
    ring = np.array(by["Stadium"]["geometry"]["coordinates"][0])
    frame = LocalFrame.around(-0.28, 51.556)
    r = np.hypot(*frame.xy(ring[:, 0], ring[:, 1]).T)
    assert np.all(np.abs(r - 800.0) < 0.3)
    poly = shapely.Polygon(frame.xy(ring[:, 0], ring[:, 1]))
    # Every chord within 1 m of the circle: the boundary's nearest point to the centre.
    assert poly.exterior.distance(shapely.Point(0, 0)) > 800.0 - 1.05
    assert np.pi * 800**2 - 2 / 3 * 2 * np.pi * 800 * 1.05 < poly.area < np.pi * 800**2
    p1, p2 = by["Prison #1"]["properties"], by["Prison #2"]["properties"]
    assert p1["type"] == "R" and p1["upperM"] == pytest.approx(121.92) and "startTime" not in p1
    assert p1["upperDatum"] == "AMSL" and p1["lowerDatum"] == "SFC"
    assert p2["lowerM"] == 50 and p2["lowerVerticalReference"] == "WGS84"
    assert len(res.skipped) == 1 and "'Bad'" in res.skipped[0] and "uom" in res.skipped[0]
    assert res.other_types == {"INFO": 1}


def test_ed318_layered_geojson() -> None:
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"identifier": "X1", "name": "Fair", "country": "FRA",
                                           "restriction": "PROHIBITED",
                                           "limitedApplicability": [
                                               {"startDateTime": "2026-07-14T08:00:00+02:00",
                                                "endDateTime": "2026-07-14T23:00:00+02:00"}]},
         "geometry": {"type": "Point", "coordinates": [2.35, 48.85],
                      "extent": {"subType": "Circle", "radius": 300},
                      "layer": {"upper": 150, "upperReference": "AGL", "lower": 0,
                                "lowerReference": "AGL", "uom": "m"}}},
        {"type": "Feature", "properties": {"identifier": "X2", "name": "Base",
                                           "restriction": "REQ_AUTHORISATION"},
         "geometry": {"type": "Polygon",
                      "coordinates": [[[2.0, 48.0], [2.1, 48.0], [2.1, 48.1], [2.0, 48.0]]],
                      "layer": {"upper": 1000, "upperReference": "AMSL", "lower": 0,
                                "lowerReference": "AGL", "uom": "ft"}}},
        {"type": "Feature", "properties": {"name": "No layer", "restriction": "PROHIBITED"},
         "geometry": {"type": "Polygon",
                      "coordinates": [[[2.0, 48.0], [2.1, 48.0], [2.1, 48.1], [2.0, 48.0]]]}},
    ]}  # fmt: skip
    text = json.dumps(doc)
    assert guess_format("zones.json", text) == "ed318"
    res = import_airspace(text, "ed318")
    by = {f["properties"]["name"]: f["properties"] for f in res.features}
    assert by["Fair"]["type"] == "P" and by["Fair"]["upperM"] == 150
    assert by["Fair"]["startTime"] == "2026-07-14T06:00:00Z"
    assert by["Base"]["upperM"] == pytest.approx(304.8) and by["Base"]["upperDatum"] == "AMSL"
    assert len(res.skipped) == 1 and "'No layer'" in res.skipped[0] and "layer" in res.skipped[0]


def test_ed269_not_an_ed269_file_is_clear() -> None:
    with pytest.raises(AirspaceError, match="features"):
        import_airspace('{"title": 1}', "ed269")


# ------------------------------------------------------------------------------------------
# OpenAIR forms


OPENAIR = """
* altitude forms and an airway
AC R
AN EG R999 STD
AL 2000ft STD
AH FL 65
DP 51:30:00 N 000:10:00 W
DP 51:31:00 N 000:10:00 W
DP 51:31:00 N 000:09:00 W
AC Q
AN DANGER GND UNL
AL GND
AH UNL
SP 0,1,0,0,255
V X=51:30:00 N 000:00:00 E
DC 1
AC A
AN AIRWAY L9
AL FL 45
AH FL 195
V W=5
DY 51:00:00 N 001:00:00 W
DY 51:20:00 N 001:00:00 W
DY 51:30:00 N 000:40:00 W
AC R
AN NO WIDTH
AL SFC
AH 1000ft AMSL
DY 51:00:00 N 001:00:00 W
DY 51:20:00 N 001:00:00 W
"""


def test_openair_std_gnd_unl_fl_and_airways() -> None:
    res = import_airspace(OPENAIR, "openair", types=["ALL"])
    by = {f["properties"]["name"]: f for f in res.features}
    assert sorted(by) == ["AIRWAY L9", "DANGER GND UNL", "EG R999 STD"]
    std = by["EG R999 STD"]["properties"]
    assert std["lowerDatum"] == "FL" and std["lowerM"] == pytest.approx(609.6)
    assert std["upperDatum"] == "FL" and std["upperM"] == pytest.approx(1981.2)
    d = by["DANGER GND UNL"]["properties"]
    assert d["type"] == "D" and d["lowerDatum"] == "SFC" and "upperM" not in d
    awy = by["AIRWAY L9"]
    ring = np.array(awy["geometry"]["coordinates"][0])
    frame = LocalFrame.around(-1.0, 51.2)
    poly = shapely.Polygon(frame.xy(ring[:, 0], ring[:, 1]))
    line = shapely.LineString(
        frame.xy(np.array([-1.0, -1.0, -2 / 3]), np.array([51, 51 + 1 / 3, 51.5]))
    )
    # 5 nm wide: every boundary point 2.5 nm from the centre line (flat ends at the ends).
    assert poly.buffer(1.0).contains(line)
    assert line.hausdorff_distance(poly.exterior) == pytest.approx(2.5 * 1852, rel=0.01)
    assert len(res.skipped) == 1 and "NO WIDTH" in res.skipped[0] and "V W=" in res.skipped[0]
    assert res.dropped["OpenAIR SP records"] == 1


@pytest.mark.parametrize(
    ("text", "metres", "datum"),
    [("FL 65", 1981.2, "FL"), ("6500ft STD", 1981.2, "FL"), ("GND", 0.0, "SFC"),
     ("MSL", 0.0, "AMSL"), ("1500 AAL", 457.2, "AGL"), ("300 m ASFC", 300.0, "AGL")],
)  # fmt: skip
def test_altitude_forms(text: str, metres: float, datum: str) -> None:
    m, d = parse_altitude(text)
    assert m == pytest.approx(metres) and d == datum
    assert parse_altitude("UNL", upper=True) == (None, "UNL")
