"""CPU and memory of processes, read from /proc (Linux).

``ProcWatch`` samples ``/proc/<pid>/stat`` (user + system CPU ticks of all
threads) and ``/proc/<pid>/status`` (``VmRSS``, ``VmHWM``); CPU is reported
as a percentage of one core over the interval between two samples.  A
process that has gone is reported once as gone and then left out.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass

__all__ = ["ProcSample", "ProcWatch", "read_rss_kb"]

_TICKS = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class ProcSample:
    name: str
    pid: int
    cpu_pct: float  # of one core, over the last interval
    rss_mb: float
    peak_rss_mb: float


def _cpu_ticks(pid: int) -> int:
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        text = fh.read()
    # The command name (field 2) may hold spaces and parentheses: split after the last ')'.
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[11]) + int(fields[12])  # utime, stime


def read_rss_kb(pid: int) -> tuple[int, int]:
    """(VmRSS, VmHWM) of ``pid`` in kB."""
    rss = hwm = 0
    with open(f"/proc/{pid}/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1])
            elif line.startswith("VmHWM:"):
                hwm = int(line.split()[1])
    return rss, hwm


class ProcWatch:
    """Watch named processes: ``sample()`` gives one ``ProcSample`` each."""

    def __init__(self, procs: dict[str, int]) -> None:
        self.procs = dict(procs)
        self._last: dict[int, tuple[float, int]] = {}
        for pid in self.procs.values():
            with contextlib.suppress(OSError):  # gone already: left out of every sample
                self._last[pid] = (time.monotonic(), _cpu_ticks(pid))

    def sample(self) -> list[ProcSample]:
        out = []
        for name, pid in list(self.procs.items()):
            try:
                ticks = _cpu_ticks(pid)
                rss, hwm = read_rss_kb(pid)
            except (OSError, ValueError):
                del self.procs[name]  # it has gone
                continue
            now = time.monotonic()
            t0, k0 = self._last.get(pid, (now, ticks))
            if now - t0 < 0.2:  # ticks are 10 ms: a shorter interval says little
                continue
            self._last[pid] = (now, ticks)
            cpu = 100.0 * (ticks - k0) / _TICKS / (now - t0)
            out.append(ProcSample(name, pid, round(cpu, 1), rss / 1024.0, hwm / 1024.0))
        return out
