"""Load shedding for a real-time worker: refuse new drones, then hold the newest.

A worker that commands drones in real time has one budget, its wall time: the
per-report work (taking telemetry, ticking, publishing) must leave room for
everything else, or reports wait, commands come late, and past the link-loss
time drones brake and hover wherever they are, next to drones that are still
flying.  Past its capacity a service must shed load, never safety:

1. **Admission**: once the per-report work takes ``LoadLimits.admit_share`` of
   the worker's wall time, new registrations are refused with the code ``busy``
   and a retry-after (``LoadGovernor.refusal``); drones already flying keep
   their service.  A drone costs nothing until it flies, so the load measured
   lags the admissions: the governor also counts the drones admitted but not
   reporting yet, as if each cost what a reporting drone costs now, and admits
   only as many more as fit below the share (``LoadGovernor.room``).  A burst of
   registrations therefore cannot overshoot the capacity before the load shows.
2. **Degraded commands**: above ``LoadLimits.hold_share`` the newest drones are
   commanded HOLD (reason ``overload``) instead of being steered, a growing
   share of them each second the load stays high (``LoadGovernor.hold_fraction``;
   ``newest`` picks them), and fewer again as it falls.  A held drone hovers
   where it is, still an obstacle for every other drone; the oldest drones,
   the ones furthest into their flights, are the last to be held.

The load is measured two ways, and either one sheds.  The worker's own share
misses what happens before a report reaches it: on a machine short of cores the
routers and Zenoh's own threads fall behind first and reports queue on the way
while the worker still idles.  So the governor also takes, once a second, how
late the reports came: each report's delay beyond its drone's fastest one
(``aatc.nodes.gate``), the median over the second: queueing on the way delays
every report alike, and a median is not moved by the few drones whose clocks are
wrong (or lie: more than half of them would have to).  Above ``admit_delay_s`` new
drones are refused, above ``hold_delay_s`` the newest held.

The worker tells the governor how long each piece of real-time work took, how
late its batches started (time it wanted to run but the machine did not let it:
on a shared machine that is load too), and how many drones it commanded
(``note``); once a second it gives the number of drones admitted that have not
reported yet (``update``), and it counts each admission (``admitted``).  The
governor never reads a clock itself, so the same inputs give the same decisions
(the unit tests feed it made-up loads).  Pure: no I/O, no Zenoh.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["Admissions", "LoadGovernor", "LoadLimits", "newest"]


@dataclass(frozen=True)
class LoadLimits:
    """When a real-time worker sheds load; shares are of the worker's wall time."""

    #: New drones are refused while the real-time work takes more than this share:
    #: the rest is for registrations, status queries and the machine's noise.
    admit_share: float = 0.7
    #: Above this share the newest drones are held (HOLD) instead of steered.
    hold_share: float = 0.9
    #: New drones are refused while the reports' median delay on the way (beyond each
    #: drone's fastest) is above this (s).
    admit_delay_s: float = 0.4
    #: Above this delay the newest drones are held (s).
    hold_delay_s: float = 0.8
    #: Share of the drones newly held (or released) per second of high (or low) load.
    hold_step: float = 0.05
    #: Never hold more than this share of the drones: the oldest keep flying.
    max_hold_fraction: float = 0.5
    #: What a refused registration is told to wait before asking again (s).
    retry_after_s: float = 5.0
    #: Weight of the newest second in the smoothed load (1: no smoothing).
    smoothing: float = 0.5
    #: Below this many drones commanded a second the cost per drone is not known yet,
    #: and new drones are admitted while the share allows.
    min_sample: int = 20

    def __post_init__(self) -> None:
        for name in ("admit_share", "hold_share", "hold_step", "max_hold_fraction", "smoothing"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"LoadLimits.{name} must be in (0, 1], got {value!r}")
        if self.hold_share < self.admit_share:
            raise ValueError(
                f"LoadLimits.hold_share ({self.hold_share:g}) must not be below "
                f"admit_share ({self.admit_share:g}): drones are refused before any is held"
            )
        if not 0.0 < self.admit_delay_s <= self.hold_delay_s:
            raise ValueError(
                f"LoadLimits.admit_delay_s ({self.admit_delay_s!r}) must be > 0 and not above "
                f"hold_delay_s ({self.hold_delay_s!r})"
            )
        if not self.retry_after_s > 0.0:
            raise ValueError(f"LoadLimits.retry_after_s must be > 0, got {self.retry_after_s!r}")


