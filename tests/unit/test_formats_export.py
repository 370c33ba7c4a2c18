"""Exports: flown tracks as GeoJSON, KML, CZML and CSV; scenarios to BlueSky and back."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from builders import drone, scenario, square_nfz, wp

from aatc.bench.inproc import fly_inproc
from aatc.scenario.export import ExportError, export_log
from aatc.scenario.formats.bluesky import BlueskyError, read_scn, scenario_to_scn
from aatc.scenario.formats.kml import parse_xml
from aatc.scenario.io import parse_scenario, save_scenario

MANNED = {"uid": "heli 1", "startTime": 3, "times": [0, 20, 40],
          "waypoints": [wp(-800, 900, 300), wp(0, 900, 300), wp(800, 900, 350)]}  # fmt: skip


def _scenario():
    return scenario(
        [drone("d1", (0, 0), (300, 0)), drone("d2", (0, 100), (0, 400), start=5)],
        [square_nfz(100, 200, 200, 300, "school")],
        time_limit=200,
        mannedAviation=[MANNED],
    )


@pytest.fixture(scope="module")
def log() -> dict:
    run = fly_inproc(_scenario())
    return {"version": 1, "scenarios": [run.log]}


def test_geojson_tracks_with_times_and_zones(log: dict) -> None:
    doc = json.loads(export_log(log, "geojson", "2026-01-01T12:00:00Z"))
    by = {(f["properties"].get("uid") or f["properties"]["name"]): f for f in doc["features"]}
    assert set(by) == {"d1", "d2", "heli 1", "school"}
    d1 = by["d1"]
    coords = np.array(d1["geometry"]["coordinates"])
    times = d1["properties"]["times"]
    assert d1["geometry"]["type"] == "LineString" and len(coords) == len(times) > 10
    assert np.all(np.diff(times) > 0)
    assert d1["properties"]["whens"][0].startswith("2026-01-01T12:00:")
    # It flies from its first waypoint to its goal (300 m east).
    start, goal = wp(0, 0), wp(300, 0)
    assert coords[0, :2] == pytest.approx([start["lng"], start["lat"]], abs=1e-5)
    assert coords[-1, :2] == pytest.approx([goal["lng"], goal["lat"]], abs=3e-5)
    assert d1["properties"]["states"][-1] == "landed"
    # d2 waits 5 s for its start: its track begins when it moves, not at t = 0.
    assert by["d2"]["properties"]["times"][0] >= 4.0
    heli = by["heli 1"]
    assert heli["properties"]["kind"] == "manned"
    assert heli["properties"]["times"][0] == pytest.approx(3.0, abs=0.2)
    assert by["school"]["geometry"]["type"] == "Polygon"


def test_csv_rows_match_the_geojson(log: dict) -> None:
    rows = list(csv.DictReader(io.StringIO(export_log(log, "csv"))))
    gj = json.loads(export_log(log, "geojson"))
    n = sum(len(f["properties"]["times"]) for f in gj["features"] if "times" in f["properties"])
    assert len(rows) == n
    assert {r["kind"] for r in rows} == {"drone", "manned"}
    assert rows[0]["time"].startswith("2000-01-01T00:00:")


def test_kml_is_valid_xml_with_a_track_per_aircraft(log: dict) -> None:
    root = parse_xml(export_log(log, "kml"), "KML")
    ns = {"k": "http://www.opengis.net/kml/2.2", "gx": "http://www.google.com/kml/ext/2.2"}
    tracks = root.findall(".//gx:Track", ns)
    assert len(tracks) == 3
    for tr in tracks:
        assert len(tr.findall("k:when", ns)) == len(tr.findall("gx:coord", ns)) > 2
    assert len(root.findall(".//k:Polygon", ns)) == 1


def test_czml_packets_play_in_cesium(log: dict) -> None:
    doc = json.loads(export_log(log, "czml", "2026-01-01T12:00:00Z"))
    assert doc[0]["id"] == "document" and doc[0]["version"] == "1.0"
    assert doc[0]["clock"]["interval"].startswith("2026-01-01T12:00:00")
    movers = [p for p in doc[1:] if "position" in p]
    assert len(movers) == 3
    for p in movers:
        samples = p["position"]["cartographicDegrees"]
        assert len(samples) % 4 == 0 and len(samples) >= 8
        assert np.all(np.diff(samples[0::4]) > 0)  # times increase
    zone = next(p for p in doc if "polygon" in p)
    assert zone["polygon"]["height"] == 0 and zone["polygon"]["extrudedHeight"] == 10_000


def test_a_log_without_frames_is_a_clear_error() -> None:
    with pytest.raises(ExportError, match="not an event log"):
        export_log({"drones": []}, "geojson")
    with pytest.raises(ExportError, match="no frames"):
        export_log({"scenarios": [{"name": "x", "frames": []}]}, "kml")


def test_bluesky_round_trip_of_the_traffic() -> None:
    sc = _scenario()
    scn = scenario_to_scn(sc)
    lines = scn.splitlines()
    assert lines[0].startswith("00:00:00.00>ECHO")
    assert any(x.startswith("00:00:00.00>POLYALT NFZ0_school,") for x in lines)
    assert any(x.startswith("00:00:01.00>CRE d1,M600,") for x in lines)
    assert any(x.startswith("00:00:05.00>DEST d2,") for x in lines)
    assert any(x.startswith("00:00:03.00>CRE heli_1,C172,") for x in lines)
    assert any(x.startswith("00:00:03.00>VNAV heli_1,ON") for x in lines)
    back = read_scn(scn)
    assert not back.skipped and back.ignored == {"ECHO": 1, "PAN": 1, "POLYALT": 1, "LNAV": 3,
                                                  "VNAV": 3}  # fmt: skip
    by = {e["uid"]: e for e in back.entries}
    assert sorted(by) == ["D1", "D2", "HELI_1"]
    heli = by["HELI_1"]
    assert heli["startTime"] == 3 and len(heli["waypoints"]) == 3
    for got, want in zip(heli["waypoints"], MANNED["waypoints"], strict=True):
        assert got["lng"] == pytest.approx(want["lng"], abs=1e-6)
        assert got["alt"] == pytest.approx(want["alt"], abs=0.2)
    # 800 m in 20 s, then about 801.6 m in 20 s: 40 m/s on average, knots rounded.
    assert heli["speed"] == pytest.approx(40.0, abs=0.1)
    parse_scenario({"name": "b", "timeLimit": 60, "drones": [], "mannedAviation": back.entries})


def test_bluesky_in_names_what_it_cannot_read() -> None:
    text = (
        "00:00:00.00>CRE KLM1,B738,52.3,4.76,90,FL100,250\n"
        "00:00:00.00>ADDWPT KLM1,SPY\n"
        "00:00:00.00>ADDWPT KLM1,52.3,5.0,FL120,280\n"
        "00:00:10.00>SPD NOPE,200\n"
        "00:01:00.00>CRE LONE,C172,52,4,0,1000\n"
        "00:01:00.00>FF\n"
    )
    res = read_scn(text)
    assert [e["uid"] for e in res.entries] == ["KLM1"]
    klm = res.entries[0]
    assert klm["waypoints"][0]["alt"] == pytest.approx(3048.0)
    assert klm["waypoints"][1]["alt"] == pytest.approx(3657.6)
    assert klm["speed"] == pytest.approx(280 * 1852 / 3600, abs=1e-3)
    assert any(s.startswith("line 2: ADDWPT SPY: a named waypoint") for s in res.skipped)
    assert any(s.startswith("line 4: SPD for an aircraft not created") for s in res.skipped)
    assert any(s.startswith("line 5: LONE: no waypoint") for s in res.skipped)
    assert res.ignored == {"FF": 1}
    with pytest.raises(BlueskyError, match="line 1"):
        read_scn("hello world\n")


def _aatc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_export_and_import_bluesky(tmp_path: Path, log: dict) -> None:
    events = tmp_path / "events.json"
    events.write_text(json.dumps(log))
    for fmt in ("geojson", "kml", "czml", "csv"):
        out = tmp_path / f"t.{fmt}"
        proc = _aatc("export", str(events), "--format", fmt, "-o", str(out))
        assert proc.returncode == 0, proc.stderr
        assert out.stat().st_size > 100
    sc_path = tmp_path / "sc.json"
    save_scenario(_scenario(), sc_path)
    scn = tmp_path / "sc.scn"
    proc = _aatc("export", str(sc_path), "--format", "bluesky", "-o", str(scn))
    assert proc.returncode == 0, proc.stderr
    assert "2 drones, 1 manned, 1 zones" in proc.stdout
    manned = tmp_path / "m.json"
    proc = _aatc("import", "bluesky", str(scn), "-o", str(manned))
    assert proc.returncode == 0, proc.stderr
    assert "3 aircraft written" in proc.stdout
    assert len(json.loads(manned.read_text())["mannedAviation"]) == 3
    proc = _aatc("export", str(sc_path), "--format", "czml", "-o", str(tmp_path / "x"))
    assert proc.returncode == 2 and "not an event log" in proc.stderr
