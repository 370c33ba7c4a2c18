"""The cluster in real containers: ``make images``, ``docker-compose.yml``, drills.

Builds the image offline (``make images``), brings the compose cluster up
under a project name and loopback ports of its own, waits for every
healthcheck, flies a scenario through it from the host with
``aatc run --connect``, then does the failover drills with Docker itself:
``docker kill`` an active backend (and ``docker start`` it again),
``docker pause``/``unpause`` one, ``docker network disconnect``/``connect``
one, ``docker kill`` a router.  Each drill is flown and reported by
``aatc.nodes.drill.fly_with_fault``: no loss of separation, no drone more
than the drill's allowed ticks without a command.  ``down -v`` must leave
no container, volume or network behind.  Without a Docker engine (or the
compose tool) the module skips, saying which is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from aatc.nodes.drill import Drill, fly_with_fault, format_report

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "great_london_beehive.json"
PROJECT = f"aatctest{os.getpid()}"
#: How long a fault lasts before it is undone (pause, disconnect).
FAULT_S = 5.0


def _compose_cmd() -> list[str] | None:
    if shutil.which("docker") is None:
        return None
    v2 = subprocess.run(["docker", "compose", "version"], capture_output=True, check=False)
    if v2.returncode == 0:
        return ["docker", "compose"]
    return ["docker-compose"] if shutil.which("docker-compose") else None


def _skip_reason() -> str | None:
    if shutil.which("docker") is None:
        return "no docker command on this machine (the compose tests need a Docker engine)"
    info = subprocess.run(["docker", "info"], capture_output=True, text=True, check=False)
    if info.returncode != 0:
        return f"no Docker engine answers `docker info`: {info.stderr.strip()[:200]}"
    if _compose_cmd() is None:
        return "neither `docker compose` nor `docker-compose` is installed"
    base = os.environ.get("BASE_IMAGE")
    has_base = (
        subprocess.run(
            ["docker", "image", "inspect", "aatc-base:bookworm"], capture_output=True, check=False
        ).returncode
        == 0
    )
    if not base and not has_base and shutil.which("debootstrap") is None:
        return "no base image: install debootstrap (apt) or set BASE_IMAGE=python:3.11-slim"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Cluster:
    """The compose project of this test run: its ports, containers and docker actions."""

    def __init__(self) -> None:
        self.compose = _compose_cmd() or []
        self.ports = (_free_port(), _free_port())
        self.env = {
            **os.environ,
            "COMPOSE_PROJECT_NAME": PROJECT,
            "COMPOSE": " ".join(self.compose),
            "AATC_ROUTER1_PORT": str(self.ports[0]),
            "AATC_ROUTER2_PORT": str(self.ports[1]),
        }
        self.endpoints = [f"tcp/127.0.0.1:{p}" for p in self.ports]

    def run(self, *argv: str, timeout_s: float = 900.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            list(argv), cwd=ROOT, env=self.env, capture_output=True, text=True, timeout=timeout_s
        )

    def up(self) -> None:
        res = self.run(*self.compose, "up", "-d")
        assert res.returncode == 0, res.stderr[-3000:]
        self.wait_healthy()

    def wait_healthy(self, timeout_s: float = 300.0) -> None:
        res = self.run(str(ROOT / "deploy" / "compose-wait.sh"), str(int(timeout_s)))
        assert res.returncode == 0, res.stdout + res.stderr[-3000:] + self.logs()

    def container(self, service: str) -> str:
        res = self.run(*self.compose, "ps", "-q", service)
        cid = res.stdout.strip()
        assert res.returncode == 0 and cid, f"no container for {service}: {res.stderr}"
        return cid

    def docker(self, *argv: str) -> float:
        """Run ``docker ARGV``; how long the command took (ms), part of every drill's figures."""
        t0 = time.monotonic()
        res = self.run("docker", *argv, timeout_s=120.0)
        assert res.returncode == 0, f"docker {' '.join(argv)}: {res.stderr}"
        return round((time.monotonic() - t0) * 1000, 1)

    def network(self, cid: str) -> str:
        res = self.run("docker", "inspect", "-f", "{{json .NetworkSettings.Networks}}", cid)
        return next(iter(json.loads(res.stdout)))

    def logs(self) -> str:
        return self.run(*self.compose, "logs", "--tail", "15").stdout[-6000:]

    def leftovers(self) -> list[str]:
        label = f"label=com.docker.compose.project={PROJECT}"
        found = []
        for kind in (["ps", "-aq"], ["volume", "ls", "-q"], ["network", "ls", "-q"]):
            res = self.run("docker", *kind, "--filter", label)
            found += [f"{kind[0]} {x}" for x in res.stdout.split()]
        return found


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    c = Cluster()
    images = c.run("make", "images", timeout_s=1800.0)
    assert images.returncode == 0, images.stdout[-2000:] + images.stderr[-3000:]
    try:
        c.up()
        yield c
    finally:
        down = c.run(*c.compose, "--profile", "bench", "down", "-v", "--remove-orphans")
        print(down.stderr[-2000:])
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
    connect = [a for e in cluster.endpoints for a in ("--connect", e)]
    run = _aatc("run", str(SCENARIO), *connect, "--out", str(tmp_path), "--quiet")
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


def _drill(
    cluster: Cluster, name: str, drill: Drill, action: Any, undo: Any = None
) -> dict[str, Any]:
    """Fly the drill, undo the fault if ``undo``, check the report, wait for full health.

    Detection and resumption count from just before the docker command (whose own
    time, ``fault["docker_ms"]``, is printed beside them).
    """
    try:
        report = fly_with_fault(name, drill, str(SCENARIO), cluster.endpoints, action)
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
