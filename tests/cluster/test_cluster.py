"""The sharded cluster: the suite flown through real processes, bad input, drills.

``aatc cluster up`` starts 2 routers, 4 area pairs and 2 frontends as
separate processes on free loopback ports; ``aatc run --connect`` flies the
scenario suite (but its 200-drone flight) through them, and every failover
drill runs its fault.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from harness import InProcessCluster, write_config, write_secured_config

from aatc.client.core import Client, ServiceError
from aatc.harness.drill import DRILLS, SHORT_AFTER_FAULT_S, format_report, run_drill
from aatc.nodes.cluster import ClusterLauncher
from aatc.scenario.io import load_scenario, scenario_to_json
from aatc.service.types import CommandKind

ROOT = Path(__file__).resolve().parents[2]
#: The suite but its 200-drone London flight: every other scenario (handovers, conflicts,
#: zones, manned aircraft, rogue and silent drones) crosses the areas' borders here, and
#: the 200-drone flight through the cluster, half of this test's time, is a benchmark
#: (docs/benchmarks.md, "The suite through the local cluster").
SUITE = sorted(p for p in (ROOT / "scenarios").glob("*.json") if p.stem != "london_real_airspace")
#: The plain flights check what the cluster answers, not how fast: a drone waits this
#: long for its command, so a busy machine's slow tick is not counted as a miss.  The
#: drills keep the one-tick deadline: their point is the time to recover.
PATIENT = ("--command-deadline-s", "10")


def _aatc(*args: str, timeout_s: float = 1500.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_the_suite_flies_clean_through_the_local_cluster(tmp_path: Path) -> None:
    config = write_config(tmp_path / "cluster.json5")
    up = _aatc("cluster", "up", "--config", str(config), "--logs", str(tmp_path / "logs"))
    try:
        assert up.returncode == 0, up.stderr
        status = _aatc(
            "cluster", "status", "--config", str(config), "--logs", str(tmp_path / "logs")
        )
        assert status.returncode == 0 and status.stdout.count(" up") == 12, status.stdout
        routers = json.loads(config.read_text())["routers"]
        connect = [a for r in routers for a in ("--connect", r)]
        out = tmp_path / "out"
        run = _aatc("run", *map(str, SUITE), *connect, *PATIENT, "--out", str(out))
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    finally:
        _aatc("cluster", "down", "--config", str(config), "--logs", str(tmp_path / "logs"))
    report = json.loads((out / "report.json").read_text())
    crossed = 0
    for sc in report["scenarios"]:
        assert sc["losses_of_separation"] == 0, sc["name"]
        assert sc["nfz_intrusions"] == 0, sc["name"]
        assert sc["missed_commands"] == 0, sc["name"]
        for d in sc["drones"]:
            assert d["reached"] or d["route_status"] != "ok", (sc["name"], d["uid"])
    events = json.loads((out / "events.json").read_text())
    for sc in events["scenarios"]:
        crossed += sum(1 for e in sc["events"] if e["type"] == "handover_in")
    # The areas are small enough that drones do cross borders, many times.
    assert crossed >= 20


def test_a_secured_cluster_flies_and_refuses_strangers(tmp_path: Path) -> None:
    """Mutual TLS + ACL (``docs/security.md``): the operator's identity flies a scenario."""
    pytest.importorskip("cryptography", reason="aatc certs needs the cryptography package")
    config = write_secured_config(tmp_path / "cluster.json5")
    logs = str(tmp_path / "logs")
    up = _aatc("cluster", "up", "--config", str(config), "--logs", logs)
    try:
        assert up.returncode == 0, up.stderr
        assert "--connect tls/" in up.stdout
        routers = json.loads(config.read_text())["routers"]
        assert all(r.startswith("tls/") for r in routers)
        connect = [a for r in routers for a in ("--connect", r)]
        operator = str(tmp_path / "certs" / "zenoh" / "operator.json5")
        out = tmp_path / "out"
        run = _aatc("run", str(ROOT / "scenarios" / "demo.json"), *connect, "--config", operator,
                    *PATIENT, "--out", str(out), timeout_s=300.0)  # fmt: skip
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        # Without a certificate nobody gets in, not even with the right endpoints.
        stranger = _aatc("run", str(ROOT / "scenarios" / "demo.json"), *connect,
                         "--out", str(tmp_path / "out2"), timeout_s=120.0)  # fmt: skip
        assert stranger.returncode != 0 and "cannot reach a router" in stranger.stderr
        log = (tmp_path / "logs" / "router-1.log").read_text()
        assert "mutual TLS + ACL" in log
    finally:
        _aatc("cluster", "down", "--config", str(config), "--logs", logs)
    report = json.loads((out / "report.json").read_text())
    for sc in report["scenarios"]:
        assert sc["losses_of_separation"] == 0, sc["name"]
        assert sc["missed_commands"] == 0, sc["name"]
        assert all(d["reached"] for d in sc["drones"]), sc["name"]


