"""``aatc live`` at the WebSocket level, without a browser: real servers on
127.0.0.1, real WebSocket clients (the ``websockets`` package).

Bad input of every kind gets an error reply to its sender and the server
keeps serving every other client; two users contend for one drone; a closed
connection releases its drones; over the embedded dev node (real Zenoh) a
hijacked drone leaves its route and comes back to the service.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import websockets.sync.client as websockets_sync

from aatc.bench.sim import open_bench
from aatc.drone import nearest_on_segments
from aatc.scenario.io import load_scenario
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.viz.live import LiveRun, LiveServer

ROOT = Path(__file__).resolve().parents[2]
#: Every wait here is bounded; generous, the machine is shared.
WAIT_S = 30.0


class Peer:
    """One WebSocket client of the live server, keeping what it heard."""

    def __init__(self, url: str) -> None:
        self.ws = websockets_sync.connect(url, open_timeout=WAIT_S, max_size=None)
        self.heard: list[dict[str, Any]] = []

    def send(self, msg: Any) -> None:
        self.ws.send(msg if isinstance(msg, str | bytes) else json.dumps(msg))

    def until(self, pred: Callable[[dict[str, Any]], bool], timeout: float = WAIT_S) -> dict:
        """The first message (already heard or next) for which ``pred`` holds."""
        for m in self.heard:
            if pred(m):
                self.heard.remove(m)
                return m
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no such message within {timeout} s")
            m = json.loads(self.ws.recv(timeout=left))
            if pred(m):
                return m
            self.heard.append(m)
            del self.heard[:-2000]

    def error(self, request: str | None = None) -> dict[str, Any]:
        return self.until(lambda m: m["type"] == "error" and m["request"] == request)

    def state(self) -> dict[str, Any]:
        """The next ``state`` message from now on."""
        self.heard = [m for m in self.heard if m["type"] != "state"]
        return self.until(lambda m: m["type"] == "state")

    def connect(self) -> dict[str, Any]:
        self.send({"type": "connect"})
        return self.until(lambda m: m["type"] == "environment")

    def close(self) -> None:
        self.ws.close()


def _server(name: str, speed: float, **kwargs: Any) -> LiveServer:
    sc = load_scenario(ROOT / "scenarios" / name)
    env = Environment.from_scenario(sc)
    run = LiveRun(open_bench(sc, Area(env), local=env.local), speed)
    srv = LiveServer(run, "127.0.0.1", 0, **kwargs)
    srv.start()
    return srv


@pytest.fixture
def live() -> Iterator[LiveServer]:
    srv = _server("crossing.json", 10.0, rate_per_s=20.0, burst=20.0)
    yield srv
    srv.close()


def _ws(srv: LiveServer) -> str:
    return f"ws://127.0.0.1:{srv.port}/ws"


def _started(srv: LiveServer) -> tuple[Peer, Peer, str]:
    a, b = Peer(_ws(srv)), Peer(_ws(srv))
    env = a.connect()
    b.connect()
    a.send({"type": "start"})
    b.until(lambda m: m["type"] == "started")
    # Wait until the drones fly (they take off at their start time).
    while 1 not in a.state()["state"]:
        pass
    return a, b, env["drones"][0]["uid"]


def test_the_environment_and_every_tick_reach_every_client(live: LiveServer) -> None:
    a, b, _ = _started(live)
    sa, sb = a.state(), b.state()
    # Both hear the same ticks: the later of the two first ones, from each.
    t = max(sa["t"], sb["t"])
    ta = sa if sa["t"] == t else a.until(lambda m: m["type"] == "state" and m["t"] == t)
    tb = sb if sb["t"] == t else b.until(lambda m: m["type"] == "state" and m["t"] == t)
    assert ta["drones"] == tb["drones"] and ta["state"] == tb["state"]
    assert set(ta) >= {"t", "drones", "state", "cmd_kind", "cmd_vel", "hijacked"}
    # A late joiner catches up: every frame so far in its environment.
    c = Peer(_ws(live))
    env = c.connect()
    assert env["started"] and len(env["frames"]) >= t
    assert {"scenario", "state_names", "command_kinds", "drones", "events"} <= set(env)
    # The HTTP side is served from the same port.
    with urllib.request.urlopen(live.url + "api/status", timeout=10) as res:
        status = json.load(res)
    assert status["live"]["ws"] == "/ws" and status["live"]["started"]
    with urllib.request.urlopen(live.url, timeout=10) as res:
        assert b"AATC visualiser" in res.read()
    for p in (a, b, c):
        p.close()


def test_bad_input_gets_an_error_and_every_other_client_is_still_served(
    live: LiveServer,
) -> None:
    a, b, uid = _started(live)
    a.send({"type": "hijackInput", "uid": uid, "dx": 1, "dy": 0})
    a.until(lambda m: m["type"] == "hijacked" and m["by"] is not None)
    cases = [
        ("{broken json", None, "malformed JSON"),
        (b"\x00\xff binary", None, "malformed JSON"),
        ({"type": "selfDestruct"}, "selfDestruct", "unknown message type"),
        ({"type": "hijackInput", "uid": "nobody", "dx": 1, "dy": 0}, "hijackInput", "no drone"),
        ({"type": "hijackInput", "uid": uid, "dx": 1, "dy": 0}, "hijackInput", "already hijacked"),
        ({"type": "hijackInput", "uid": uid, "dx": "left"}, "hijackInput", "finite number"),
        ({"type": "unhijack", "uid": uid}, "unhijack", "not yours"),
        ({"type": "start"}, "start", "already running"),
    ]
    for msg, request, phrase in cases:
        b.send(msg)
        err = b.error(request)
        assert phrase in err["message"], (msg, err)
    # a still holds the drone and still hears every tick; b is still connected.
    assert a.state()["hijacked"].get(uid) is not None
    assert b.state()["t"] > 0
    with urllib.request.urlopen(live.url + "api/status", timeout=10) as res:
        assert res.status == 200


def test_an_oversized_message_closes_only_that_connection(live: LiveServer) -> None:
    a, b, _ = _started(live)
    a.send("x" * 100_000)
    with pytest.raises(Exception, match=r"1009|too big|closed"):
        while True:
            a.ws.recv(timeout=WAIT_S)
    t0 = b.state()["t"]
    assert b.state()["t"] > t0


def test_two_users_contend_for_one_drone_and_a_closed_browser_releases_it(
    live: LiveServer,
) -> None:
    a, b, uid = _started(live)
    a.send({"type": "hijackInput", "uid": uid, "dx": 0, "dy": 1})
    took = b.until(lambda m: m["type"] == "hijacked" and m["uid"] == uid)
    me_a = took["by"]
    b.send({"type": "hijackInput", "uid": uid, "dx": 1, "dy": 0})
    err = b.error("hijackInput")
    assert err["by"] == me_a and "already hijacked" in err["message"]
    # The bench applies it between ticks: soon every state says who holds it.
    b.until(lambda m: m["type"] == "state" and m["hijacked"].get(uid) == me_a)
    a.close()  # the browser goes away
    freed = b.until(lambda m: m["type"] == "hijacked" and m["uid"] == uid)
    assert freed["by"] is None
    b.send({"type": "hijackInput", "uid": uid, "dx": 1, "dy": 0})
    mine = b.until(lambda m: m["type"] == "hijacked" and m["uid"] == uid)
    assert mine["by"] not in (None, me_a)


def test_a_flood_of_inputs_is_rate_limited_and_others_keep_their_ticks(
    live: LiveServer,
) -> None:
    a, b, uid = _started(live)
    env = a.connect()
    other = next(d["uid"] for d in env["drones"] if d["uid"] != uid)
    t0 = time.monotonic()
    for _ in range(500):
        a.send({"type": "hijackInput", "uid": uid, "dx": 1, "dy": 0})
    # Messages are handled in order: once this one is answered, all 500 were.
    a.send({"type": "flush"})
    a.error("flush")
    took_s = time.monotonic() - t0
    errors = [m for m in a.heard if m["type"] == "error"]
    assert errors and all("too many hijackInput" in e["message"] for e in errors)
    # One "too many" a second at most, however many were dropped; the bucket
    # (20 a second, bursts of 20) let through no more than it refilled.
    assert len(errors) <= 1 + math.ceil(took_s), (errors, took_s)
    assert live.hub.clients[env["client"]].dropped >= 500 - 20 - 20 * took_s
    # b is unaffected: ticks keep coming and its own input is taken at once.
    t0 = b.state()["t"]
    assert b.state()["t"] > t0
    b.send({"type": "hijackInput", "uid": other, "dx": 1, "dy": 0})
    assert b.until(lambda m: m["type"] == "hijacked" and m["uid"] == other)["by"]


def _local(frame_row: list[float], origin: tuple[float, float]) -> np.ndarray:
    lat0 = np.radians(origin[1])
    return np.array(
        [
            (frame_row[0] - origin[0]) * 111_320.0 * np.cos(lat0),
            (frame_row[1] - origin[1]) * 110_540.0,
        ]
    )


def _off_route(route: list[list[float]], row: list[float]) -> float:
    """Horizontal distance (m) from a lng/lat to the nearest segment of a route."""
    origin = (route[0][0], route[0][1])
    pts = np.array([_local(q, origin) for q in route])
    _, dist = nearest_on_segments(_local(row, origin), pts[:-1], pts[1:])
    return float(dist.min())


def test_over_the_embedded_dev_node_a_hijacked_drone_leaves_its_route_and_returns(
    tmp_path: Path,
) -> None:
    """``aatc live`` itself (a process, embedded dev node over Zenoh)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "aatc.cli", "live", str(ROOT / "scenarios" / "crossing.json"),
         "--port", str(port), "--speed", "10", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        lines: list[str] = []
        end = time.monotonic() + 60
        while not lines or "open http" not in lines[-1]:
            lines.append(proc.stdout.readline() if proc.stdout else "")
            assert lines[-1] or proc.poll() is None, f"aatc live exited early: {lines}"
            assert time.monotonic() < end, "aatc live did not start"
        assert any("embedded dev node over Zenoh" in x for x in lines), lines
        url = f"ws://127.0.0.1:{port}/ws"
        a, b = Peer(url), Peer(url)
        env = a.connect()
        b.connect()
        a.send({"type": "start"})
        while 1 not in a.state()["state"]:
            pass
        uid = env["drones"][0]["uid"]
        i = 0
        for _ in range(8):
            a.state()
        # d1 flies east; steer it north, at full speed, away from its route.
        a.send({"type": "hijackInput", "uid": uid, "dx": 0, "dy": 1})
        b.until(lambda m: m["type"] == "state" and uid in m["hijacked"])
        s0 = b.state()
        for _ in range(10):
            s1 = b.state()
        origin = (s0["drones"][i][0], s0["drones"][i][1])
        moved = _local(s1["drones"][i], origin)
        dt = s1["t"] - s0["t"]
        assert moved[1] > 0.8 * 5.0 * dt and abs(moved[0]) < 0.3 * moved[1], moved
        # Its path has left its route: well off every segment of it.
        route = Peer(url).connect()["drones"][i]["route"]
        assert _off_route(route, s1["drones"][i]) > 30.0
        a.send({"type": "unhijack", "uid": uid})
        b.until(lambda m: m["type"] == "state" and uid not in m["hijacked"])
        fin = b.until(lambda m: m["type"] == "finished", timeout=120)
        rep = fin["report"]
        assert rep["losses_of_separation"] == 0 and rep["drones_dead"] == 0
        log = json.loads((out / "events.json").read_text())
        types = [e["type"] for e in log["scenarios"][0]["events"] if e["uid"] == uid]
        assert "hijack_start" in types and "hijack_end" in types and "rogue" in types
    finally:
        proc.terminate()
        proc.wait(20)


def test_save_writes_the_session_as_a_scenario_the_loader_accepts(tmp_path: Path) -> None:
    srv = _server("crossing.json", 10.0, out_dir=tmp_path)
    try:
        a, _, uid = _started(srv)
        a.send({"type": "hijackInput", "uid": uid, "dx": 0, "dy": 1})
        a.until(lambda m: m["type"] == "hijacked" and m["by"])
        for _ in range(4):  # four ticks flown steered
            a.state()
        a.send({"type": "save"})
        saved = a.until(lambda m: m["type"] == "saved")
        path = Path(saved["path"])
        assert path.parent == tmp_path and path.name.startswith("session-")
        sc = load_scenario(path)
        assert json.loads(path.read_text()) == saved["scenario"]
        moves = [act for d in sc.drones if d.uid == uid for act in d.actions]
        assert len(moves) >= 3 and all(act.action == "move" for act in moves)
    finally:
        srv.close()
