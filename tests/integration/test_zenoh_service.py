"""The service over Zenoh: same answers as in process, separate processes, clocks, loss.

* the whole suite passes the engine's acceptance check in process (``acceptance.py``)
  and flies over Zenoh lockstep (bench drones are ``aatc.client``
  drones, the service an embedded dev node on a loopback TCP port) with the
  same report and event list as in process, zero losses of separation and
  zero missed commands;
* ``aatc serve`` in one process and ``aatc run --connect`` in another give the
  report of ``aatc run --inproc``;
* a frozen service makes drones miss commands, counted in the report;
* the real-time clock serves a drone that sends telemetry when it likes.
"""

from __future__ import annotations

import json
import re
import signal
import sys
import threading
from pathlib import Path

import pytest
from acceptance import assert_flew_safely
from zenoh_proc import ROOT, SCENARIOS, Serve, aatc, without_wall_time

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import BenchConfig, run_scenario
from aatc.client import CommandKind, connect
from aatc.harness.lockstep import LockstepLink, fly_zenoh
from aatc.nodes.devnode import DevNode
from aatc.scenario.io import load_scenario
from aatc.scenario.local import waypoints_array

SUITE = sorted(SCENARIOS.glob("*.json"))
FAST = BenchConfig(record_frames=False)


@pytest.fixture(scope="module")
def devnode():
    with DevNode.local() as node:
        yield node


@pytest.mark.parametrize("path", SUITE, ids=[p.stem for p in SUITE])
def test_the_suite_flies_safely_in_process_and_the_same_over_zenoh(
    devnode: DevNode, path: Path
) -> None:
    sc = load_scenario(path)
    inproc = fly_inproc(sc, config=FAST)
    assert_flew_safely(path.name, inproc.report)
    # Equality is the point here, not speed: a generous deadline keeps a busy
    # machine's slow tick from counting as a missed command.
    zenoh = fly_zenoh(sc, devnode.endpoints, config=FAST, command_deadline_s=5.0)
    assert without_wall_time(zenoh.report) == without_wall_time(inproc.report)
    assert zenoh.events == inproc.events
    assert zenoh.report["missed_commands"] == 0
    assert zenoh.report["losses_of_separation"] == 0
    assert zenoh.report["nfz_intrusions"] == 0


def test_serve_and_run_connect_in_separate_processes_match_inproc(tmp_path: Path) -> None:
    demo = str(SCENARIOS / "demo.json")
    with Serve() as serve:
        # Twice in one run: a second bench against the same service starts afresh.
        remote = aatc("run", demo, demo, "--connect", serve.endpoint, "--out",
                      str(tmp_path / "z"), cwd=tmp_path)  # fmt: skip
    local = aatc("run", demo, "--inproc", "--out", str(tmp_path / "i"), cwd=tmp_path)
    assert remote.returncode == 0, remote.stdout + remote.stderr
    assert local.returncode == 0, local.stderr
    assert f"over Zenoh at {serve.endpoint}" in remote.stdout
    assert "in process" in local.stdout
    first, second = json.loads((tmp_path / "z" / "report.json").read_text())["scenarios"]
    (inproc,) = json.loads((tmp_path / "i" / "report.json").read_text())["scenarios"]
    assert first["drones_landed"] == first["drones_total"] == 5
    assert without_wall_time(first) == without_wall_time(inproc)
    assert without_wall_time(second) == without_wall_time(inproc)