def test_bad_cluster_input_gets_clear_answers(tmp_path: Path) -> None:
    config = write_config(tmp_path / "c.json5")
    doc = json.loads(config.read_text())
    # A config that leaves a cell unassigned: refused at start-up, naming it.
    broken = dict(doc, areas={**doc["areas"], "a4": doc["areas"]["a4"][1:]})
    (tmp_path / "broken.json5").write_text(json.dumps(broken))
    res = _aatc("frontend", "--config", str(tmp_path / "broken.json5"))
    assert res.returncode == 2 and "assigned to no area" in res.stderr
    twice = dict(doc, areas={**doc["areas"], "a5": [doc["areas"]["a1"][0]]})
    (tmp_path / "twice.json5").write_text(json.dumps(twice))
    res = _aatc("cluster", "up", "--config", str(tmp_path / "twice.json5"))
    assert res.returncode == 2 and "assigned twice" in res.stderr
    res = _aatc("backend", "--config", str(config), "--area", "nowhere", "--role", "active")
    assert res.returncode == 2 and "--area nowhere: not an area" in res.stderr


def test_an_area_that_missed_the_environment_is_asked_again_and_a_dead_one_named() -> None:
    """The frontend asks an area that did not answer the environment again by its own
    key (seen right after a cluster's start); an area with no member at all is named."""
    sc = load_scenario(ROOT / "scenarios" / "demo.json")
    with InProcessCluster(pairs=False) as cluster, Client(cluster.endpoints) as client:
        late = sorted(cluster.config.table.areas)[-1]
        cluster.members.pop(f"{late}-a").close()
        with pytest.raises(ServiceError, match=f"no member of area[(]s[)] {late} loaded"):
            client.load_environment(scenario_to_json(sc))
        # Now its member comes back while the frontend waits between its attempts.
        timer = threading.Timer(0.3, cluster.start_member, (late, "active"))
        timer.start()
        try:
            env = client.load_environment(scenario_to_json(sc))
        finally:
            timer.join()
        assert env.session > 0
        assert cluster.members[f"{late}-a"].served["environments"] == 1


def test_positions_no_area_owns_get_a_clear_answer() -> None:
    sc = load_scenario(ROOT / "scenarios" / "demo.json")
    with InProcessCluster() as cluster, Client(cluster.endpoints) as client:
        env = client.load_environment(scenario_to_json(sc))
        start = sc.drones[0].waypoints
        pts = np.array([[w.lng, w.lat, w.alt] for w in start])
        # Registering from a point outside the cluster's region: refused, saying why.
        outside = pts.copy()
        outside[0, :2] = (2.35, 48.85)
        with pytest.raises(ServiceError, match="which no area of this cluster owns"):
            client.drone("far").register(outside, t=1.0)
        # A registered drone reporting from outside every area: HOLD with the reason.
        d = client.drone("d")
        d.register(pts, t=1.0)
        seq = d.send_telemetry((2.35, 48.85, 60.0), (0, 0, 0), t=1.0)
        client.lockstep_ingest(env.session, 1.0, [("d", seq)])
        tick = client.lockstep_tick(env.session, 1.0)
        assert ("d", tick.commanded[0][1]) in tick.commanded
        cmd = d.wait_command(1.0, 5.0)
        assert cmd is not None and cmd.kind == CommandKind.HOLD
        assert "no area of this cluster owns" in cmd.reason


