"""NFZ altitude bands: planner, reactive layer and bench agree on where a zone applies.

A 400 m x 400 m zone from the ground to 50 m sits across the straight line between a drone's
start and goal.  Flying at 100 m the drone is over it: not routed round it, not repelled by
it, not intruding.  Flying at 40 m it is inside the band: routed round, repelled, and a rogue
flying straight through is an intrusion.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from builders import drone, scenario, square_nfz, wp

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import BenchConfig
from aatc.geo.bands import VERTICAL_MARGIN_M, bands_meet
from aatc.planning import RoutePlanner, build_grid
from aatc.reactive.apf import DroneObstacles, MannedObstacles, NFZObstacles, find_obstacles
from aatc.reactive.constants import APFConstants
from aatc.scenario.io import ScenarioError

ZONE = (-200.0, -200.0, 200.0, 200.0)
START, GOAL = (-800.0, 0.0), (800.0, 0.0)


def _zone(lower: float | None = 0.0, upper: float | None = 50.0) -> dict:
    z = square_nfz(*ZONE, name="capped")
    if lower is not None:
        z["properties"]["lowerM"] = lower
    if upper is not None:
        z["properties"]["upperM"] = upper
    return z


def test_bands_meet_with_margins() -> None:
    lo, hi = np.array([0.0, 100.0, -np.inf]), np.array([50.0, 200.0, np.inf])
    got = bands_meet(lo, hi, np.array([40.0, 59.0, 61.0, 95.0]), margin_m=VERTICAL_MARGIN_M)
    assert got.tolist() == [
        [True, False, True], [True, False, True], [False, False, True], [False, True, True],
    ]  # fmt: skip
    # A leg climbing from 20 to 150 m meets both bands.
    assert bands_meet(lo, hi, 20.0, 150.0).tolist() == [True, True, True]


@pytest.mark.parametrize("algorithm", ["exact", "theta"])
def test_planner_avoids_a_zone_only_within_its_band(algorithm: str) -> None:
    poly = shapely.box(*ZONE)
    grid = build_grid([poly], (-1000, -500, 1000, 500), 10.0, 30.0, bands_m=[(0.0, 50.0)])
    planner = RoutePlanner(grid, algorithm)
    over = planner.plan(START, GOAL, (100.0, 100.0))
    assert over.ok and over.length_m == pytest.approx(1600.0)
    inside = planner.plan(START, GOAL, (40.0, 40.0))
    assert inside.ok and inside.length_m > 1650.0
    climbing = planner.plan(START, GOAL, (100.0, 30.0))  # meets the band on the way down
    assert climbing.length_m == pytest.approx(inside.length_m)
    assert planner.plan(START, GOAL).length_m == pytest.approx(inside.length_m)  # no altitude
    # (N, 3) waypoints: each leg at its own altitudes.
    legs = planner.plan_through(np.array([[*START, 100.0], [*GOAL, 100.0], [*START, 40.0]]))
    assert legs.ok and legs.length_m == pytest.approx(1600.0 + inside.length_m)
    # One planner per zone set, cached.
    assert planner.for_altitudes(100.0) is planner.for_altitudes(120.0)


def test_a_zone_with_a_floor_does_not_apply_below_it() -> None:
    grid = build_grid([shapely.box(*ZONE)], (-1000, -500, 1000, 500), 10.0, 30.0,
                      bands_m=[(150.0, None)])  # fmt: skip
    planner = RoutePlanner(grid)
    assert planner.plan(START, GOAL, (100.0, 100.0)).length_m == pytest.approx(1600.0)
    assert planner.plan(START, GOAL, (200.0, 200.0)).length_m > 1650.0


def test_the_reactive_layer_is_repelled_only_within_the_band() -> None:
    nfz = NFZObstacles.build([shapely.box(*ZONE)], [(0.0, 50.0)])
    c = APFConstants()
    pos = np.array([[-210.0, 0.0, 100.0], [-210.0, 0.0, 40.0], [-210.0, 0.0, 59.0]])
    t = find_obstacles(pos, np.full(3, -1), DroneObstacles.empty(), MannedObstacles.empty(), nfz, c)
    assert t.nfz_valid.tolist() == [False, True, True]
    unlimited = NFZObstacles.build([shapely.box(*ZONE)])
    t = find_obstacles(
        pos, np.full(3, -1), DroneObstacles.empty(), MannedObstacles.empty(), unlimited, c
    )
    assert t.nfz_valid.all()
    clear = nfz.segments_clear(
        np.array([[-800, 0, 100.0], [-800, 0, 40.0]]), np.array([[800, 0, 100.0], [800, 0, 40]])
    )
    assert clear.tolist() == [True, False]


def _fly(alt: float, **extra) -> dict:
    sc = scenario([drone("d1", START, GOAL, alt=alt, **extra)], [_zone()], time_limit=900)
    return fly_inproc(sc, config=BenchConfig(record_frames=False)).report


def test_over_the_cap_a_drone_flies_straight_and_does_not_intrude() -> None:
    rep = _fly(100.0)
    d = rep["drones"][0]
    assert d["reached"] and rep["nfz_intrusions"] == 0
    assert d["route_length_m"] == pytest.approx(1600.0, abs=1.0)  # not routed round it


def test_inside_the_band_a_drone_is_routed_round_the_zone() -> None:
    rep = _fly(40.0)
    d = rep["drones"][0]
    assert d["reached"] and rep["nfz_intrusions"] == 0
    assert d["route_length_m"] > 1650.0


@pytest.mark.parametrize(("alt", "intrusions"), [(100.0, 0), (40.0, 1)])
def test_the_bench_counts_intrusions_only_within_the_band(alt: float, intrusions: int) -> None:
    rogue = [{"action": "move", "startTime": 1, "ttl": 400, "target": wp(*GOAL, alt)}]
    rep = _fly(alt, actions=rogue)
    assert rep["nfz_intrusions"] == intrusions


def test_start_and_goal_checks_honour_the_band() -> None:
    # A goal above the capped zone is fine; one inside its band is an error.
    scenario([drone("d1", START, (0.0, 0.0), alt=100.0)], [_zone()])
    with pytest.raises(ScenarioError, match=r"drones\[0\].waypoints\[1\].*inside"):
        scenario([drone("d1", START, (0.0, 0.0), alt=40.0)], [_zone()])
    with pytest.raises(ScenarioError, match=r"upperM: must be above lowerM"):
        scenario([drone("d1", START, GOAL)], [_zone(80.0, 50.0)])
    bad = _zone()
    bad["properties"]["upperM"] = "high"
    with pytest.raises(ScenarioError, match=r"properties.upperM: must be a number"):
        scenario([drone("d1", START, GOAL)], [bad])
