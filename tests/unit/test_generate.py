"""The city scenario generator: reproducible, clear of the zones, reachable, valid."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from builders import FRAME, square_nfz

from aatc.planning import PlanStatus
from aatc.planning.exact import ExactPlanner
from aatc.scenario import generate
from aatc.scenario.generate import CityOptions, GenerateError
from aatc.scenario.io import parse_scenario
from aatc.service.environment import Environment

# The generator receives its planner; the tests give it the production one, as the CLI does.
generate_city = functools.partial(generate.generate_city, build_planner=ExactPlanner.build)

BBOX = (-0.17, 51.49, -0.085, 51.525)  # about 6 km x 4 km over central London


def _zones() -> list[dict]:
    low = square_nfz(-600, -400, 600, 400, name="capped at 60 m")
    low["properties"].update(lowerM=0, upperM=60)
    high = square_nfz(1200, 300, 1800, 900, name="floor to sky")
    return [low, high]


def _opts(seed: int = 3, **kw) -> CityOptions:
    base = dict(drones=24, seed=seed, bbox=BBOX, depots=2, min_trip_m=400, max_trip_m=1500,
                window_s=300)  # fmt: skip
    base.update(kw)
    return CityOptions(**base)


def test_reproducible_from_the_seed() -> None:
    a, _ = generate_city(_opts(), _zones())
    b, _ = generate_city(_opts(), _zones())
    c, _ = generate_city(_opts(seed=4), _zones())
    assert json.dumps(a) == json.dumps(b)
    assert json.dumps(a) != json.dumps(c)


def test_missions_are_clear_of_the_zones_spread_and_reachable() -> None:
    doc, _ = generate_city(_opts(altitude_band_m=(30.0, 120.0)), _zones())
    sc = parse_scenario(doc)
    assert len(sc.drones) == 24
    starts = np.array([d.start_time_s for d in sc.drones])
    assert starts.min() >= 1 and starts.max() <= 301 and len(set(starts)) > 10
    env = Environment.from_scenario(sc)
    planner = env.planner()
    polys = [shapely.Polygon(FRAME.xy(*np.array(z.exterior).T)) for z in sc.no_fly_zones]
    for d in sc.drones:
        wps = env.frame.to_local(*np.array([[w.lng, w.lat, w.alt] for w in d.waypoints]).T)
        assert 30.0 <= wps[0, 2] <= 120.0
        assert np.allclose(wps[0], wps[-1])  # back to its pad
        for p in wps[:2]:
            q = FRAME.xy(*env.frame.to_lnglatalt(p)[:2])
            # Clear of every zone that applies in the band (both do: 30 m is under 60 m).
            assert all(shapely.Point(q).distance(z) >= 59.0 for z in polys)
        res = planner.plan_through(wps)
        assert res.status is PlanStatus.OK, (d.uid, res.message)
    assert sc.time_limit_s >= max(d.start_time_s for d in sc.drones) + 120


def test_a_zone_capped_below_the_band_does_not_constrain_missions() -> None:
    doc, _ = generate_city(_opts(altitude_band_m=(90.0, 120.0), drones=40), _zones())
    sc = parse_scenario(doc)
    low = shapely.Polygon(FRAME.xy(*np.array(sc.no_fly_zones[0].exterior).T))
    inside = 0
    for d in sc.drones:
        q = FRAME.xy(d.waypoints[1].lng, d.waypoints[1].lat)
        inside += shapely.Point(q).within(low)
    assert inside >= 1  # customers over the capped zone are allowed


def test_bad_options_are_clear_errors() -> None:
    with pytest.raises(GenerateError, match="at most 40 km"):
        generate_city(_opts(bbox=(-1.0, 51.0, 0.0, 52.0)), [])
    with pytest.raises(GenerateError, match="altitude band"):
        generate_city(_opts(altitude_band_m=(100.0, 20.0)), [])


def test_manned_entries_kept_when_they_fly_during_the_run() -> None:
    m = {"uid": "h1", "startTime": 500, "speed": 50, "times": [0, 10],
         "waypoints": [{"lng": -0.2, "lat": 51.5, "alt": 100}, {"lng": -0.19, "lat": 51.5,
                                                                "alt": 100}]}  # fmt: skip
    doc, notes = generate_city(_opts(manned_shift_s=-450), _zones(), [m, {**m, "uid": "h2",
                               "startTime": 99999}])  # fmt: skip
    assert [x["uid"] for x in doc["mannedAviation"]] == ["h1"]
    assert doc["mannedAviation"][0]["startTime"] == 50
    assert any("'h2'" in n for n in notes)


def test_cli_generate(tmp_path: Path) -> None:
    nfz = tmp_path / "nfz.geojson"
    nfz.write_text(json.dumps({"type": "FeatureCollection", "features": _zones()}))
    out = tmp_path / "city.json"
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "scenario", "generate", "--nfz", str(nfz),
         f"--bbox={','.join(map(str, BBOX))}", "--drones", "10", "--seed", "1",
         "--max-trip-m", "1200", "-o", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "10 drones, 2 no-fly zones" in proc.stdout
    assert len(parse_scenario(json.loads(out.read_text())).drones) == 10


@pytest.mark.parametrize(
    ("option", "content", "says"),
    [
        ("--nfz", "{not json", "not JSON: line 1"),
        ("--nfz", '{"type": "Feature"}', "want a GeoJSON FeatureCollection"),
        ("--manned", '{"drones": []}', "want an object with 'mannedAviation'"),
    ],
)
def test_cli_generate_names_a_bad_input_file(
    tmp_path: Path, option: str, content: str, says: str
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "scenario", "generate", option, str(bad),
         f"--bbox={','.join(map(str, BBOX))}", "--drones", "2", "--seed", "1",
         "-o", str(tmp_path / "o.json")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert f"{bad}: {says}" in proc.stderr
