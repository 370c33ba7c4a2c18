"""Airspace import: YAIXM, OpenAIR, KML, GeoJSON readers, bad records, and the real UK file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aatc.geo.curves import local_radii_m
from aatc.geo.frame import LocalFrame
from aatc.scenario.airspace import AirspaceError, import_airspace, parse_altitude
from aatc.scenario.io import parse_scenario

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data"
UK = DATA / "uk_airspace_yaixm.yaml"
#: A 40 km box over central London (Charing Cross at its centre).
LONDON_40KM = (-0.4162, 51.3275, 0.1610, 51.6869)


def _dist_m(lnglat: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
    frame = LocalFrame.around(*centre)
    return np.hypot(*frame.xy(lnglat[:, 0], lnglat[:, 1]).T)


YAIXM = """
airspace:
- name: TEST ATZ
  type: ATZ
  geometry:
  - upper: 2000 ft
    lower: SFC
    boundary:
    - circle:
        radius: 2 nm
        centre: 513000N 0000000W
- name: TEST DANGER
  type: D
  geometry:
  - upper: FL65
    lower: 500 ft
    boundary:
    - line:
      - 513000N 0010000W
      - 513100N 0010000W
    - arc:
        dir: cw
        radius: 1 nm
        centre: 513030N 0010000W
        to: 513000N 0010000W
- name: BAD ALTITUDE
  type: R
  geometry:
  - upper: lots
    lower: SFC
    boundary:
    - circle:
        radius: 1 nm
        centre: 513000N 0000500W
- name: TEST CTR
  type: CTR
  geometry:
  - upper: 2500 ft
    lower: SFC
    boundary:
    - circle:
        radius: 5 nm
        centre: 513000N 0000000W
"""


def test_parse_altitude_datums() -> None:
    assert parse_altitude("SFC") == (0.0, "SFC")
    assert parse_altitude("FL65") == pytest.approx((6500 * 0.3048, "FL"))
    assert parse_altitude("2500 ft") == pytest.approx((762.0, "AMSL"))
    assert parse_altitude("1500ft MSL") == pytest.approx((457.2, "AMSL"))
    assert parse_altitude("400 ft AGL") == pytest.approx((121.92, "AGL"))
    assert parse_altitude("300 m") == (300.0, "AMSL")
    assert parse_altitude("UNL", upper=True) == (None, "UNL")
    for bad in ("lots", "", "FL", "12 parsecs"):
        with pytest.raises(ValueError, match="unparseable"):
            parse_altitude(bad)


def test_yaixm_circle_arc_limits_and_skips() -> None:
    res = import_airspace(YAIXM, "yaixm")
    names = [f["properties"]["name"] for f in res.features]
    # Default types: the ATZ and the danger area; the CTR is controlled, not forbidden.
    assert names == ["TEST ATZ", "TEST DANGER"]
    assert res.other_types == {"CTR": 1}
    assert len(res.skipped) == 1 and "airspace[2]" in res.skipped[0]
    assert "BAD ALTITUDE" in res.skipped[0] and "unparseable altitude 'lots'" in res.skipped[0]
    atz, dng = res.features
    p = atz["properties"]
    assert p["lowerM"] == 0 and p["lowerDatum"] == "SFC"
    assert p["upperM"] == pytest.approx(609.6) and p["upperDatum"] == "AMSL"
    ring = np.array(atz["geometry"]["coordinates"][0])
    d = _dist_m(ring, (0.0, 51.5))
    assert np.all(np.abs(d - 3704.0) < 3.0)  # 2 nm, vertices on the circle
    # Chord sag within the 2 m tolerance: midpoints no more than 2 m inside.
    mid = (ring[1:] + ring[:-1]) / 2
    assert np.all(3704.0 - _dist_m(mid, (0.0, 51.5)) < 2.5)
    q = dng["properties"]
    assert q["lowerM"] == pytest.approx(152.4) and q["upperDatum"] == "FL"
    assert q["upperM"] == pytest.approx(1981.2)
    # The line runs S -> N along 1 deg W; the cw arc from N back to S about the line's
    # midpoint bulges east by its radius (30" of latitude, 927 m): a half disc.
    ring = np.array(dng["geometry"]["coordinates"][0])
    assert ring[:, 0].min() == pytest.approx(-1.0, abs=1e-9)  # the straight edge is the west
    east_m = (ring[:, 0].max() + 1.0) * np.radians(1) * 6_390_000 * np.cos(np.radians(51.508))
    assert east_m == pytest.approx(926.6, abs=5.0)
    # Every written feature is a valid scenario NFZ, its band honoured by the loader.
    sc = parse_scenario({"name": "t", "timeLimit": 1, "drones": [], "noFlyZones": res.features})
    assert sc.no_fly_zones[1].lower_m == pytest.approx(152.4)


def test_types_all_and_bbox() -> None:
    res = import_airspace(YAIXM, "yaixm", types=["ALL"], bbox=(-0.2, 51.4, 0.2, 51.6))
    assert sorted(f["properties"]["name"] for f in res.features) == ["TEST ATZ", "TEST CTR"]
    assert res.outside_bbox == 1  # the danger area at 1 deg W


OPENAIR = """* test file
AC R
AN TEST RESTRICTED
AL SFC
AH 1000ft MSL
V X=51:30:00 N 000:10:00 W
DC 1

