"""Counting heading reversals near no-fly zones (``aatc.bench.oscillation``)."""

from __future__ import annotations

import json

import numpy as np
import shapely

from aatc.bench.oscillation import heading_reversals, near_zones, oscillations_of_log
from aatc.reactive.apf import NFZObstacles
from aatc.service.types import CommandKind

SQUARE = NFZObstacles.build([shapely.Polygon([(0, 0), (100, 0), (100, 100), (0, 100)])])


def test_reversals_count_turns_over_90_degrees_only_near_and_moving() -> None:
    # Drone 0 zig-zags east/west (reversal every step), drone 1 turns 60 degrees
    # back and forth, drone 2 zig-zags but far from any zone, drone 3 reverses
    # through a hover (too slow: no heading).
    east, west = [5.0, 0.0], [-5.0, 0.0]
    turn60 = [5.0 * np.cos(np.radians(60)), 5.0 * np.sin(np.radians(60))]
    vel = np.array(
        [
            [east, east, east, east],
            [west, turn60, west, [0.1, 0.0]],
            [east, east, east, west],
            [west, turn60, west, west],
        ]
    )
    moving = np.ones((4, 4), bool)
    near = np.ones((4, 4), bool)
    near[:, 2] = False
    got = heading_reversals(vel, moving, near)
    assert got.tolist() == [3, 0, 0, 0]
    # A step whose command is not a velocity (e.g. HOLD) breaks the pair.
    moving[2, 0] = False
    assert heading_reversals(vel, moving, near).tolist()[0] == 1
    # Only the later frame's nearness counts.
    near2 = np.ones((4, 4), bool)
    near2[1, 0] = False
    assert heading_reversals(vel, np.ones((4, 4), bool), near2).tolist()[0] == 2
    assert heading_reversals(vel[:1], moving[:1], near[:1]).tolist() == [0, 0, 0, 0]


def test_near_zones_uses_the_horizontal_distance_and_the_altitude_band() -> None:
    pos = np.array([[[-49.0, 50.0, 60.0], [-51.0, 50.0, 60.0], [50.0, 50.0, 60.0]]])
    assert near_zones(pos, SQUARE).tolist() == [[True, False, True]]
    banded = NFZObstacles.build(list(SQUARE.polygons), [(None, 40.0)])
    assert near_zones(pos, banded).tolist() == [[False, False, False]]
    assert near_zones(pos, NFZObstacles.build([])).tolist() == [[False, False, False]]


def test_oscillations_of_a_log_entry() -> None:
    vel = CommandKind.VELOCITY

    def frame(x: float, vx: float, kind: int = vel) -> dict:
        return {
            "t": 0.0,
            "drones": [[x, 0.0, 60.0, vx, 0.0, 0.0]],
            "state": [1],
            "cmd_kind": [int(kind)],
            "cmd_vel": [[vx, 0.0, 0.0]],
        }

    log = {
        "drones": [{"uid": "a"}],
        "state_names": ["pending", "flying", "landed"],
        "frames": [frame(-20, 4), frame(-16, -4), frame(-20, 4), frame(-16, -4, -1)],
    }

    def to_local(lng, lat, alt):  # the log's lng/lat already metres, for the test
        return np.stack([lng, lat, np.broadcast_to(alt, np.shape(lng))], axis=-1)

    assert oscillations_of_log(log, SQUARE, to_local).tolist() == [2]
    assert oscillations_of_log(log, SQUARE, to_local, velocity="flown").tolist() == [3]
    assert oscillations_of_log(log, SQUARE, to_local, within_m=10.0).tolist() == [0]


def test_return_compare_flies_both_modes_and_sums_by_split(tmp_path) -> None:
    from builders import drone, scenario, square_nfz

    from aatc.reactive.constants import APFConstants, ConstantsBook
    from aatc.scenario.io import scenario_to_json
    from aatc.tune import return_compare

    sc = scenario([drone("a", (0, 0), (400, 0))], [square_nfz(150, -80, 250, 30, "box")])
    path = tmp_path / "head_on.json"  # a training scenario's file name
    path.write_text(json.dumps(scenario_to_json(sc)))
    rows = return_compare.compare([str(path)], ConstantsBook(APFConstants()))
    assert [r["mode"] for r in rows] == ["segment", "2017"]
    assert all(r["reached"] == r["drones"] == 1 and r["nfz"] == 0 for r in rows)
    tot = return_compare.totals(rows, ("head_on.json",))
    assert tot["2017"]["scenarios"] == 1 and tot["2017"]["reached"] == 1
    assert return_compare.totals(rows, ("crossing.json",)) == {}
    table = return_compare.markdown(rows)
    assert "| **training** | `2017` | 1 / 1 (1) |" in table
