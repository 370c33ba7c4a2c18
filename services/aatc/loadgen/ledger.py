"""Which report each command answers; latency, late and missed accounting.

A command does not echo the report it answers, but it carries a whole-second
``tick`` and a drone reporting at 1 Hz gets one command per report with
consecutive ticks (docs/protocol.md, "Clocks").  So the ledger anchors each
drone on its first command (that command answers the latest report sent
before it arrived) and maps every later command to report
``anchor_report + (tick - anchor_tick)``.  A command that maps to no report
held (ahead of the newest, or before it was sent) re-anchors the drone on
its latest report.

Per report: **answered** (latency = command arrival - report sent, on this
machine's monotonic clock), **late** (answered after more than
``late_after_s``), or **missed** (no command by the time its slot in the
ring of the last ``RING`` reports is reused, or by the end).  Figures are
kept per wall second of the report's sending.  Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aatc.constants import TICK_S

__all__ = ["RING", "Ledger", "SecondStats", "percentiles_ms"]

#: Reports remembered per drone: a command more than RING - 1 reports late is a miss.
RING = 8


def percentiles_ms(lat_s: np.ndarray) -> dict[str, float | None]:
    """p50/p95/p99/max of latencies in seconds, as milliseconds (None if empty)."""
    if not len(lat_s):
        return {"p50_ms": None, "p95_ms": None, "p99_ms": None, "max_ms": None}
    p = np.percentile(lat_s, [50, 95, 99]) * 1000.0
    return {
        "p50_ms": round(float(p[0]), 2),
        "p95_ms": round(float(p[1]), 2),
        "p99_ms": round(float(p[2]), 2),
        "max_ms": round(float(lat_s.max()) * 1000.0, 2),
    }


@dataclass
class SecondStats:
    """What happened to the reports sent during one wall second (and commands then)."""

    sent: int = 0
    received: int = 0
    latencies_s: list[float] = field(default_factory=list)
    late: int = 0
    missed: int = 0

    #: Latencies of the second once finished, as an array (a list of floats is 4 x bigger).
    frozen_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def latencies(self) -> np.ndarray:
        if not self.latencies_s:
            return self.frozen_s
        return np.concatenate([self.frozen_s, np.asarray(self.latencies_s, dtype=np.float64)])

    def freeze(self) -> None:
        self.frozen_s = self.latencies()
        self.latencies_s = []


#: A command's tick further than this from its mapped report's sending (service clock)
#: means the mapping went wrong (s): the report is found again by the tick.
MISMATCH_S = 0.75


class Ledger:
    """Reports sent and commands received, per drone (see the module docstring)."""

    def __init__(
        self, n: int = 0, late_after_s: float = TICK_S, service_offset_s: float | None = None
    ) -> None:
        self.late_after_s = late_after_s
        #: Local monotonic time minus the service clock, if known (see ``_anchor``).
        self.service_offset_s = service_offset_s
        self._sent_t = np.zeros((0, RING))
        self._second = np.zeros((0, RING), np.int64)
        self._open = np.zeros((0, RING), bool)
        self._count = np.zeros(0, np.int64)
        self._anchor_rep = np.zeros(0, np.int64)
        self._anchor_tick = np.zeros(0)
        self.seconds: dict[int, SecondStats] = {}
        #: Commands that matched no open report (a second command for one report...).
        self.unmatched = 0
        self.grow(n)

    def grow(self, k: int) -> None:
        self._sent_t = np.vstack([self._sent_t, np.zeros((k, RING))])
        self._second = np.vstack([self._second, np.zeros((k, RING), np.int64)])
        self._open = np.vstack([self._open, np.zeros((k, RING), bool)])
        self._count = np.concatenate([self._count, np.zeros(k, np.int64)])
        self._anchor_rep = np.concatenate([self._anchor_rep, np.full(k, -1, np.int64)])
        self._anchor_tick = np.concatenate([self._anchor_tick, np.zeros(k)])

    def _stats(self, second: int) -> SecondStats:
        s = self.seconds.get(second)
        if s is None:
            s = self.seconds[second] = SecondStats()
        return s

    def _miss(self, rows: np.ndarray, slots: np.ndarray) -> None:
        """Close still-open reports as missed, counted in the second each was sent."""
        gone = self._open[rows, slots]
        if gone.any():
            secs, counts = np.unique(self._second[rows[gone], slots[gone]], return_counts=True)
            for s, c in zip(secs.tolist(), counts.tolist(), strict=True):
                self._stats(s).missed += c
            self._open[rows[gone], slots[gone]] = False

    def sent(self, index: np.ndarray, t_s: float, second: int) -> None:
        """Drones ``index`` (distinct) sent a report at ``t_s`` (wall second ``second``)."""
        index = np.asarray(index, np.int64)
        if not len(index):
            return
        slot = self._count[index] % RING
        self._miss(index, slot)
        self._sent_t[index, slot] = t_s
        self._second[index, slot] = second
        self._open[index, slot] = True
        self._count[index] += 1
        self._stats(second).sent += len(index)

    def restart(self, index: np.ndarray) -> None:
        """Drones ``index`` begin a new flight: close their reports, forget their anchors."""
        index = np.asarray(index, np.int64)
        for s in range(RING):
            self._miss(index, np.full(len(index), s))
        self._anchor_rep[index] = -1

    def received(self, index: np.ndarray, recv_s: np.ndarray, tick_s: np.ndarray) -> None:
        """Commands (in arrival order) for drones ``index``: match each to its report."""
        for i, r, tk in zip(index.tolist(), recv_s.tolist(), tick_s.tolist(), strict=True):
            self._received_one(i, r, tk)

    def _received_one(self, i: int, recv: float, tick: float) -> None:
        count = int(self._count[i])
        if count == 0:
            self.unmatched += 1
            return
        latest = count - 1
        anchored = self._anchor_rep[i] >= 0
        k = latest
        if anchored:
            k = int(self._anchor_rep[i]) + round((tick - self._anchor_tick[i]) / TICK_S)
        slot = k % RING
        # A tick more than ``MISMATCH_S`` from the mapped report's sending (the clock
        # known) is no answer to it: a real-time service labels a report with the whole
        # second nearest to it on the drone's phase (docs/protocol.md, "Clocks").
        off = self.service_offset_s
        mismatched = (
            anchored and off is not None and abs(self._sent_t[i, slot] - off - tick) > MISMATCH_S
        )
        if (
            not anchored
            or not (latest - RING < k <= latest)
            or self._sent_t[i, slot] > recv
            or mismatched
        ):
            # First command of the drone, or one the mapping cannot place.
            k = self._anchor(i, latest, recv, tick)
            slot = k % RING
            self._anchor_rep[i], self._anchor_tick[i] = k, tick
        if not self._open[i, slot]:
            self.unmatched += 1
            return
        self._open[i, slot] = False
        lat = recv - float(self._sent_t[i, slot])
        st = self._stats(int(self._second[i, slot]))
        st.received += 1
        st.latencies_s.append(lat)
        if lat > self.late_after_s:
            st.late += 1

    def _anchor(self, i: int, latest: int, recv: float, tick: float) -> int:
        """The report a command that the tick mapping cannot place answers.

        With the service clock known, the one whose arrival (taken as its
        sending: loopback delays are milliseconds) lies within half a second
        of the command's tick: a real-time AATC service labels a drone's first
        report with the nearest whole second (docs/protocol.md, "Clocks").
        Otherwise, or if none does, the latest report sent.
        """
        if self.service_offset_s is not None:
            for k in range(latest, max(latest - RING, -1), -1):
                sent = float(self._sent_t[i, k % RING])
                if sent <= recv and abs(sent - self.service_offset_s - tick) <= 0.5:
                    return k
        return latest

    def finish_second(self, second: int) -> None:
        """A second whose reports are (nearly all) answered: keep its latencies compactly."""
        st = self.seconds.get(second)
        if st is not None:
            st.freeze()

    def close_all(self) -> None:
        """The end: every report still without a command is missed."""
        n = len(self._count)
        rows = np.arange(n)
        for s in range(RING):
            self._miss(rows, np.full(n, s))
