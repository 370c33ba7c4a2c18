"""Region scenarios flown in process: the long-range planner over a patch store as the
service's route planner, the store built from a scenario, the scenario checked against the
region a store serves.

Small on purpose: two groups of drones 45 km apart (so the scenario needs
``settings.region``), 1.8 km journeys across patch borders, a store of precision-5 patches
with edge points every 500 m (a few dozen patches, built in about a second).  The realistic
London -> Oxford scenario (``scenarios/region/``) is flown by a documented command instead
(``docs/global-nav.md``, "Scenarios for a region").
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from builders import FRAME, drone, scenario, square_nfz

from aatc.bench.inproc import fly_inproc
from aatc.commands import main
from aatc.commands.errors import EXIT_BAD_INPUT, EXIT_OK, translate
from aatc.planning.exact import ExactPlanner
from aatc.planning.longrange import LongRangePlanner
from aatc.planning.patches import PatchId, PatchParams, sphere_distance_m
from aatc.planning.precompute import precompute
from aatc.planning.region import (
    LongRangeRoutePlanner,
    build_region_store,
    region_bbox,
    region_params,
    scenario_zones,
    served_region_issues,
)
from aatc.planning.result import PlanStatus
from aatc.planning.store import PatchStore
from aatc.scenario.io import load_scenario
from aatc.scenario.model import Scenario
from aatc.service.area import Area
from aatc.service.environment import Environment, RegionTooLargeError
from aatc.service.types import CommandKind, Registration, TelemetryBatch

PRECISION, SPACING_M = 5, 500.0
#: The western group's offset: 45 km west of the eastern one (beyond any 40 km square).
WEST_M = -45_000.0


def _border_x_m() -> float:
    """x (metres in the builders' frame) of the patch border east of the reference point."""
    params = PatchParams(PRECISION, SPACING_M)
    _w, s, e, n = PatchId.containing(*FRAME.to_lnglatalt([0.0, 0.0])[:2], params).bounds(params)
    return float(FRAME.xy(e, 0.5 * (s + n))[0])


def _two_towns(
    extra: list[dict] | None = None, zones: list[dict] | None = None, **settings: object
) -> Scenario:
    """Three drones in two groups 45 km apart; the eastern ones cross a patch border."""
    bx = _border_x_m()
    return scenario(
        [
            drone("a1", (bx - 900, 0), (bx + 900, 100)),
            drone("a2", (bx + 900, -60), (bx - 900, -160), start=5),
            drone("b1", (WEST_M, 0), (WEST_M + 1500, 300)),
            *(extra or []),
        ],
        [
            square_nfz(bx - 500, -250, bx - 300, 150, "east block"),
            square_nfz(WEST_M + 600, -100, WEST_M + 800, 400, "west block"),
            *(zones or []),
        ],
        time_limit=700,
        name="two towns",
        settings={"region": True, **settings},
    )


@pytest.fixture(scope="module")
def store_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("region") / "store"
    sc = _two_towns()
    res = build_region_store(str(d), sc, region_params(sc, PRECISION, SPACING_M), progress=None)
    assert res.computed == res.total and not res.interrupted
    return d


def _planner(store_dir: Path, env: Environment, direct_max_m: float = 0.0):
    store = PatchStore.open_reader(store_dir)
    # direct_max_m 0: every leg goes over the patches (steps 2-4 of the long-range planner),
    # not the direct exact route it takes for ends under 5 km by default.
    return LongRangeRoutePlanner(LongRangePlanner(store, direct_max_m=direct_max_m), env.frame)


def test_a_region_scenario_flies_over_a_tiny_store_as_the_exact_planner_would(
    store_dir: Path,
) -> None:
    sc = _two_towns()
    store = PatchStore.open_reader(store_dir)
    assert served_region_issues(sc, store) == []
    assert not Environment.fits_grid(sc)
    env = Environment.from_scenario(sc, grid=False)
    assert env.grid is None
    planner = _planner(store_dir, env)
    run = fly_inproc(sc, env=env, planner=planner)
    rep = run.report
    assert rep["drones_landed"] == rep["drones_reached"] == 3
    assert rep["nfz_intrusions"] == 0 and rep["losses_of_separation"] == 0
    frame = rep["frame"]
    assert frame["extent_m"][0] > 45_000.0  # one frame over the whole region
    assert 0.0 < frame["max_scale_distortion"] < 5e-4
    # Each route as long as the exact planner's over a box round its journey (the
    # reference), and the eastern ones crossed from one patch's matrix into the next.
    crossings = []
    for i, d in enumerate(rep["drones"]):
        w = env.local.drone_waypoints_m[i][:, :2]
        box = (*(w.min(axis=0) - 1000.0), *(w.max(axis=0) + 1000.0))
        ex = ExactPlanner.build(list(env.local.nfz_polygons), sc.settings.nfz_margin_m, box)
        exact_m = ex.plan(w[0], w[1]).length_m
        assert exact_m > np.hypot(*(w[1] - w[0])) + 10.0  # the block is in the way
        assert d["route_length_m"] == pytest.approx(exact_m, rel=0.02)
        ends = env.frame.to_lnglatalt(w)[:, :2]
        crossings.append(len(planner.planner.route(ends[0], ends[1]).patches))
    assert crossings[0] >= 2 and crossings[1] >= 2


def test_without_a_store_a_region_beyond_the_grid_is_refused_and_a_small_one_flies() -> None:
    with pytest.raises(RegionTooLargeError, match="long-range planner over a patch store") as e:
        Environment.from_scenario(_two_towns())
    # The command line's table adds the option that flies it.
    assert "aatc run --inproc --store STORE" in str(translate(e.value))
    small = scenario([drone("a", (0, 0), (200, 0))], time_limit=200, settings={"region": True})
    assert Environment.fits_grid(small)
    assert fly_inproc(small).report["drones_reached"] == 1
    with pytest.raises(ValueError, match="no grid"):
        Environment.from_scenario(small, grid=False).planner()


def test_a_drone_outside_the_served_region_holds_and_says_why(store_dir: Path) -> None:
    # c1 starts 30 km east of the eastern group: no stored patch holds it.
    sc = _two_towns([drone("c1", (30_000, 0), (30_500, 0))])
    issues = served_region_issues(sc, PatchStore.open_reader(store_dir), prefix="[1].")
    assert [i.path for i in issues] == ["[1].drones[3].waypoints[0]", "[1].drones[3].waypoints[1]"]
    assert "drone 'c1': lies in patch" in issues[0].message
    assert "outside the region the store" in issues[0].message
    env = Environment.from_scenario(sc, grid=False)
    area = Area(env, planner=_planner(store_dir, env, direct_max_m=5_000.0))
    start = np.array([[w.lng, w.lat, w.alt] for w in sc.drones[3].waypoints])
    res = area.register(Registration("c1", start, time_s=1.0))
    assert res.status == PlanStatus.OUTSIDE_GRID.value
    assert (
        "outside the region the store serves" in res.message and "not in the store" in res.message
    )
    area.ingest(TelemetryBatch.single("c1", 1.0, tuple(start[0]), (0.0, 0.0, 0.0)))
    cmd = area.tick(1.0)
    assert cmd.uids == ("c1",) and cmd.kind[0] == CommandKind.HOLD
    assert "outside the region the store serves" in cmd.reason[0]


def test_a_zone_the_store_lacks_and_a_wider_margin_are_named(store_dir: Path) -> None:
    bx = _border_x_m()
    crane = square_nfz(bx + 300, 400, bx + 400, 500, "new crane")
    sc = _two_towns(zones=[crane], nfzMarginM=50)
    issues = served_region_issues(sc, PatchStore.open_reader(store_dir))
    by_path = {i.path: i.message for i in issues}
    assert set(by_path) == {"settings.nfzMarginM", "noFlyZones[2]"}
    assert (
        "keeps routes 30 m from the zones, less than this scenario's margin of 50 m"
        in (by_path["settings.nfzMarginM"])
    )
    assert "zone 'new crane' is not among the zones of the store" in by_path["noFlyZones[2]"]


def test_the_region_box_covers_every_waypoint_with_its_padding() -> None:
    sc = _two_towns()
    w, s, e, n = region_bbox(sc, padding_m=2_000.0)
    pts = np.array([(p.lng, p.lat) for d in sc.drones for p in d.waypoints])
    lng, lat = pts[:, 0], pts[:, 1]
    # On the ground, along each point's parallel and meridian, the box is 2 km away or more.
    for a, b in (((w, lat), (lng, lat)), ((lng, lat), (e, lat))):
        assert (sphere_distance_m(*a, *b) >= 1_995.0).all()
    for a, b in (((lng, s), (lng, lat)), ((lng, lat), (lng, n))):
        assert (sphere_distance_m(*a, *b) >= 1_995.0).all()
    assert region_params(sc, 4, 1000.0).margin_m == sc.settings.nfz_margin_m


# --- aatc run --inproc --store -------------------------------------------------------------


def _write(path: Path, drones: list[dict], name: str = "tiny region") -> Path:
    doc = {
        "name": name,
        "description": "aatc run --store",
        "timeLimit": 400,
        "settings": {"region": True},
        "drones": drones,
        "noFlyZones": [square_nfz(400, -100, 500, 100, "block")],
    }
    path.write_text(json.dumps(doc))
    return path


def test_run_inproc_store_builds_the_store_with_progress_then_flies_over_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = _write(tmp_path / "one.json", [drone("a", (0, 0), (900, 0))])
    store, out = tmp_path / "store", tmp_path / "out"
    argv = ["run", "--inproc", "--store", str(store), "--out", str(out), "--quiet"]
    small = ["--store-precision", "5", "--store-spacing-m", "500"]
    assert main([*argv, *small, str(sc)]) == EXIT_OK
    cap = capsys.readouterr()
    assert f"store {store}: building it from scenario 'tiny region' (1 zones)" in cap.out
    assert "precompute [" in cap.err and "patches" in cap.err  # the progress bar
    assert "routes: the long-range planner over" in cap.out
    rep = json.loads((out / "report.json").read_text())["scenarios"][0]
    assert rep["drones_reached"] == 1 and rep["nfz_intrusions"] == 0
    assert rep["drones"][0]["route_length_m"] > 905.0  # round the block
    assert rep["frame"]["max_scale_distortion"] < 1e-4
    # Once built, the store is flown as it is.
    assert main([*argv, str(sc)]) == EXIT_OK
    assert "building" not in capsys.readouterr().out


def test_run_region_bad_input_names_the_option_the_file_and_the_drone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    far = _write(
        tmp_path / "far.json", [drone("a", (0, 0), (900, 0)), drone("b", (45e3, 0), (45.3e3, 0))]
    )
    near = _write(tmp_path / "near.json", [drone("a", (0, 0), (900, 0))], name="near")
    out = ["--out", str(tmp_path / "out")]

    def error(*argv: str) -> str:
        assert main(["run", *argv, *out]) == EXIT_BAD_INPUT
        return capsys.readouterr().err

    # Beyond the grid without a store: refused before anything flies, naming --store.
    err = error("--inproc", str(far))
    assert f"{far}: settings.region: scenario 'tiny region' spans more than" in err
    assert "--inproc --store STORE" in err
    # Over --connect the service decides (its planner replicas route a region of any
    # size): not refused up front; here no router answers.
    from aatc.config import free_port

    err = error("--connect", f"tcp/127.0.0.1:{free_port()}", str(far))
    assert "spans more than" not in err and "cannot reach a router" in err
    assert "add --inproc" in error("--store", str(tmp_path / "s"), str(near))
    # A store is built from one scenario only.
    err = error("--inproc", "--store", str(tmp_path / "s2"), str(near), str(far))
    assert "give one scenario (got 2)" in err
    # A store that does not serve a drone: each waypoint named, with its file and drone.
    store = tmp_path / "near-store"
    build = ["run", "--inproc", "--store", str(store), "--store-precision", "5", "--quiet"]
    assert main([*build, *out, str(near)]) == EXIT_OK
    capsys.readouterr()
    err = error("--inproc", "--store", str(store), str(far))
    assert f"{far}: drones[1].waypoints[0]: drone 'b': lies in patch" in err
    assert f"{far}: drones[1].waypoints[1]: drone 'b'" in err
    assert f"outside the region the store {store} serves" in err


def test_an_interrupted_build_resumes_when_the_same_command_runs_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path / "one.json", [drone("a", (0, 0), (900, 0))])
    sc = load_scenario(path)
    store = tmp_path / "store"
    params = region_params(sc, PRECISION, SPACING_M)

    def stop(_gh: str, stored: int) -> None:
        if stored == 2:
            raise KeyboardInterrupt

    res = precompute(
        str(store), region_bbox(sc), scenario_zones(sc), params, progress=None, on_stored=stop
    )
    assert res.interrupted and res.computed == 2 < res.total
    argv = ["run", "--inproc", "--store", str(store), "--out", str(tmp_path / "out"), "--quiet"]
    assert main([*argv, str(path)]) == EXIT_OK
    cap = capsys.readouterr().out
    assert "resuming its build" in cap  # with the store's own parameters, not the defaults
    assert f"{res.total - 2} patches computed, 2 already stored" in cap


def test_the_london_oxford_example_is_a_region_scenario_of_long_journeys() -> None:
    # Flown by the command in docs/global-nav.md (about two minutes), not here.
    path = Path(__file__).resolve().parents[2] / "scenarios" / "region" / "london_oxford.json"
    sc = load_scenario(path)
    assert sc.settings.region and sc.description and len(sc.no_fly_zones) == 5
    assert not Environment.fits_grid(sc)
    km = [
        float(sphere_distance_m(d.waypoints[0].lng, d.waypoints[0].lat, w.lng, w.lat)) / 1e3
        for d in sc.drones
        for w in d.waypoints[-1:]
    ]
    assert len(km) == 4 and all(50.0 <= k <= 90.0 for k in km)
