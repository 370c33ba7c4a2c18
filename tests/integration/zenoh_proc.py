"""Test helper: ``aatc serve`` as a separate process on a free loopback port.

Every wait is bounded; the process is always stopped (SIGINT, then SIGKILL).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from aatc.config import free_port

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
READY_TIMEOUT_S = 60.0


class Serve:
    """``aatc serve --listen tcp/127.0.0.1:<free port> [args]``, started and ready.

    ``command`` replaces the program (``{endpoint}`` in it is the free endpoint);
    ``ready`` is the word its start-up line prints.
    """

    def __init__(
        self, *args: str, attempts: int = 3, command: Sequence[str] = (), ready: str = "ready"
    ) -> None:
        last = ""
        self.ready = ready
        for _ in range(attempts):
            self.port = free_port()
            self.endpoint = f"tcp/127.0.0.1:{self.port}"
            program = [c.format(endpoint=self.endpoint) for c in command] or [
                sys.executable, "-m", "aatc.cli", "serve", "--listen", self.endpoint,
            ]  # fmt: skip
            self.proc = subprocess.Popen(
                [*program, *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                cwd=ROOT,
            )
            self.lines: queue.Queue[str] = queue.Queue()
            self.output: list[str] = []
            threading.Thread(target=self._read, daemon=True).start()
            if self._wait_ready():
                return
            last = "".join(self.output)
            self.stop()
        raise RuntimeError(f"aatc serve did not start:\n{last}")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)

    def _wait_ready(self) -> bool:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    return False
                continue
            if self.ready in line:
                return True
        return False

    @property
    def endpoints(self) -> Sequence[str]:
        return [self.endpoint]

    def signal(self, sig: int) -> None:
        os.kill(self.proc.pid, sig)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        return int(self.proc.returncode)

    def __enter__(self) -> Serve:
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()


def aatc(*args: str, cwd: Path, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def without_wall_time(report: dict) -> dict:
    out = dict(report)
    out.pop("wall_time_s", None)
    return out