def test_aatc_run_defaults_to_zenoh_with_an_embedded_node(tmp_path: Path) -> None:
    proc = aatc("run", str(SCENARIOS / "demo.json"), "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "embedded dev node over Zenoh at tcp/127.0.0.1:" in proc.stdout
    sc = json.loads((tmp_path / "report.json").read_text())["scenarios"][0]
    assert sc["drones_landed"] == sc["drones_total"] and sc["missed_commands"] == 0


def test_router_service_and_bench_as_three_processes(tmp_path: Path) -> None:
    """The distributed shape: a router alone, the service as its client, the bench."""
    from aatc.wire import keys

    demo = str(SCENARIOS / "demo.json")
    router_cmd = (sys.executable, "-m", "aatc.nodes.router", "--listen", "{endpoint}")
    with Serve(command=router_cmd, ready="listening") as router:
        service = Serve(
            "--no-router", "--connect", router.endpoint, "--node-id", "svc-a", "--term", "3",
            command=(sys.executable, "-m", "aatc.cli", "serve"),
        )  # fmt: skip
        with service, connect(router.endpoints) as client:
            tokens = [
                str(r.ok.key_expr)
                for r in client.session.liveliness().get(keys.ALIVE_SVC_ALL, timeout=5.0)
                if r.ok is not None
            ]
            assert tokens == [keys.alive_svc("svc-a")]
            status = client.status()
            assert (status.node, status.term, status.env) == ("svc-a", 3, None)
            run = aatc("run", demo, "--connect", router.endpoint, "--out", str(tmp_path / "z"),
                       "--quiet", cwd=tmp_path)  # fmt: skip
            assert run.returncode == 0, run.stdout + run.stderr
            assert client.status().served["ticks"] > 0
    (zr,) = json.loads((tmp_path / "z" / "report.json").read_text())["scenarios"]
    assert without_wall_time(zr) == without_wall_time(fly_inproc(load_scenario(demo)).report)


def test_run_connect_to_nothing_is_a_clear_error(tmp_path: Path) -> None:
    from aatc.config import free_port

    port = free_port()
    proc = aatc("run", str(SCENARIOS / "demo.json"), "--connect", f"tcp/127.0.0.1:{port}",
                "--out", str(tmp_path), cwd=tmp_path, timeout_s=60)  # fmt: skip
    assert proc.returncode == 2
    assert f"tcp/127.0.0.1:{port}" in proc.stderr and "Traceback" not in proc.stderr


class _Freezer:
    """Wraps a lockstep link: freezes the service process (SIGSTOP) for some ticks."""

    def __init__(self, link: LockstepLink, serve: Serve, ticks: range) -> None:
        self.link, self.serve, self.ticks = link, serve, ticks
        self.frozen = False

    def register(self, reg):
        return self.link.register(reg)

    def ingest(self, batch):
        t = float(batch.time_s[0]) if len(batch) else None
        if t is not None and t in self.ticks and not self.frozen:
            self.serve.signal(signal.SIGSTOP)
            self.frozen = True
        elif self.frozen and (t is None or t >= self.ticks.stop):
            self.serve.signal(signal.SIGCONT)
            self.frozen = False
        return self.link.ingest(batch)

    def tick(self, now_s):
        return self.link.tick(now_s)

    def drain_events(self):
        return self.link.drain_events()


def test_a_frozen_service_makes_drones_miss_commands_and_the_report_counts_them() -> None:
    sc = load_scenario(SCENARIOS / "demo.json")
    frozen = range(20, 24)
    with Serve() as serve, connect(serve.endpoints) as client:
        link = LockstepLink(client, sc, command_deadline_s=0.3, ingest_timeout_s=0.3)
        freezer = _Freezer(link, serve, frozen)
        try:
            run = run_scenario(sc, freezer, FAST)
        finally:
            serve.signal(signal.SIGCONT)
    rep = run.report
    missed = [e for e in run.events if e["type"] == "missed_command"]
    assert rep["missed_commands"] == len(missed) > 0
    assert sum(d["missed_commands"] for d in rep["drones"]) == rep["missed_commands"]
    # Misses happen only while the service is frozen (or just after, while it catches up).
    assert all(frozen.start <= e["t"] <= frozen.stop + 2 for e in missed)
    # Every drone flying then missed every frozen tick, kept its command, hovered, went on.
    flying_then = {e["uid"] for e in run.events if e["type"] == "takeoff" and e["t"] < 20}
    per_drone = {d["uid"]: d["missed_commands"] for d in rep["drones"]}
    assert all(per_drone[u] >= len(frozen) for u in flying_then)
    assert rep["losses_of_separation"] == 0
    assert rep["drones_landed"] == rep["drones_total"]


def test_realtime_clock_serves_a_drone_by_callback_and_iterator() -> None:
    path = SCENARIOS / "head_on.json"
    sc = load_scenario(path)
    spec = sc.drones[0]
    wps = waypoints_array(spec.waypoints)
    with (
        Serve("--scenario", str(path), "--clock", "realtime") as serve,
        connect(serve.endpoints) as client,
    ):
        drone = client.drone(spec.uid)
        got = []
        heard = threading.Event()

        def on_cmd(cmd):
            got.append(cmd)
            heard.set()

        drone.on_command(on_cmd)
        route = drone.register(wps)
        assert route.accepted and route.status == "ok" and len(route.route) >= 2
        # Telemetry whenever the drone likes (5 Hz here); commands come at 1 Hz.
        stop = threading.Event()

        def talk():
            t = 0.0
            while not stop.is_set():
                drone.send_telemetry(wps[0], (0.0, 0.0, 0.0), t)
                t += 0.2
                stop.wait(0.2)

        talker = threading.Thread(target=talk, daemon=True)
        talker.start()
        try:
            streamed = []
            for cmd in drone.commands(timeout_s=5.0):
                streamed.append(cmd)
                if len(streamed) == 2:
                    break
            assert heard.wait(5.0)
            status = client.status()
        finally:
            stop.set()
            talker.join(2.0)
    assert len(streamed) == 2
    a, b = streamed
    assert b.tick > a.tick and b.seq > a.seq and a.tick == int(a.tick)
    assert a.kind == CommandKind.VELOCITY and a.node == "svc-1" and a.term == 1
    # The first command points from the start toward the route's next waypoint.
    assert a.next_waypoint is not None and a.waypoint_index >= 1
    assert got and got[0].seq <= a.seq
    assert status.clock == "realtime" and status.drones == {"active": 1}
    assert status.served["telemetry"] >= 2 and not status.drops


def test_serve_bad_arguments_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "zenoh.json5"
    bad.write_text("{ mode: 'router', listen: { endpoints: [ 'nonsense' ] } ")
    proc = aatc("serve", "--config", str(bad), cwd=tmp_path, timeout_s=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "zenoh.json5" in proc.stderr
    proc = aatc("serve", "--no-router", cwd=tmp_path, timeout_s=60)
    assert proc.returncode == 2 and "--connect" in proc.stderr


def test_the_readme_client_example_runs_against_a_real_time_service(capsys) -> None:
    text = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S)
    assert code is not None and "from aatc.client import" in code.group(1)
    with Serve("--scenario", str(SCENARIOS / "demo.json")) as serve:
        source = code.group(1).replace("tcp/127.0.0.1:7447", serve.endpoint)
        exec(compile(source, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert out.startswith("ok ") and out.count("command ") >= 2 and "VELOCITY" in out