class LoadGovernor:
    """The measured load of one real-time worker and what it sheds.

    ``share`` is the smoothed share of wall time the real-time work took over
    the last whole seconds (0 before the first ``update``); ``delay_s`` the
    smoothed median delay of the reports on the way; ``reporting`` the
    drones commanded in the last second; ``room`` how many more drones may be
    admitted (None: as many as like, the cost per drone not known yet).
    """

    def __init__(self, limits: LoadLimits | None = None) -> None:
        self.limits = limits if limits is not None else LoadLimits()
        self.reset()

    def reset(self) -> None:
        """Forget the load measured so far (a new environment, nothing held)."""
        self.share = 0.0
        self.delay_s = 0.0
        self.hold_fraction = 0.0
        self.reporting = 0
        self.room: int | None = None
        self._busy_s = 0.0
        self._commanded = 0
        self._delays: list[np.ndarray] = []
        self._since_s: float | None = None

    def note(self, busy_s: float, commanded: int = 0, delays_s: np.ndarray | None = None) -> None:
        """The worker spent ``busy_s`` of wall time on real-time work (or waiting for the
        machine to run a batch it had due), commanded ``commanded`` drones, and took
        reports that waited ``delays_s`` on the way."""
        self._busy_s += max(busy_s, 0.0)
        self._commanded += max(commanded, 0)
        if delays_s is not None and len(delays_s):
            self._delays.append(np.asarray(delays_s, float))

    def admitted(self, count: int = 1) -> None:
        """``count`` new drones were admitted (they use ``room`` up)."""
        if self.room is not None:
            self.room -= count

    def update(self, now_s: float, waiting: int = 0) -> bool:
        """Fold the work and delays noted since the last update into ``share`` and
        ``delay_s``, and adjust ``hold_fraction`` and ``room``, once at least a second
        has passed; True if it did.  ``waiting``: the drones admitted that have not
        reported yet."""
        if self._since_s is None:
            self._since_s, self._busy_s, self._commanded = now_s, 0.0, 0
            return False
        elapsed = now_s - self._since_s
        if elapsed < 1.0:
            return False
        lim = self.limits
        instant = min(self._busy_s / elapsed, 1.0)
        self.share = lim.smoothing * instant + (1.0 - lim.smoothing) * self.share
        if self._delays:
            median = float(np.median(np.concatenate(self._delays)))
            self.delay_s = lim.smoothing * median + (1.0 - lim.smoothing) * self.delay_s
            self._delays = []
        self.reporting = round(self._commanded / elapsed)
        self._since_s, self._busy_s, self._commanded = now_s, 0.0, 0
        if self.reporting >= lim.min_sample and self.share > 0.0:
            # Each drone, reporting or about to, at what a reporting one costs now.
            capacity = lim.admit_share * self.reporting / self.share
            self.room = int(capacity) - self.reporting - waiting
        else:
            self.room = None if self.share <= lim.admit_share else 0
        if self.share > lim.hold_share or self.delay_s > lim.hold_delay_s:
            self.hold_fraction = min(self.hold_fraction + lim.hold_step, lim.max_hold_fraction)
        elif self.share < lim.admit_share and self.delay_s < lim.admit_delay_s:
            self.hold_fraction = max(self.hold_fraction - lim.hold_step, 0.0)
        return True

    def refusal(self) -> tuple[str, float] | None:
        """None to admit a new drone; else (why, retry-after seconds)."""
        lim = self.limits
        full = self.room is not None and self.room <= 0
        late = self.delay_s > lim.admit_delay_s
        if self.share <= lim.admit_share and self.hold_fraction == 0.0 and not full and not late:
            return None
        why = (
            f"the service is at capacity: its real-time work takes {100 * self.share:.0f} % "
            f"of its time (new drones are admitted below {100 * lim.admit_share:.0f} %"
            + (", counting the drones admitted and not flying yet" if full else "")
            + f"), reports wait {1000 * self.delay_s:.0f} ms on the way (below "
            f"{1000 * lim.admit_delay_s:.0f} ms)"
        )
        if self.hold_fraction > 0.0:
            why += f", and {100 * self.hold_fraction:.0f} % of its drones are held"
        return f"{why}: retry in {lim.retry_after_s:g} s", lim.retry_after_s


def newest(order: np.ndarray, fraction: float) -> np.ndarray:
    """Mask of the ``fraction`` of drones with the highest ``order`` (their admission
    numbers: the most recently admitted), at least one if ``fraction`` > 0."""
    n = len(order)
    k = min(n, int(np.ceil(fraction * n))) if fraction > 0.0 else 0
    mask = np.zeros(n, bool)
    if k:
        mask[np.argpartition(order, n - k)[n - k :]] = True
    return mask


class Admissions:
    """The drones a worker admitted, in order, for its ``LoadGovernor``: the newest are
    held first (``newest_share``), and those not reporting yet are load to come
    (``waiting``, what ``LoadGovernor.update`` takes)."""

    def __init__(self, governor: LoadGovernor) -> None:
        self.governor = governor
        self._order: dict[str, int] = {}
        self._count = 0
        self._waiting: set[str] = set()

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, uid: object) -> bool:
        return uid in self._order

    @property
    def waiting(self) -> int:
        return len(self._waiting)

    def admit(self, uid: str, waiting: bool = True) -> None:
        """``uid`` came in now (its next flight, if it flew before).  ``waiting``: it
        has not reported yet (a registration; a drone handed over already flies)."""
        self._count += 1
        self._order[uid] = self._count
        if waiting:
            self._waiting.add(uid)
        self.governor.admitted()

    def reported(self, uids: Iterable[str]) -> None:
        """These drones report now: their load shows."""
        self._waiting.difference_update(uids)

    def forget(self, uid: str) -> None:
        self._order.pop(uid, None)
        self._waiting.discard(uid)

    def clear(self) -> None:
        self._order.clear()
        self._waiting.clear()

    def newest_share(self, fraction: float) -> tuple[str, ...]:
        """The ``fraction`` of the drones admitted last (none for 0)."""
        if fraction <= 0.0 or not self._order:
            return ()
        uids = np.array(list(self._order), dtype=object)
        order = np.fromiter(self._order.values(), np.int64, len(self._order))
        return tuple(uids[newest(order, fraction)])