AC Q
AN TEST DANGER ARC
AL 500ft
AH FL45
DP 51:30:00 N 000:20:00 W
DP 51:31:00 N 000:20:00 W
V D=+
V X=51:30:30 N 000:20:00 W
DB 51:31:00 N 000:20:00 W, 51:30:00 N 000:20:00 W

AC P
AN TEST SECTOR
AL SFC
AH 500ft AGL
V X=51:30:00 N 000:00:00 E
DP 51:30:00 N 000:00:00 E
DA 1,0,90

AC R
AN BROKEN
AL 1000ft
AH ten thousand
DP 51:30:00 N 000:30:00 W
DP 51:31:00 N 000:30:00 W
DP 51:31:00 N 000:31:00 W
"""


def test_openair() -> None:
    res = import_airspace(OPENAIR, "openair")
    names = [f["properties"]["name"] for f in res.features]
    assert names == ["TEST RESTRICTED", "TEST DANGER ARC", "TEST SECTOR"]
    assert [f["properties"]["type"] for f in res.features] == ["R", "D", "P"]
    # DA 1,0,90 clockwise: the quarter disc north-east of its centre.
    sector = np.array(res.features[2]["geometry"]["coordinates"][0])
    # East/north in metres of true bearings (a UTM frame is turned by its grid convergence).
    my, mx = local_radii_m(51.5)
    xy = np.radians(sector - [0.0, 51.5]) * [mx, my]
    assert (xy > -0.1).all() and np.hypot(*xy.T).max() == pytest.approx(1852.0, abs=1.0)
    assert res.features[2]["properties"]["upperDatum"] == "AGL"
    ring = np.array(res.features[0]["geometry"]["coordinates"][0])
    assert np.all(np.abs(_dist_m(ring, (-10 / 60, 51.5)) - 1852.0) < 3.0)
    assert res.features[1]["properties"]["upperM"] == pytest.approx(4500 * 0.3048)
    assert len(res.skipped) == 1 and "'BROKEN'" in res.skipped[0] and "line " in res.skipped[0]


KML = """<?xml version="1.0"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document>
<Placemark><name>Stadium</name>
 <ExtendedData><Data name="type"><value>R</value></Data>
  <Data name="lower"><value>SFC</value></Data><Data name="upper"><value>400 ft AGL</value></Data>
 </ExtendedData>
 <Polygon><outerBoundaryIs><LinearRing><coordinates>
  -0.10,51.50 -0.09,51.50 -0.09,51.51 -0.10,51.51 -0.10,51.50
 </coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
<Placemark><name>Open ring</name>
 <ExtendedData><Data name="type"><value>P</value></Data></ExtendedData>
 <Polygon><outerBoundaryIs><LinearRing><coordinates>
  -0.20,51.50 -0.19,51.50 -0.19,51.51 -0.20,51.51
 </coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
