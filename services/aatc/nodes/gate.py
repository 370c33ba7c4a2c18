"""A node's telemetry gate: ``DroneGuard`` admission from the key, its lock, and its drops.

The dev service node and the cluster frontends admit every report the same
way before anything is decoded: the uid from the key, the drone's rate limit
(real time only: in lockstep the bench paces every drone) and the tracking
rules of ``aatc.wire.guard.DroneGuard``.  What differs is only whether
untracked drones may come in (``new``: a frontend tracks drones from their
first report) and the name in the log lines.  The lock is the guard's: a
frontend admits on Zenoh threads while its worker tracks and expires drones.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

from aatc.wire import keys
from aatc.wire.guard import DroneGuard, DropLog

__all__ = ["TelemetryGate"]

log = logging.getLogger("aatc.nodes.gate")


class TelemetryGate:
    """Admit reports of ``guard``'s drones; ``who`` names the node in log lines."""

    def __init__(self, guard: DroneGuard, who: str, new: bool = False) -> None:
        self.guard = guard
        #: Held for every use of ``guard``, by the gate and by its node.
        self.lock = threading.Lock()
        self.who = who
        self.new = new
        self._drops: Counter[str] = Counter()
        self._log = DropLog()

    def admit(self, key: str, now_s: float, limit: bool) -> bool:
        """Is the report on ``key`` worth decoding?  Counts and (rarely) logs the drop if not."""
        uid = keys.uid_from_key(key)
        with self.lock:
            why = self.guard.admit_telemetry(uid, now_s, new=self.new, limit=limit)
            if why is None:
                return True
            self._drops[why] += 1
            n = self._log.note(why, time.monotonic())
        if n is not None:
            log.warning(
                "%s: telemetry dropped (%s): %d since the last line, e.g. from %r",
                self.who, why, n, uid,
            )  # fmt: skip
        return False

    def count(self, reason: str) -> None:
        """A drop the node decided itself (a frontend's full backlog: ``overload``)."""
        with self.lock:
            self._drops[reason] += 1

    def take_drops(self) -> Counter[str]:
        """The drops counted since the last call (the node merges them into its status)."""
        with self.lock:
            out, self._drops = self._drops, Counter()
        return out
