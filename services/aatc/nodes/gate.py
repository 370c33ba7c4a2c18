"""A node's telemetry gate: its ``DroneGuard`` behind one lock, and the drops it counts.

The dev service node and the cluster frontends admit every report the same
way before anything is decoded: the uid from the key, the drone's rate limit
(real time only: in lockstep the bench paces every drone) and the tracking
rules of ``aatc.wire.guard.DroneGuard``.  What differs is only whether
untracked drones may come in (``new``: a frontend tracks drones from their
first report) and the name in the log lines.

Nodes reach their guard only through the gate, which takes its lock for
every call (a frontend admits on Zenoh threads while its worker tracks and
expires drones), and once per report: ``admit`` from the key, then
``accept`` for the decoded report.  A gate may also keep each accepted
report's delay on the way (``take_delays``): how much later than its drone's
fastest report it came, the queueing a load shedder must see
(``aatc.service.admission``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

import numpy as np

from aatc.wire.guard import DroneGuard, DropLog

__all__ = ["TelemetryGate"]

log = logging.getLogger("aatc.nodes.gate")

#: Report delays kept between two ``take_delays`` (a second's worth, and more).
MAX_DELAYS = 200_000


class TelemetryGate:
    """Admit reports of ``guard``'s drones; ``who`` names the node in log lines.

    The node's only way to its guard: every call takes the lock, so a node
    never holds the guard unlocked nor takes the lock twice for one report.
    ``guard`` stays readable for its settings (``expiry_s``, ``max_tracked``).
    """

    def __init__(
        self, guard: DroneGuard, who: str, new: bool = False, delays: bool = False
    ) -> None:
        """``delays``: keep each accepted report's delay on the way (``take_delays``)."""
        self.guard = guard
        self._lock = threading.Lock()
        self.who = who
        self.new = new
        self._drops: Counter[str] = Counter()
        self._log = DropLog()
        self._delays: list[float] | None = [] if delays else None

    # --- reports ------------------------------------------------------------------------

    def admit(self, uid: str | None, now_s: float, limit: bool) -> str | None:
        """``uid`` (as a report's key names it, None for a key that names no drone) if its
        report is worth decoding, else None (the drop counted and, rarely, logged)."""
        with self._lock:
            why = self.guard.admit_telemetry(uid, now_s, new=self.new, limit=limit)
            if why is None:
                return uid
            self._drops[why] += 1
            n = self._log.note(why, time.monotonic())
        if n is not None:
            log.warning(
                "%s: telemetry dropped (%s): %d since the last line, e.g. from %r",
                self.who, why, n, uid,
            )  # fmt: skip
        return None

    def accept(
        self, uid: str, t_s: float, now_s: float, check_time: bool, seen: bool = True
    ) -> tuple[str, str] | None:
        """A decoded report of ``uid`` at drone time ``t_s``: None if it is taken, else
        (reason, message).

        A gate that lets new drones in (``new``) starts tracking ``uid`` here
        (``full`` when it cannot).  ``check_time`` (real time): the report's time
        must fit the drone's clock.  ``seen``: a taken report marks the drone alive
        (False for one the node drops afterwards, a replay say).
        """
        with self._lock:
            guard = self.guard
            if self.new and uid not in guard and not guard.track(uid, now_s, True):
                return "full", (
                    f"telemetry from {uid!r}: {self.who} tracks its limit of "
                    f"{guard.max_tracked} drones"
                )
            if check_time:
                late = guard.check_time(uid, t_s, now_s)
                if late is not None:
                    return late
            if seen:
                delay = guard.seen(uid, t_s, now_s)
                keep = self._delays
                if keep is not None and delay is not None and len(keep) < MAX_DELAYS:
                    keep.append(delay)
        return None

    def take_delays(self) -> np.ndarray:
        """The delays (s) of the reports taken since the last call: how much later each
        came than its drone's fastest report (``DroneGuard.seen``)."""
        with self._lock:
            out = self._delays or []
            if self._delays is not None:
                self._delays = []
        return np.asarray(out, float)

    def count(self, reason: str) -> None:
        """A drop the node decided itself (a frontend's full backlog: ``overload``)."""
        with self._lock:
            self._drops[reason] += 1

    def take_drops(self) -> Counter[str]:
        """The drops counted since the last call (the node merges them into its status)."""
        with self._lock:
            out, self._drops = self._drops, Counter()
        return out

    # --- registrations and tracking ------------------------------------------------------------

    def admit_register(self, uid: str | None, now_s: float, limit: bool) -> tuple[str, str] | None:
        """``DroneGuard.admit_register`` under the lock."""
        with self._lock:
            return self.guard.admit_register(uid, now_s, limit=limit)

    def track(self, uid: str, now_s: float) -> bool:
        """Start (or restart) tracking ``uid``; False if the guard is full."""
        with self._lock:
            return self.guard.track(uid, now_s)

    def expire(self, now_s: float) -> list[str]:
        """Forget and return the drones silent for the guard's ``expiry_s``."""
        with self._lock:
            return self.guard.expire(now_s)

    def clear(self) -> None:
        """A new environment or session: every drone and bucket goes."""
        with self._lock:
            self.guard.clear()

    def tracked(self) -> list[str]:
        with self._lock:
            return self.guard.tracked()

    def sizes(self) -> dict[str, int]:
        with self._lock:
            return self.guard.sizes()

    def __contains__(self, uid: object) -> bool:
        # One dict look-up: atomic under the GIL, so it needs no lock.
        return uid in self.guard

    def __len__(self) -> int:
        return len(self.guard)