</Document></kml>
"""


def test_kml_and_an_unclosed_ring() -> None:
    res = import_airspace(KML, "kml")
    assert [f["properties"]["name"] for f in res.features] == ["Stadium"]
    p = res.features[0]["properties"]
    assert p["upperM"] == pytest.approx(121.92) and p["upperDatum"] == "AGL"
    assert len(res.skipped) == 1
    assert "Placemark 1 ('Open ring')" in res.skipped[0] and "not closed" in res.skipped[0]


def test_geojson_ed269_limits_unclosed_and_bad_altitude() -> None:
    square = [[-0.1, 51.5], [-0.09, 51.5], [-0.09, 51.51], [-0.1, 51.51], [-0.1, 51.5]]
    doc = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {"name": "ok", "type": "R", "lowerLimit": 0,
             "upperLimit": 120, "uomDimensions": "M", "lowerVerticalReference": "AGL",
             "upperVerticalReference": "AGL"},
             "geometry": {"type": "Polygon", "coordinates": [square]}},
            {"type": "Feature", "properties": {"name": "open", "type": "R"},
             "geometry": {"type": "Polygon", "coordinates": [square[:-1]]}},
            {"type": "Feature", "properties": {"name": "alt", "type": "P", "upper": "high"},
             "geometry": {"type": "Polygon", "coordinates": [square]}},
            {"type": "Feature", "properties": {"name": "disc", "type": "P", "radiusM": 500},
             "geometry": {"type": "Point", "coordinates": [-0.1, 51.5]}},
        ],
    }  # fmt: skip
    res = import_airspace(json.dumps(doc), "geojson")
    assert [f["properties"]["name"] for f in res.features] == ["ok", "disc"]
    assert res.features[0]["properties"]["upperM"] == 120
    assert "upperM" not in res.features[1]["properties"]  # unlimited ceiling
    assert any("features[1] ('open')" in s and "not closed" in s for s in res.skipped)
    assert any("features[2] ('alt')" in s and "unparseable" in s for s in res.skipped)


@pytest.mark.parametrize(
    ("fmt", "text", "match"),
    [
        ("yaixm", "just: [a, list", "not YAML"),
        ("yaixm", "foo: 1", "no top-level 'airspace'"),
        ("geojson", "AC R\nAN x", "not JSON"),
        ("kml", "{}", "not XML"),
        ("kml", "<gpx></gpx>", "not KML"),
        ("openair", "hello\nworld", "no 'AC' record"),
        ("shapefile", "", "unknown format"),
    ],
)
def test_wrong_format_is_a_clear_error(fmt: str, text: str, match: str) -> None:
    with pytest.raises(AirspaceError, match=match):
        import_airspace(text, fmt)


def test_cli_prints_counts_and_skips(tmp_path: Path) -> None:
    src = tmp_path / "a.yaml"
    src.write_text(YAIXM)
    out = tmp_path / "nfz.geojson"
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "import", "airspace", str(src), "-o", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "2 no-fly zone(s) written" in proc.stdout and "1 skipped as bad" in proc.stdout
    assert "BAD ALTITUDE" in proc.stderr
    assert len(json.loads(out.read_text())["features"]) == 2
    bad = tmp_path / "b.yaml"
    bad.write_text("foo: 1")
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "import", "airspace", str(bad), "-o", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "b.yaml" in proc.stderr


def _uk() -> str:
    if not UK.exists():
        pytest.skip(f"real data not found at {UK} (../shared/data relative to the repository)")
    return UK.read_text()


def test_the_real_uk_file_imports() -> None:
    res = import_airspace(_uk(), "yaixm", types=["ALL"])
    assert res.read == 1053  # 702 volumes, some in several parts
    # One volume is skipped: R219's second arc is published ccw where the shape needs cw.
    assert len(res.skipped) == 1 and "R219 SANDRINGHAM HOUSE" in res.skipped[0]
    assert len(res.features) == 1052


def test_central_london_zones_match_their_published_definitions() -> None:
    res = import_airspace(_uk(), "yaixm", bbox=LONDON_40KM)
    by_name = {f["properties"]["name"]: f for f in res.features}
    assert sorted(by_name) == ["BIGGIN HILL", "ELSTREE", "STAPLEFORD"]
    # UK AIP AD 2 / ENR 2.2: ATZ circles, radius from the aerodrome reference point, SFC to
    # 2,000 ft above aerodrome level (given here as AMSL).
    published = {
        "ELSTREE": ((-(19 / 60 + 33 / 3600), 51 + 39 / 60 + 21 / 3600), 2.0, 2332),
        "BIGGIN HILL": ((1 / 60 + 57 / 3600, 51 + 19 / 60 + 51 / 3600), 2.5, 2584),
        "STAPLEFORD": ((9 / 60 + 22 / 3600, 51 + 39 / 60 + 9 / 3600), 2.0, 2185),
    }
    for name, (centre, radius_nm, upper_ft) in published.items():
        f = by_name[name]
        p = f["properties"]
        assert p["type"] == "ATZ" and p["lowerDatum"] == "SFC" and p["lowerM"] == 0
        assert p["upperM"] == pytest.approx(upper_ft * 0.3048, abs=0.01)
        ring = np.array(f["geometry"]["coordinates"][0])
        d = _dist_m(ring, centre)
        assert np.all(np.abs(d - radius_nm * 1852.0) < 3.0), name
        assert np.allclose(ring.mean(axis=0), centre, atol=2e-4)
    # The controlled zones are there, but not no-fly zones by default.
    every = import_airspace(_uk(), "yaixm", bbox=LONDON_40KM, types=["ALL"])
    names = {f["properties"]["name"] for f in every.features}
    assert {"LONDON CTR", "LONDON CITY CTR", "CITIGEN"} <= names
    assert len(every.features) == 11
