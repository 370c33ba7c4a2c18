"""Live mode's pure parts: the hub's rules (who holds which drone, bad input,
rate limits), the bench's stepping interface and external control, and the
per-tick commands in the event log (JSON and compact)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import COMMAND_KIND_NAMES, open_bench
from aatc.constants import MAX_SPEED_MPS
from aatc.scenario.io import load_scenario
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.viz.compact import decode_compact, encode_compact
from aatc.viz.live import LiveHub, dumps
from aatc.wire.guard import TokenBucket

ROOT = Path(__file__).resolve().parents[2]


# --- the hub ------------------------------------------------------------------


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class _Fake:
    """What the hub talks to: a run whose drones d1..d3 fly (d3 has landed)."""

    def __init__(self) -> None:
        self.steered: list[tuple[str, Any, str]] = []
        self.starts = 0

    def is_flying(self, uid: str) -> bool:
        return uid != "d3"

    def environment(self) -> dict[str, Any]:
        return {"type": "environment", "name": "x", "frames": []}

    def steer(self, uid: str, vel: Any, by: str) -> None:
        self.steered.append((uid, None if vel is None else np.asarray(vel).tolist(), by))

    def start(self) -> bool:
        self.starts += 1
        return True


def _hub(rate: float = 30.0, burst: float = 40.0) -> tuple[LiveHub, _Fake, _Clock]:
    fake, clock = _Fake(), _Clock()
    hub = LiveHub(
        ["d1", "d2", "d3"], fake.is_flying, fake.environment, fake.steer, fake.start, clock,
        rate, burst,
    )  # fmt: skip
    return hub, fake, clock


def _send(hub: LiveHub, cid: str, msg: Any) -> Any:
    return hub.handle(cid, msg if isinstance(msg, str | bytes) else json.dumps(msg))


def _connected(hub: LiveHub) -> str:
    cid = hub.join()
    out = _send(hub, cid, {"type": "connect"})
    assert out.reply[0]["type"] == "environment" and out.reply[0]["client"] == cid
    return cid


def test_connect_start_and_hijack_follow_appendix_a() -> None:
    hub, fake, _ = _hub()
    a = _connected(hub)
    out = _send(hub, a, {"type": "start"})
    assert out.broadcast == [{"type": "started", "by": a}] and fake.starts == 1
    out = _send(hub, a, {"type": "hijackInput", "uid": "d1", "dx": 3, "dy": 4})
    assert out.broadcast == [{"type": "hijacked", "uid": "d1", "by": a}]
    # The user's direction at the drone's full speed.
    uid, vel, by = fake.steered[-1]
    assert (uid, by) == ("d1", a)
    assert np.allclose(vel, [0.6 * MAX_SPEED_MPS, 0.8 * MAX_SPEED_MPS, 0.0])
    # Steering on: no new broadcast, the velocity follows; dz climbs.
    out = _send(hub, a, {"type": "hijackInput", "uid": "d1", "dx": 0, "dy": 0, "dz": 1})
    assert out.broadcast == [] and out.reply == []
    assert np.allclose(fake.steered[-1][1], [0, 0, MAX_SPEED_MPS])
    # No key held: hover.
    _send(hub, a, {"type": "hijackInput", "uid": "d1", "dx": 0, "dy": 0})
    assert fake.steered[-1][1] == [0.0, 0.0, 0.0]
    out = _send(hub, a, {"type": "unhijack", "uid": "d1"})
    assert out.broadcast == [{"type": "hijacked", "uid": "d1", "by": None}]
    assert fake.steered[-1] == ("d1", None, "")
    assert hub.holders == {}


def test_two_users_cannot_hold_one_drone() -> None:
    hub, fake, _ = _hub()
    a, b = _connected(hub), _connected(hub)
    _send(hub, a, {"type": "start"})
    _send(hub, a, {"type": "hijackInput", "uid": "d2", "dx": 1, "dy": 0})
    out = _send(hub, b, {"type": "hijackInput", "uid": "d2", "dx": -1, "dy": 0})
    (err,) = out.reply
    assert err["type"] == "error" and err["request"] == "hijackInput"
    assert "already hijacked by " + a in err["message"] and err["by"] == a
    assert out.broadcast == [] and hub.holders == {"d2": a}
    # b's input never reached the drone; b cannot release a's drone either.
    assert all(by == a for _, _, by in fake.steered)
    out = _send(hub, b, {"type": "unhijack", "uid": "d2"})
    assert out.reply[0]["type"] == "error" and f"held by {a}" in out.reply[0]["message"]
    # Once a lets go, b may take it.
    _send(hub, a, {"type": "unhijack", "uid": "d2"})
    out = _send(hub, b, {"type": "hijackInput", "uid": "d2", "dx": -1, "dy": 0})
    assert out.broadcast == [{"type": "hijacked", "uid": "d2", "by": b}]


def test_a_closed_connection_releases_its_drones() -> None:
    hub, fake, _ = _hub()
    a, b = _connected(hub), _connected(hub)
    _send(hub, a, {"type": "start"})
    _send(hub, a, {"type": "hijackInput", "uid": "d1", "dx": 1, "dy": 0})
    _send(hub, a, {"type": "hijackInput", "uid": "d2", "dx": 1, "dy": 0})
    _send(hub, b, {"type": "hijackInput", "uid": "d3", "dx": 1, "dy": 0})  # landed: refused
    out = hub.leave(a)
    assert sorted(m["uid"] for m in out.broadcast) == ["d1", "d2"]
    assert all(m["by"] is None for m in out.broadcast)
    assert hub.holders == {} and hub.connected() == [b]
    assert ("d1", None, "") in fake.steered and ("d2", None, "") in fake.steered


@pytest.mark.parametrize(
    ("raw", "phrase"),
    [
        ("{not json", "malformed JSON"),
        (b"\xff\xfe", "malformed JSON"),
        ("[1, 2]", "must be a JSON object"),
        ({"type": "teleport"}, "unknown message type 'teleport'"),
        ({"kind": "start"}, "unknown message type None"),
        ({"type": "hijackInput", "uid": "nobody", "dx": 1, "dy": 0}, "no drone 'nobody'"),
        ({"type": "hijackInput", "uid": 7, "dx": 1, "dy": 0}, '"uid" must be'),
        ({"type": "hijackInput", "uid": "d1", "dy": 0}, '"dx" must be a finite number'),
        ({"type": "hijackInput", "uid": "d1", "dx": "1", "dy": 0}, '"dx" must be'),
        ({"type": "hijackInput", "uid": "d1", "dx": 1, "dy": True}, '"dy" must be'),
        ('{"type": "hijackInput", "uid": "d1", "dx": NaN, "dy": 0}', '"dx" must be'),
        ({"type": "hijackInput", "uid": "d1", "dx": 1, "dy": 1e300}, "out of range"),
        ({"type": "hijackInput", "uid": "d3", "dx": 1, "dy": 0}, "d3 is not flying"),
        ({"type": "unhijack", "uid": "d1"}, "d1 is not hijacked"),
        ({"type": "unhijack", "uid": "ghost"}, "no drone 'ghost'"),
        ({"type": "start"}, "already running"),
    ],
)
def test_bad_messages_get_an_error_reply_and_change_nothing(raw: Any, phrase: str) -> None:
    hub, fake, _ = _hub()
    a, b = _connected(hub), _connected(hub)
    _send(hub, a, {"type": "start"})
    _send(hub, b, {"type": "hijackInput", "uid": "d2", "dx": 1, "dy": 0})
    before = (dict(hub.holders), len(fake.steered))
    out = _send(hub, a, raw)
    (err,) = out.reply
    assert err["type"] == "error" and phrase in err["message"], err
    assert out.broadcast == []
    assert (dict(hub.holders), len(fake.steered)) == before
    # The other client is still served.
    assert _send(hub, b, {"type": "hijackInput", "uid": "d2", "dx": 0, "dy": 1}).reply == []


def test_messages_before_connect_or_start_are_refused() -> None:
    hub, _, _ = _hub()
    a = hub.join()
    err = _send(hub, a, {"type": "hijackInput", "uid": "d1", "dx": 1, "dy": 0}).reply[0]
    assert "connect" in err["message"]
    _send(hub, a, {"type": "connect"})
    err = _send(hub, a, {"type": "hijackInput", "uid": "d1", "dx": 1, "dy": 0}).reply[0]
    assert "not started" in err["message"] and hub.holders == {}


def test_a_flood_of_hijack_inputs_is_rate_limited_per_client() -> None:
    hub, fake, clock = _hub(rate=10.0, burst=5.0)
    a, b = _connected(hub), _connected(hub)
    _send(hub, a, {"type": "start"})
    msg = {"type": "hijackInput", "uid": "d1", "dx": 1, "dy": 0}
    replies = [_send(hub, a, msg).reply for _ in range(200)]  # all at one instant
    steered = [s for s in fake.steered if s[2] == a]
    assert len(steered) == 5  # the burst
    errors = [r[0] for r in replies if r]
    # One error for the flood, not one per dropped message.
    assert len(errors) == 1 and "too many hijackInput" in errors[0]["message"]
    # The other client has a bucket of its own.
    assert _send(hub, b, {"type": "hijackInput", "uid": "d2", "dx": 1, "dy": 0}).broadcast
    # Time refills the bucket; a second error comes only after a second.
    clock.t += 0.5
    ok = sum(not _send(hub, a, msg).reply for _ in range(5))
    assert ok == 5
    clock.t += 1.0
    flood = [_send(hub, a, msg).reply for _ in range(50)]
    assert sum(1 for r in flood if r) == 1


def test_token_bucket() -> None:
    b = TokenBucket(2.0, 3.0, 0.0)
    assert [b.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert b.take(0.5) and not b.take(0.5)


def test_dumps_never_writes_nan() -> None:
    text = dumps({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": 2}})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": {"d": 2}}


# --- the bench, tick by tick, with a drone steered from outside ------------------


@pytest.fixture(scope="module")
def crossing() -> tuple[Any, Environment]:
    sc = load_scenario(ROOT / "scenarios" / "crossing.json")
    return sc, Environment.from_scenario(sc)


def test_stepping_gives_the_same_run_as_run_scenario(crossing: Any) -> None:
    sc, env = crossing
    whole = fly_inproc(sc, env=env)
    bench = open_bench(sc, Area(env), local=env.local)
    bench.start()
    steps = 0
    while bench.step():
        steps += 1
        assert bench.last_frame is bench.frames[-1] and bench.last_frame["t"] == bench.t
    stepped = bench.finish()
    assert steps > 10
    for key in ("duration_s", "drones_landed", "losses_of_separation", "total_distance_m"):
        assert stepped.report[key] == whole.report[key], key
    assert stepped.log["frames"] == whole.log["frames"]


def test_an_externally_steered_drone_ignores_the_service_until_released(crossing: Any) -> None:
    sc, env = crossing
    area = Area(env)
    bench = open_bench(sc, area, local=env.local)
    bench.start()
    while bench.t < 20:
        bench.step()
    uid = bench.uids[0]
    i = bench.index[uid]
    north = np.array([0.0, MAX_SPEED_MPS, 0.0])
    bench.set_external(uid, north, by="user-1")
    start = bench.pos[i].copy()
    for _ in range(15):
        bench.step()
    # It flew north at full speed (within the drone model), whatever the service said.
    assert bench.vel[i] == pytest.approx(north, abs=0.05)
    assert bench.pos[i][1] - start[1] > 50.0
    assert area.is_rogue(uid)
    heard = [f["cmd_kind"][i] for f in bench.frames[-15:]]
    assert all(k == 0 for k in heard)  # the service kept commanding it: ignored
    cmd = np.array(bench.frames[-1]["cmd_vel"][i])
    assert np.linalg.norm(cmd - bench.vel[i]) > 1.0
    bench.set_external(uid, None)
    for _ in range(20):
        bench.step()
    # Back with the service: it follows the service's commands again.
    assert np.linalg.norm(bench.vel[i] - bench.cmd_vel[i]) < 1.0
    while bench.step():
        pass
    run = bench.finish()
    kinds = [(e["type"], e.get("by")) for e in run.events if e["uid"] == uid]
    assert ("hijack_start", "user-1") in kinds and ("hijack_end", "user-1") in kinds
    assert run.report["losses_of_separation"] == 0
    assert run.log["command_kinds"] == list(COMMAND_KIND_NAMES)


def test_external_velocity_is_limited_and_checked(crossing: Any) -> None:
    sc, env = crossing
    bench = open_bench(sc, Area(env), local=env.local)
    bench.start()
    bench.step()
    bench.set_external(bench.uids[0], [100.0, 0.0, 0.0])
    assert np.linalg.norm(bench.external_vel[0]) == pytest.approx(MAX_SPEED_MPS)
    with pytest.raises(ValueError, match="finite"):
        bench.set_external(bench.uids[0], [np.nan, 0.0, 0.0])
    # Handed from one controller straight to another: both ends are logged.
    bench.set_external(bench.uids[0], [0.0, 1.0, 0.0], by="user-1")
    bench.set_external(bench.uids[0], [0.0, 1.0, 0.0], by="user-2")
    log = [(e["type"], e["by"]) for e in bench.events if e["type"].startswith("hijack")]
    assert log[-2:] == [("hijack_end", "user-1"), ("hijack_start", "user-2")]


# --- commands and replanned routes in the log ---------------------------------------


def test_every_frame_logs_the_command_each_drone_heard(crossing: Any) -> None:
    sc, env = crossing
    run = fly_inproc(sc, env=env)
    frames = run.log["frames"]
    n = len(run.log["drones"])
    assert all(len(f["cmd_kind"]) == n and len(f["cmd_vel"]) == n for f in frames)
    assert frames[0]["cmd_kind"] == [-1] * n
    flying = [f for f in frames[1:] if 1 in f["state"]]
    velocity = COMMAND_KIND_NAMES.index("velocity")
    assert any(velocity in f["cmd_kind"] for f in flying)
    # A drone follows its commands: its velocity a tick later is close to it.
    f0, f1 = frames[10], frames[11]
    for i in range(n):
        if f0["cmd_kind"][i] == velocity:
            assert np.linalg.norm(np.subtract(f1["drones"][i][3:], f0["cmd_vel"][i])) < 2.5
    (sc_c,) = decode_compact(encode_compact([run.log]))
    assert sc_c["cmd_kind"].tolist() == [f["cmd_kind"] for f in frames]
    assert np.allclose(sc_c["cmd_vel"], [f["cmd_vel"] for f in frames], atol=0.006)


def test_compact_logs_without_commands_still_encode() -> None:
    log = {
        "name": "old", "scenario": {"drones": []}, "state_names": ["pending"],
        "drones": [{"uid": "a", "route": []}], "manned": [], "events": [], "report": None,
        "frames": [{"t": 0.0, "drones": [[0.0, 51.0, 10.0, 0, 0, 0]], "state": [0]}],
    }  # fmt: skip
    (sc,) = decode_compact(encode_compact([log]))
    assert "cmd_kind" not in sc and sc["ticks"] == 1


def test_replan_events_carry_the_new_route_in_process() -> None:
    sc = load_scenario(ROOT / "scenarios" / "rogue_drone.json")
    run = fly_inproc(sc)
    replans = [e for e in run.events if e["type"] == "replan"]
    if not replans:
        pytest.skip("this scenario's run had no replan to check")
    for e in replans:
        route = np.array(e["route"])
        assert route.ndim == 2 and route.shape[1] == 3 and len(route) >= 2
        assert abs(route[:, 0]).max() <= 180 and abs(route[:, 1]).max() <= 90


# --- the HTTP routes live mode shares with aatc viz ---------------------------------


def test_routes_serve_the_app_and_say_where_the_live_socket_is(tmp_path: Path) -> None:
    from http import HTTPStatus

    from aatc.viz.server import Site, route

    site = Site([], js_root=tmp_path, live=lambda: {"ws": "/ws", "started": False})
    status = json.loads(route(site, "/api/status").body)
    assert status["live"] == {"ws": "/ws", "started": False}
    assert "libjs-leaflet" in status["install"]  # nothing under this js_root
    assert json.loads(route(Site([], js_root=tmp_path), "/api/status").body)["live"] is False
    index = route(site, "/")
    assert index.file is not None and index.file.name == "index.html"
    assert route(site, "/static/js/app.js").content_type == "text/javascript"
    assert route(site, "/static/../../live.py").status == HTTPStatus.NOT_FOUND
    assert (
        "apt-get install libjs-three"
        in route(site, "/lib/three/build/three.module.js").body.decode()
    )
    assert route(site, "/nothing").status == HTTPStatus.NOT_FOUND