BEEHIVE = ROOT / "scenarios" / "great_london_beehive.json"


def _store(tmp_path: Path) -> Path:
    """A patch store over the beehive's no-fly zones, for the planner replicas."""
    doc = json.loads(BEEHIVE.read_text())
    nfz = tmp_path / "nfz.geojson"
    nfz.write_text(json.dumps({"type": "FeatureCollection", "features": doc["noFlyZones"]}))
    store = tmp_path / "store"
    res = _aatc(
        "precompute", "--bbox=-0.16,51.49,-0.10,51.53", "--nfz", str(nfz), "--store", str(store),
        "--quiet",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return store


@pytest.mark.parametrize("name", sorted(DRILLS))
def test_failover_drill(name: str, tmp_path: Path) -> None:
    if name == "kill-planner":
        config = write_config(tmp_path / "cluster.json5", planners=2, store=str(_store(tmp_path)))
    else:
        config = write_config(tmp_path / "cluster.json5")
    report = run_drill(
        name, str(config), str(BEEHIVE), tmp_path / "logs", after_fault_s=SHORT_AFTER_FAULT_S
    )
    print(format_report(report))
    assert report["fault"], "the fault never happened"
    assert report["losses_of_separation"] == 0
    assert report["longest_missed_run_ticks"] <= DRILLS[name].max_missed_run, format_report(report)
    if name == "kill-active":
        assert report["fault"]["rejoined_as"] == "backup"
    if name == "kill-planner":
        routes = report["fault"]["routes"]
        assert routes["failed"] == 0 and routes["after_fault"] > 0
        # Both replicas answered: one before the kill, the other after it.
        assert len(routes["by_node"]) == 2
    assert report["passed"]
    assert not ClusterLauncher(str(config), tmp_path / "logs").status()


def test_the_real_time_clock_answers_each_report_within_a_fraction_of_a_second() -> None:
    sc = load_scenario(ROOT / "scenarios" / "great_london_beehive.json")
    drones = sc.drones[:6]
    with InProcessCluster(frontends=2) as cluster, Client(cluster.endpoints) as client:
        client.load_environment(scenario_to_json(sc), clock="realtime")
        handles = []
        for d in drones:
            pts = np.array([[w.lng, w.lat, w.alt] for w in d.waypoints])
            h = client.drone(d.uid)
            assert h.register(pts).status == "ok"
            handles.append((h, pts[0]))
        latencies = []
        clock0 = time.monotonic()  # the drones' own clock
        for _ in range(5):
            sent = {}
            for h, p in handles:
                sent[h.uid] = (time.monotonic(), h.latest.order() if h.latest else None)
                h.send_telemetry(tuple(p), (0.0, 0.0, 0.0), t=time.monotonic() - clock0)
            for h, _ in handles:
                t0, before = sent[h.uid]
                deadline = t0 + 1.0
                while time.monotonic() < deadline:
                    cmd = h.latest
                    if cmd is not None and (before is None or cmd.order() > before):
                        latencies.append(time.monotonic() - t0)
                        break
                    time.sleep(0.005)
            time.sleep(max(0.0, 1.0 - (time.monotonic() - min(t for t, _ in sent.values()))))
        # Every report of every drone got its own command, well within its second.
        assert len(latencies) == 5 * len(handles), latencies
        assert all(cmd.kind == CommandKind.VELOCITY for cmd in (h.latest for h, _ in handles))
        print("real-time command latencies (s):", sorted(round(x, 3) for x in latencies)[-5:])
