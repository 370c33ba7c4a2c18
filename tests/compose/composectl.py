"""A compose project of one test module: which compose tool, its ports, its containers.

Both compose tools run the same ``docker-compose.yml``: ``docker compose`` (v2, the
Docker CLI plugin) and ``docker-compose`` (1.29, Debian's).  ``test_compose.py``
flies the drills with the first one found (``TOOLS`` order); ``test_compose_tools.py``
brings the cluster up with the other one, so CI runs the file under both.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "great_london_beehive.json"
#: The compose tools, preferred first: (name in messages, argv prefix).
TOOLS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("docker compose (v2)", ("docker", "compose")),
    ("docker-compose (1.x)", ("docker-compose",)),
)


def tool_works(argv: Sequence[str]) -> bool:
    if shutil.which(argv[0]) is None:
        return False
    res = subprocess.run([*argv, "version"], capture_output=True, check=False)
    return res.returncode == 0


def installed_tools() -> list[tuple[str, tuple[str, ...]]]:
    return [(name, argv) for name, argv in TOOLS if tool_works(argv)]


def skip_reason() -> str | None:
    """Why this machine cannot run the compose tests, or None."""
    if shutil.which("docker") is None:
        return "no docker command on this machine (the compose tests need a Docker engine)"
    info = subprocess.run(["docker", "info"], capture_output=True, text=True, check=False)
    if info.returncode != 0:
        return f"no Docker engine answers `docker info`: {info.stderr.strip()[:200]}"
    if not installed_tools():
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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Cluster:
    """One compose project (its own name and loopback ports) and the docker actions on it."""

    def __init__(self, compose: Sequence[str], project: str, certs: Path) -> None:
        self.compose = list(compose)
        self.project = project
        self.ports = (free_port(), free_port())
        #: This run's certificate folder (``aatc certs --compose``), not the developer's.
        self.certs = certs
        self.env = {
            **os.environ,
            "COMPOSE_PROJECT_NAME": project,
            "COMPOSE": " ".join(self.compose),
            "AATC_ROUTER1_PORT": str(self.ports[0]),
            "AATC_ROUTER2_PORT": str(self.ports[1]),
            "AATC_CERTS_DIR": str(certs),
        }
        # Mutual TLS: the host flies as the deployment's operator.
        self.endpoints = [f"tls/127.0.0.1:{p}" for p in self.ports]
        self.operator_config = str(certs / "zenoh" / "operator.json5")

    def connect_args(self) -> list[str]:
        """``aatc run`` arguments that reach the cluster from the host."""
        return [
            *(a for e in self.endpoints for a in ("--connect", e)),
            "--config",
            self.operator_config,
        ]

    def run(
        self, *argv: str, timeout_s: float = 900.0, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            list(argv),
            cwd=ROOT,
            env={**self.env, **(env or {})},
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )

    def build_images(self) -> None:
        res = self.run("make", "images", timeout_s=1800.0)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]

    def make_certs(self) -> None:
        argv = ["certs", "--out", str(self.certs), "--compose", "--embed"]
        res = self.run(sys.executable, "-m", "aatc.cli", *argv, timeout_s=300.0)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]

    def up(self) -> None:
        res = self.run(*self.compose, "up", "-d")
        assert res.returncode == 0, res.stderr[-3000:]
        self.wait_healthy()

    def wait_healthy(self, timeout_s: float = 300.0) -> None:
        res = self.run(str(ROOT / "deploy" / "compose-wait.sh"), str(int(timeout_s)))
        assert res.returncode == 0, res.stdout + res.stderr[-3000:] + self.logs()

    def down(self) -> str:
        res = self.run(*self.compose, "--profile", "bench", "down", "-v", "--remove-orphans")
        return res.stderr[-2000:]

    def container(self, service: str, files: Sequence[str] = ()) -> str:
        res = self.run(*self.compose, *files, "ps", "-aq", service)
        cid = res.stdout.strip()
        assert res.returncode == 0 and cid, f"no container for {service}: {res.stderr}"
        return cid

    def state(self, cid: str) -> tuple[str, int]:
        """(status, exit code) of a container: ("exited", 2), ("running", 0)..."""
        res = self.run("docker", "inspect", "-f", "{{.State.Status}} {{.State.ExitCode}}", cid)
        status, code = res.stdout.split()
        return status, int(code)

    def wait_exited(self, cid: str, timeout_s: float = 120.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            status, code = self.state(cid)
            if status == "exited":
                return code
            time.sleep(0.5)
        raise AssertionError(f"container {cid[:12]} still {status} after {timeout_s:g} s")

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
        label = f"label=com.docker.compose.project={self.project}"
        found = []
        for kind in (["ps", "-aq"], ["volume", "ls", "-q"], ["network", "ls", "-q"]):
            res = self.run("docker", *kind, "--filter", label)
            found += [f"{kind[0]} {x}" for x in res.stdout.split()]
        return found
