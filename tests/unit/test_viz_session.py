"""Saving a live session as a scenario (``aatc.viz.session``): the document is
a valid scenario whose ``move`` actions carry the steered path, and flying it
again in process replays the session."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import open_bench
from aatc.constants import MAX_SPEED_MPS, TICK_S
from aatc.scenario.io import load_scenario, parse_scenario
from aatc.scenario.model import Waypoint
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.viz.live import LiveHub, LiveRun, write_session
from aatc.viz.session import SteerSample, session_scenario

ROOT = Path(__file__).resolve().parents[2]

N, E, HOVER = (0.0, MAX_SPEED_MPS, 0.0), (MAX_SPEED_MPS, 0.0, 0.0), (0.0, 0.0, 0.0)
#: scenario time -> (uid, velocity or None to release): d1 taken at 20 s,
#: flown north, then east, hovered, handed back; d2 never touched.
PLAN: dict[float, tuple[str, Any]] = {
    20.0: ("d1", N),
    30.0: ("d1", E),
    38.0: ("d1", HOVER),
    41.0: ("d1", None),
}
STEERED_TICKS = 41 - 20


@pytest.fixture(scope="module")
def session() -> dict[str, Any]:
    """A live session of crossing.json flown like ``LiveRun._loop`` (no thread, no clock)."""
    sc = load_scenario(ROOT / "scenarios" / "crossing.json")
    env = Environment.from_scenario(sc)
    bench = open_bench(sc, Area(env), local=env.local)
    run = LiveRun(bench)
    while True:
        if bench.t in PLAN:
            uid, vel = PLAN[bench.t]
            run.steer(uid, None if vel is None else np.array(vel), "user-1")
        run._apply_steering()
        if not bench.step():
            break
    return {"scenario": sc, "run": run, "result": bench.finish(), "doc": run.session()}


def test_a_recorded_hijack_becomes_a_valid_scenario_of_move_actions(
    session: dict[str, Any], tmp_path: Path
) -> None:
    sc, run, doc = session["scenario"], session["run"], session["doc"]
    # What the loader (and so ``aatc validate``) accepts, written and read back.
    path = write_session(tmp_path, doc, now=0.0)
    assert path.name == "session-19700101T000000Z.json"
    saved = load_scenario(path)
    assert saved == parse_scenario(doc)
    # Starts, goals, zones and manned aircraft are the scenario's.
    assert [d.waypoints for d in saved.drones] == [d.waypoints for d in sc.drones]
    assert saved.no_fly_zones == sc.no_fly_zones and saved.manned == sc.manned
    d1, d2 = saved.drones
    assert d2.actions == () and list(run.steered) == ["d1"]
    # One move per steered tick, at that tick, carrying the steered path.
    moves = d1.actions
    assert len(moves) == STEERED_TICKS
    assert all(a.action == "move" and a.ttl_s == TICK_S for a in moves)
    assert [a.start_time_s for a in moves] == [21.0 + k for k in range(STEERED_TICKS)]
    assert [a.target for a in moves] == [s.target for s in run.steered["d1"]]
    frame = run.bench.frame
    aims = np.array([frame.to_local(a.target.lng, a.target.lat, a.target.alt) for a in moves])
    step = np.diff(aims, axis=0)
    # North, then east (once up to speed: a tick at full speed apart), then the
    # hover aims at where the drone is, which it reaches braking.
    assert step[4:9, 1] == pytest.approx(MAX_SPEED_MPS * TICK_S, abs=0.2)
    assert step[14:17, 0] == pytest.approx(MAX_SPEED_MPS * TICK_S, abs=0.2)
    hover = np.linalg.norm(step[-2:], axis=1)
    assert hover[1] < hover[0] < MAX_SPEED_MPS * TICK_S


def test_the_saved_session_replays_to_the_same_run(session: dict[str, Any]) -> None:
    """Flown by ``aatc run``'s in-process path, the saved scenario gives the
    live session's positions and events.

    Tolerance: a ``move`` target is ``p0 + v * TICK_S``; with TICK_S = 1 s and
    |v| <= the speed limit, the drone model's desired velocity
    ``clip_speed(target - p)`` is exactly the steered ``v`` while the replay
    sits where the live drone was, and ``aatc.drone.step`` (same limits, same
    sub-steps) then flies the same path.  What is left is rounding: targets go
    through longitude/latitude (float64, well under a millimetre) and the
    log's frames are rounded to 1e-7 degrees (about 1 cm) and 1 cm of
    altitude.  0.05 m allows for those, and is two orders of magnitude below
    what a mistimed tick would cost (a full-speed tick is 5 m; a tick of the
    acceleration limit alone is 1 m).
    """
    live, doc = session["result"], session["doc"]
    replay = fly_inproc(parse_scenario(doc))
    frame = session["run"].bench.frame
    a, b = live.log["frames"], replay.log["frames"]
    assert [f["t"] for f in a] == [f["t"] for f in b]
    worst = 0.0
    for fa, fb in zip(a, b, strict=True):
        for i in range(len(fa["drones"])):
            pa = frame.to_local(*fa["drones"][i][:3])
            pb = frame.to_local(*fb["drones"][i][:3])
            worst = max(worst, float(np.linalg.norm(np.subtract(pa, pb))))
        assert fa["state"] == fb["state"]
    assert worst <= 0.05

    # The same events, but for how the steering is logged: a hijack live, moves replayed.
    def plain(events: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
        skip = ("hijack_start", "hijack_end", "move_start", "move_end")
        return [(e["t"], e["type"], e["uid"]) for e in events if e["type"] not in skip]

    assert plain(replay.events) == plain(live.events)
    moved = [e["t"] for e in replay.events if e["type"] == "move_start" and e["uid"] == "d1"]
    assert moved[0] == 21.0 and len(moved) == STEERED_TICKS
    for key in ("drones_landed", "losses_of_separation"):
        assert replay.report[key] == live.report[key], key
    assert replay.report["total_distance_m"] == pytest.approx(
        live.report["total_distance_m"], abs=0.1
    )


def test_session_scenario_checks_uids_and_keeps_targets_in_range() -> None:
    sc = load_scenario(ROOT / "scenarios" / "crossing.json")
    w = sc.drones[0].waypoints[0]
    with pytest.raises(KeyError, match="nobody"):
        session_scenario(sc, {"nobody": [SteerSample(1.0, w)]})
    # Steered into the ground: the target's altitude is clipped to the format's range.
    doc = session_scenario(sc, {"d1": [SteerSample(3.0, Waypoint(w.lng, w.lat, -4.0))]})
    act = doc["drones"][0]["actions"][-1]
    assert act == {"action": "move", "target": {"lng": w.lng, "lat": w.lat, "alt": 0},
                   "startTime": 3, "ttl": 1}  # fmt: skip
    assert doc["name"] == f"{sc.name} (live session)" and "d1" in doc["description"]


def test_the_save_message_replies_with_the_scenario() -> None:
    saved = {"type": "saved", "scenario": {"name": "x"}, "path": None}
    calls: list[int] = []

    def save() -> dict[str, Any]:
        calls.append(1)
        if len(calls) > 1:
            raise OSError("disk full")
        return saved

    hub = LiveHub(["d1"], lambda u: True, lambda: {"type": "environment"},
                  lambda *a: None, lambda: True, save=save)  # fmt: skip
    cid = hub.join()
    assert hub.handle(cid, json.dumps({"type": "save"})).reply[0]["type"] == "error"
    hub.handle(cid, json.dumps({"type": "connect"}))
    assert hub.handle(cid, json.dumps({"type": "save"})).reply == [saved]
    err = hub.handle(cid, json.dumps({"type": "save"})).reply[0]
    assert err["type"] == "error" and err["request"] == "save" and "disk full" in err["message"]
    bare = LiveHub(["d1"], lambda u: True, lambda: {"type": "environment"},
                   lambda *a: None, lambda: True)  # fmt: skip
    cid = bare.join()
    bare.handle(cid, json.dumps({"type": "connect"}))
    assert "cannot save" in bare.handle(cid, json.dumps({"type": "save"})).reply[0]["message"]
