"""ADS-B import: traffic JSON, OpenSky states, CSV; bad records; the real London track."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from builders import FRAME, drone, scenario, wp

from aatc.bench.inproc import fly_inproc
from aatc.scenario.adsb import AdsbError, import_adsb
from aatc.scenario.io import parse_scenario, scenario_to_json
from aatc.scenario.local import LocalScenario
from aatc.service.environment import Environment

ROOT = Path(__file__).resolve().parents[2]
TRACK = ROOT.parent / "shared" / "data" / "london_heathrow_adsb.json.gz"
LONDON_40KM = (-0.4162, 51.3275, 0.1610, 51.6869)


def _records() -> list[dict]:
    """Two aircraft flying east at about 100 m/s, 5 s apart, plus bad records."""
    out = []
    for k in range(12):
        out.append({"timestamp": 1_600_000_000_000 + 5000 * k, "icao24": "abc123",
                    "callsign": "TEST1", "latitude": 51.5, "longitude": -0.2 + 0.0072 * k,
                    "altitude": 1000 + 10 * k})  # fmt: skip
        out.append({"timestamp": 1_600_000_002_000 + 5000 * k, "icao24": "def456",
                    "callsign": "", "latitude": 51.45, "longitude": -0.2 + 0.0072 * k,
                    "altitude": 500})  # fmt: skip
    out.insert(
        5,
        {
            "timestamp": 1_600_000_020_000,
            "icao24": "abc123",
            "callsign": "TEST1",
            "latitude": 55.5,
            "longitude": -0.2,
            "altitude": 1000,
        },
    )  # a 445 km jump
    out.insert(9, {"timestamp": 1_600_000_030_000, "icao24": "abc123", "latitude": 51.5})
    return out


def test_traffic_json_split_resampled_and_bad_records_named() -> None:
    res = import_adsb(json.dumps(_records()), "traffic-json", step_s=10.0)
    assert res.read == 26
    assert [e["uid"] for e in res.entries] == ["TEST1", "def456"]
    assert len(res.skipped) == 2
    assert any(s.startswith("record 5 (abc123): position jump of 445") for s in res.skipped)
    assert any(s.startswith("record 9 (abc123): missing or bad") for s in res.skipped)
    t1, t2 = res.entries
    assert t1["startTime"] == 0 and t2["startTime"] == 2  # seconds from the first record
    assert t1["times"] == [0, 10, 20, 30, 40, 50, 55]  # resampled, last report kept
    assert t1["waypoints"][0]["alt"] == pytest.approx(304.8)  # 1000 ft
    assert 95 < t1["speed"] < 105
    # The entries are valid scenario input and fly on their time stamps.
    sc = parse_scenario(
        {"name": "t", "timeLimit": 100, "drones": [], "mannedAviation": res.entries}
    )
    tracks = LocalScenario.build(sc).manned
    _pos, vel, air = tracks.state_at(np.array([0.0, 20.0, 54.0]))
    assert air[:, 0].tolist() == [True, True, True]
    assert air[:, 1].tolist() == [False, True, True]
    assert 95 < np.linalg.norm(vel[1, 0]) < 105


def test_filters_bbox_altitude_and_gaps() -> None:
    recs = _records()
    res = import_adsb(json.dumps(recs), "traffic-json", below_ft=800)
    assert [e["uid"] for e in res.entries] == ["def456"]
    assert res.filtered["above 800 ft"] == 13  # TEST1 and its jump
    res = import_adsb(json.dumps(recs), "traffic-json", bbox=(-0.3, 51.4, -0.15, 51.6))
    assert all(w["lng"] <= -0.15 for e in res.entries for w in e["waypoints"])
    res = import_adsb(json.dumps(recs), "traffic-json", max_gap_s=4.0)
    assert res.entries == [] and res.filtered["single-point pieces"] == 24


def test_opensky_states_and_csv() -> None:
    states = [
        {"time": 1000 + 10 * k, "states": [
            ["aa0001", "OS1 ", "UK", 1000 + 10 * k, 1000 + 10 * k, -0.1 + 0.01 * k, 51.5,
             300.0, False, 70.0, 90.0, 0.0, None, 310.0, "7000", False, 0]]}
        for k in range(5)
    ]  # fmt: skip
    lines = "\n".join(json.dumps(s) for s in states)
    res = import_adsb(lines, "opensky")
    assert [e["uid"] for e in res.entries] == ["OS1"]
    assert res.entries[0]["waypoints"][0]["alt"] == 300.0  # OpenSky altitudes are metres
    csv = "time,icao24,callsign,lat,lon,baroaltitude\n"
    csv += "".join(f"{1000 + 10 * k},aa0002,CSV1,51.5,{-0.1 + 0.01 * k},200\n" for k in range(4))
    csv += "1040,aa0002,CSV1,,0.0,200\n"
    res = import_adsb(csv, "csv")
    assert len(res.entries) == 1 and len(res.entries[0]["times"]) == 4
    assert res.skipped == ["row 4 (aa0002): missing or bad latitude"]


@pytest.mark.parametrize(
    ("fmt", "text", "match"),
    [
        ("traffic-json", "timestamp,lat", "not JSON"),
        ("traffic-json", '{"a": 1}', "array of position records"),
        ("opensky", "[1, 2]", "'states' array"),
        ("csv", "a,b\n1,2\n", "header needs latitude"),
        ("kml", "", "unknown format"),
    ],
)
def test_wrong_format_is_a_clear_error(fmt: str, text: str, match: str) -> None:
    with pytest.raises(AdsbError, match=match):
        import_adsb(text, fmt)


def test_the_real_london_track_imports(tmp_path: Path) -> None:
    if not TRACK.exists():
        pytest.skip(f"real data not found at {TRACK} (../shared/data relative to the repository)")
    text = gzip.decompress(TRACK.read_bytes()).decode()
    res = import_adsb(text, "traffic-json", bbox=LONDON_40KM)
    assert res.read == 2715 and not res.skipped
    assert res.filtered["outside the bounding box"] == 2715 - 968
    # The aircraft leaves the box and comes back: one entry per pass, named by callsign.
    assert [e["uid"] for e in res.entries] == [f"VOR05-{k}" for k in range(1, 6)]
    alts = [w["alt"] for e in res.entries for w in e["waypoints"]]
    assert 45 < min(alts) < 50 and max(alts) < 5000 * 0.3048
    sc = parse_scenario({"name": "t", "timeLimit": 1, "drones": [], "mannedAviation": res.entries})
    assert len(sc.manned) == 5
    # The command line reads the .gz directly.
    out = tmp_path / "m.json"
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "import", "adsb", str(TRACK),
         f"--bbox={','.join(map(str, LONDON_40KM))}", "-o", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "5 track(s) written" in proc.stdout and "0 skipped as bad" in proc.stdout
    assert len(json.loads(out.read_text())["mannedAviation"]) == 5


def test_the_bench_and_the_service_fly_a_time_stamped_track_alike() -> None:
    # Two 1,000 m legs flown in 10 s then 100 s: 100 m/s, then 10 m/s.
    track = {"uid": "h1", "startTime": 2, "times": [0, 10, 110],
             "waypoints": [wp(-1000, 500, 300), wp(0, 500, 300), wp(1000, 500, 300)]}  # fmt: skip
    sc = scenario([drone("d1", (0, -300), (0, -700))], time_limit=200, mannedAviation=[track])
    assert parse_scenario(scenario_to_json(sc)) == sc
    m = sc.manned[0]
    assert m.times_s == (0, 10, 110) and m.speed_mps == pytest.approx(2000 / 110, rel=1e-3)
    env = Environment.from_scenario(sc)
    pred = env.manned_prediction(7.0, 10.0)  # halfway along leg 1
    assert pred.track_m[0, 0, :2] == pytest.approx(env.frame.xy(*FRAME.to_lnglatalt(
        [-500, 500, 300])[:2]), abs=1.0)  # fmt: skip
    assert np.linalg.norm(pred.vel_mps[0]) == pytest.approx(100.0, rel=1e-3)
    run = fly_inproc(sc)
    frames = {f["t"]: f for f in run.log["frames"]}
    # Halfway along leg 1 at t = 7 s; halfway along the slow leg 2 at t = 62 s.
    for t, x in ((7.0, -500), (62.0, 500)):
        got = frames[t]["manned"][0]
        want = FRAME.to_lnglatalt([x, 500, 300])
        assert got[:2] == pytest.approx(list(want[:2]), abs=1e-5)


@pytest.mark.parametrize(
    ("times", "match"),
    [
        ([1, 10, 20], r"times\[0\]: must be 0"),
        ([0, 10, 10], r"times\[2\]: times must increase strictly"),
        ([0, 10], r"times: must have one time per waypoint \(3\), got 2"),
        ([0, 1, 20], r"times\[1\]: waypoints 0 -> 1 imply 1000 m/s"),
        ("soon", r"times: must be an array of numbers"),
    ],
)
def test_bad_times_name_their_path(times: object, match: str) -> None:
    from aatc.scenario.io import ScenarioError

    track = {"uid": "h1", "startTime": 0, "times": times,
             "waypoints": [wp(-1000, 500, 300), wp(0, 500, 300), wp(1000, 500, 300)]}  # fmt: skip
    with pytest.raises(ScenarioError, match=r"mannedAviation\[0\]\." + match):
        scenario([drone("d1", (0, -300), (0, -700))], mannedAviation=[track])
    del track["times"]
    with pytest.raises(ScenarioError, match=r"missing required key 'speed' \(or 'times'\)"):
        scenario([drone("d1", (0, -300), (0, -700))], mannedAviation=[track])
