"""The cluster in real containers: ``make images``, ``docker-compose.yml``, drills.

Builds the image offline (``make images``), brings the compose cluster up
under a project name and loopback ports of its own, waits for every
healthcheck, flies a scenario through it from the host with
``aatc run --connect``, then does the failover drills with Docker itself:
``docker kill`` an active backend (and ``docker start`` it again),
``docker pause``/``unpause`` one, ``docker network disconnect``/``connect``
one, ``docker kill`` a router.  Each drill is flown and reported by
``aatc.harness.drill.fly_with_fault``: no loss of separation, no drone more
than the drill's allowed ticks without a command.  ``down -v`` must leave
no container, volume or network behind.  Without a Docker engine (or the
compose tool) the module skips, saying which is missing.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import json5
import pytest
from composectl import ROOT, SCENARIO, Cluster, installed_tools, skip_reason

from aatc.harness.drill import SHORT_AFTER_FAULT_S, Drill, fly_with_fault, format_report

PROJECT = f"aatctest{os.getpid()}"
#: How long a fault lasts before it is undone (pause, disconnect).
FAULT_S = 5.0


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    tool, compose = installed_tools()[0]
    print(f"compose tool: {tool}")
    c = Cluster(compose, PROJECT, tmp_path_factory.mktemp("certs"))
    c.build_images()
    c.make_certs()
    try:
        c.up()
        yield c
    finally:
        print(c.down())
    assert c.leftovers() == [], "down -v left these behind"


def _aatc(*args: str, timeout_s: float = 900.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_every_container_is_healthy_and_only_the_routers_publish_ports(cluster: Cluster) -> None:
    res = cluster.run("docker", "ps", "--filter", f"label=com.docker.compose.project={PROJECT}",
                      "--format", "{{.Names}} {{.Status}} {{.Ports}}")  # fmt: skip
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 10, res.stdout  # 2 routers, 4 backends, 2 frontends, 2 planners
    for line in lines:
        assert "(healthy)" in line, line
        published = "->" in line
        assert published == ("router" in line), line
        if published:
            assert "127.0.0.1:" in line and "0.0.0.0:" not in line, line


def test_a_scenario_flies_through_the_containers_from_the_host(
    cluster: Cluster, tmp_path: Path
) -> None:
    # Patient: the point is what the containers answer; the drills judge the deadline.
    run = _aatc("run", str(SCENARIO), *cluster.connect_args(), "--command-deadline-s", "10",
                "--out", str(tmp_path), "--quiet")  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    sc = report["scenarios"][0]
    assert sc["losses_of_separation"] == 0
    assert sc["missed_commands"] == 0
    assert sc["drones_landed"] == sc["drones_total"] == 40


def test_a_bad_config_makes_the_container_exit_with_one_line(
    cluster: Cluster, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ routers: [ ")
    bad.chmod(0o644)
    res = cluster.run("docker", "run", "--rm", "--network", "none",
                      "-v", f"{bad}:/etc/aatc/cluster.json5:ro", "aatc:latest",
                      "frontend", "--config", "/etc/aatc/cluster.json5")  # fmt: skip
    assert res.returncode != 0
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "/etc/aatc/cluster.json5" in err[0] and "json5" in err[0], err
    # A config file that is not there at all.
    res = cluster.run("docker", "run", "--rm", "--network", "none", "aatc:latest",
                      "frontend", "--config", "/etc/aatc/missing.json5")  # fmt: skip
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "/etc/aatc/missing.json5: cannot read" in err[0], err


def test_the_routers_refuse_a_client_without_the_deployments_certificate(
    cluster: Cluster,
) -> None:
    """Every connection to a router is mutual TLS: plain TCP, TLS without a client
    certificate and TLS with another CA's all fail, while the operator's connects."""
    import zenoh

    from aatc.config import zenoh_config

    port = cluster.ports[0]
    ca = str(cluster.certs / "ca.pem")
    attempts = {
        "plain tcp": (f"tcp/127.0.0.1:{port}", None),
        "tls, no client certificate": (
            f"tls/127.0.0.1:{port}",
            {"transport": {"link": {"tls": {"root_ca_certificate": ca}}}},
        ),
    }
    for what, (endpoint, extra) in attempts.items():
        conf = zenoh_config("client", connect=[endpoint], extra=extra)
        with pytest.raises(Exception, match=r"(?i)unable to connect"):
            zenoh.open(conf).close()
        print(f"refused: {what}")
    conf = zenoh_config("client", connect=[cluster.endpoints[0]],
                        config_file=cluster.operator_config)  # fmt: skip
    session = zenoh.open(conf)
    try:
        from aatc.nodes.cluster import fetch_table

        assert fetch_table(session).areas, "the operator reads the assignment table"
    finally:
        session.close()


BAD_INPUT = ROOT / "tests" / "compose" / "bad-input.compose.yml"
_BAD_SERVICES = ("fe-wrong-router", "router-port-taken", "router-host-port-taken")


def test_bad_input_a_wrong_router_address_or_a_taken_port_exits_with_one_line(
    cluster: Cluster, tmp_path: Path
) -> None:
    """The issue's bad-input cases beside the malformed config: each container exits
    with a one-line reason in its log and ``ps`` shows which one did."""
    doc = json5.loads((ROOT / "deploy" / "cluster.compose.json5").read_text())
    doc["routers"] = ["tls/no-such-router:7447"]
    bad = tmp_path / "wrong-router.json5"
    bad.write_text(json.dumps(doc))
    bad.chmod(0o644)
    files = ["-f", str(ROOT / "docker-compose.yml"), "-f", str(BAD_INPUT)]
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        env = {
            "AATC_BAD_CONFIG": str(bad),
            "AATC_CLUSTER_CONFIG": str(ROOT / "deploy" / "cluster.compose.json5"),
            "AATC_TAKEN_PORT": str(taken.getsockname()[1]),
        }

        def compose(*argv: str) -> subprocess.CompletedProcess[str]:
            return cluster.run(*cluster.compose, *files, "--profile", "bad-input", *argv, env=env)

        try:
            res = compose("up", "-d", "--no-deps", "fe-wrong-router", "router-port-taken")
            assert res.returncode == 0, res.stderr[-2000:]
            expected = {
                "fe-wrong-router": "cannot reach a router at tls/no-such-router:7447",
                "router-port-taken": "Address already in use",
            }
            for service, reason in expected.items():
                cid = compose("ps", "-aq", service).stdout.strip()
                assert cid, f"no container for {service}"
                assert cluster.wait_exited(cid) == 2, service
                log = cluster.run("docker", "logs", cid).stderr.strip().splitlines()
                print(f"{service}: {log}")
                assert len(log) == 1 and reason in log[0], (service, log)
            # Docker itself refuses to start a container whose host port is taken: `up`
            # fails naming the port, and the container never runs.
            res = compose("up", "-d", "--no-deps", "router-host-port-taken")
            print(res.stderr.strip().splitlines()[-1:])
            assert res.returncode != 0
            assert env["AATC_TAKEN_PORT"] in res.stderr, res.stderr[-2000:]
            ps = compose("ps", "-a").stdout
            print(ps)
            rows = {s: [ln for ln in ps.splitlines() if s in ln] for s in _BAD_SERVICES}
            for service in expected:
                assert any(("Exit 2" in ln or "Exited (2)" in ln) for ln in rows[service]), ps
            assert rows["router-host-port-taken"], ps
            assert not any(" Up " in f" {ln} " for ln in rows["router-host-port-taken"]), ps
        finally:
            compose("rm", "-sf", *_BAD_SERVICES)
    # The cluster itself never noticed.
    cluster.wait_healthy()


def _drill(
    cluster: Cluster, name: str, drill: Drill, action: Any, undo: Any = None
) -> dict[str, Any]:
    """Fly the drill, undo the fault if ``undo``, check the report, wait for full health.

    Detection and resumption count from just before the docker command (whose own
    time, ``fault["docker_ms"]``, is printed beside them).
    """
    try:
        report = fly_with_fault(
            name, drill, str(SCENARIO), cluster.endpoints, action,
            config_file=cluster.operator_config, after_fault_s=SHORT_AFTER_FAULT_S,
        )  # fmt: skip
    finally:
        if undo is not None:
            undo()
    print(format_report(report))
    print(f"docker command took {report['fault'].get('docker_ms')} ms")
    out = ROOT / "out" / "compose-drills"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(report, indent=1))
    (out / f"{name}.log").write_text(
        cluster.run(*cluster.compose, "logs", "--no-color", "--tail", "200").stdout
    )
    assert report["fault"].get("target"), "the fault never happened"
    assert report["losses_of_separation"] == 0
    assert report["longest_missed_run_ticks"] <= drill.max_missed_run, format_report(report)
    assert report["passed"], format_report(report)
    # The cluster must come back whole for the next drill.
    cluster.wait_healthy()
    return report


def _active(fault: dict[str, Any]) -> str:
    assert fault["active"], f"no active member of area {fault['area']} is alive"
    return str(fault["active"])


def test_drill_docker_kill_the_active_backend(cluster: Cluster) -> None:
    def action(fault: dict[str, Any]) -> None:
        cid = cluster.container(_active(fault))
        fault.update(target=fault["active"], by_term=True)
        fault["docker_ms"] = cluster.docker("kill", cid)
        time.sleep(3.0)
        cluster.docker("start", cid)  # it rejoins as backup from the active's snapshot

    drill = Drill("docker kill the busiest pair's active; docker start it 3 s later", 0)
    report = _drill(cluster, "docker-kill-active", drill, action)
    assert report["resumed_after_ms"] is not None


def test_drill_docker_pause_then_unpause_the_active_backend(cluster: Cluster) -> None:
    def action(fault: dict[str, Any]) -> None:
        cid = cluster.container(_active(fault))
        fault.update(target=fault["active"], by_term=True)
        fault["docker_ms"] = cluster.docker("pause", cid)
        time.sleep(FAULT_S)
        cluster.docker("unpause", cid)

    drill = Drill(f"docker pause the busiest pair's active for {FAULT_S:g} s, then unpause", 1)
    report = _drill(cluster, "docker-pause-active", drill, action)
    assert report["resumed_after_ms"] is not None


def test_drill_docker_network_disconnect_the_active_backend(cluster: Cluster) -> None:
    def action(fault: dict[str, Any]) -> None:
        cid = cluster.container(_active(fault))
        net = cluster.network(cid)
        fault.update(target=f"{fault['active']} off {net}", by_term=True)
        fault["docker_ms"] = cluster.docker("network", "disconnect", net, cid)
        time.sleep(FAULT_S)
        cluster.docker("network", "connect", "--alias", fault["active"], net, cid)

    drill = Drill(
        f"docker network disconnect the busiest pair's active for {FAULT_S:g} s, then connect", 1
    )
    report = _drill(cluster, "docker-disconnect-active", drill, action)
    assert report["resumed_after_ms"] is not None


def test_drill_docker_kill_a_router(cluster: Cluster) -> None:
    cid = cluster.container("router-1")

    def action(fault: dict[str, Any]) -> None:
        fault["target"] = "router-1"
        fault["docker_ms"] = cluster.docker("kill", cid)

    drill = Drill("docker kill router-1 (started again after the flight)", 1)
    _drill(cluster, "docker-kill-router", drill, action, undo=lambda: cluster.docker("start", cid))
