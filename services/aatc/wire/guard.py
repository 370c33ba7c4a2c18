"""Admission rules for what drones send: rate limits, clock bounds, bounded per-drone state.

Pure logic (no I/O, no threads, no clock of its own: every call is given
``now_s`` on the node's service clock).  The dev service node and the cluster
frontends apply the same rules through one :class:`DroneGuard` each:

* **rate limits** (token buckets): telemetry per drone, checked from the key
  alone before the payload is decoded, so a flooding drone costs the node a
  dictionary look-up per message; registration queries per uid;
* **bounded memory**: per-drone state exists only for tracked drones (at most
  ``max_tracked``); a node that only admits registered drones never allocates
  anything for an unknown uid, and the per-uid registration buckets live in a
  bounded LRU map;
* **expiry**: a tracked drone silent for ``expiry_s`` (real time) after its
  last report is dropped and every per-drone structure of it is freed by the
  node (a drone registered but not heard from yet waits on its pad: it stays,
  bounded by ``max_tracked``);
* **clock bound** (real time): drone clocks need not agree with the service
  clock (``docs/protocol.md``, "Clocks"), so each drone's offset is learned
  from its first accepted report; a later report whose ``t`` drifts from it
  by more than ``max_drift_s`` is stale (delayed, or a resent old state) or
  from the future, and is rejected.

Drops are counted by reason by the caller; :class:`DropLog` says when a reason
deserves a log line (once per ``every_s``, with the count since the last one).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

__all__ = [
    "MAX_CLOCK_DRIFT_S",
    "MAX_REGISTER_BUCKETS",
    "MAX_TRACKED_DRONES",
    "NEW_DRONES_BURST",
    "NEW_DRONES_RATE_PER_S",
    "REGISTER_BURST",
    "REGISTER_RATE_PER_S",
    "SILENT_EXPIRY_S",
    "TELEMETRY_BURST",
    "TELEMETRY_RATE_PER_S",
    "DroneGuard",
    "DropLog",
    "TokenBucket",
]

#: Sustained telemetry per drone; a drone is asked for 1 Hz (5 Hz leaves room for
#: drones that report faster, as the protocol allows).
TELEMETRY_RATE_PER_S = 5.0
#: Reports a drone may send at once (a burst after a link outage, say).
TELEMETRY_BURST = 10.0
#: Sustained registration queries per uid (a drone registers once per mission).
REGISTER_RATE_PER_S = 0.5
REGISTER_BURST = 5.0
#: Real time: how far a report's ``t`` may drift from the drone's learned clock offset.
MAX_CLOCK_DRIFT_S = 5.0
#: Real time: a drone silent this long is dropped from tracking.
SILENT_EXPIRY_S = 30.0
#: Drones tracked at once by one node; registrations beyond are refused (``full``).
MAX_TRACKED_DRONES = 50_000
#: Per-uid registration buckets kept (least recently used ones go first).
MAX_REGISTER_BUCKETS = 50_000
#: Nodes that track a drone on its first report (the frontends, which do not see every
#: registration): reports of untracked drones are decoded at most at this rate, all
#: together, so a flood of made-up uids costs a bounded amount of work.
NEW_DRONES_RATE_PER_S = 2000.0
NEW_DRONES_BURST = 20_000.0
#: A drop reason is logged at most once per this many seconds.
DROP_LOG_EVERY_S = 5.0


class TokenBucket:
    """``rate_per_s`` tokens a second, at most ``burst``; ``take`` spends one if there is one."""

    __slots__ = ("burst", "rate_per_s", "stamp_s", "tokens")

    def __init__(self, rate_per_s: float, burst: float, now_s: float) -> None:
        self.rate_per_s, self.burst = rate_per_s, burst
        self.tokens, self.stamp_s = burst, now_s

    def take(self, now_s: float) -> bool:
        # A clock that went back (a new environment restarts the service clock) refills nothing.
        if now_s > self.stamp_s:
            self.tokens = min(self.burst, self.tokens + (now_s - self.stamp_s) * self.rate_per_s)
            self.stamp_s = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class DropLog:
    """When to log a drop reason: its first drop, then at most once per ``every_s``."""

    def __init__(self, every_s: float = DROP_LOG_EVERY_S) -> None:
        self.every_s = every_s
        self._last: dict[str, float] = {}
        self._since: dict[str, int] = {}

    def note(self, reason: str, now_s: float) -> int | None:
        """Count one drop; the number of drops to report if a line is due now, else None."""
        n = self._since.get(reason, 0) + 1
        last = self._last.get(reason)
        if last is not None and 0.0 <= now_s - last < self.every_s:
            self._since[reason] = n
            return None
        self._last[reason] = now_s
        self._since[reason] = 0
        return n


@dataclass(slots=True)
class _Drone:
    bucket: TokenBucket
    last_seen_s: float
    #: Drone clock minus service clock, from its first accepted report (real time).
    offset_s: float | None = None
    #: The largest such difference seen: the report that came the fastest.  Another
    #: report's delay beyond that one's is time it spent queued on the way.
    best_offset_s: float | None = None


class DroneGuard:
    """Per-drone admission state of one node (see the module docstring)."""

    def __init__(
        self,
        telemetry_rate_per_s: float = TELEMETRY_RATE_PER_S,
        telemetry_burst: float = TELEMETRY_BURST,
        register_rate_per_s: float = REGISTER_RATE_PER_S,
        register_burst: float = REGISTER_BURST,
        max_tracked: int = MAX_TRACKED_DRONES,
        max_register_buckets: int = MAX_REGISTER_BUCKETS,
        expiry_s: float = SILENT_EXPIRY_S,
        max_drift_s: float = MAX_CLOCK_DRIFT_S,
        new_rate_per_s: float = NEW_DRONES_RATE_PER_S,
        new_burst: float = NEW_DRONES_BURST,
    ) -> None:
        if min(telemetry_rate_per_s, register_rate_per_s) <= 0.0:
            raise ValueError("rates must be positive")
        if min(telemetry_burst, register_burst) < 1.0:
            raise ValueError("bursts must be at least 1")
        if max_tracked < 1 or max_register_buckets < 1:
            raise ValueError("max_tracked and max_register_buckets must be at least 1")
        self.telemetry_rate_per_s, self.telemetry_burst = telemetry_rate_per_s, telemetry_burst
        self.register_rate_per_s, self.register_burst = register_rate_per_s, register_burst
        self.max_tracked = max_tracked
        self.max_register_buckets = max_register_buckets
        self.expiry_s = expiry_s
        self.max_drift_s = max_drift_s
        self._drones: dict[str, _Drone] = {}
        self._reg: OrderedDict[str, TokenBucket] = OrderedDict()
        self._new_rate = (new_rate_per_s, new_burst)
        self._new: TokenBucket | None = None

    # --- tracking -----------------------------------------------------------------

    def __contains__(self, uid: object) -> bool:
        return uid in self._drones

    def __len__(self) -> int:
        return len(self._drones)

    def tracked(self) -> list[str]:
        return list(self._drones)

    def full(self) -> bool:
        return len(self._drones) >= self.max_tracked

    def track(self, uid: str, now_s: float, charge: bool = False) -> bool:
        """Start (or restart) tracking ``uid``: a fresh bucket and clock; False if full.

        ``charge``: the report that starts the tracking spends a token of its bucket.
        """
        if uid not in self._drones and self.full():
            return False
        bucket = TokenBucket(self.telemetry_rate_per_s, self.telemetry_burst, now_s)
        if charge:
            bucket.take(now_s)
        self._drones[uid] = _Drone(bucket, now_s)
        return True

    def forget(self, uid: str) -> None:
        self._drones.pop(uid, None)

    def clear(self) -> None:
        """A new environment: every drone and bucket goes."""
        self._drones.clear()
        self._reg.clear()
        self._new = None

    def expire(self, now_s: float) -> list[str]:
        """Forget and return the drones silent for ``expiry_s`` or longer since their last
        report (drones never heard from stay: they wait to take off)."""
        gone = [
            u
            for u, d in self._drones.items()
            if d.offset_s is not None and now_s - d.last_seen_s >= self.expiry_s
        ]
        for uid in gone:
            del self._drones[uid]
        return gone

    def sizes(self) -> dict[str, int]:
        """Sizes of the per-drone structures (for status and the fuzzers' bounds)."""
        return {"tracked": len(self._drones), "register_buckets": len(self._reg)}

    # --- telemetry ----------------------------------------------------------------

    def admit_telemetry(
        self, uid: str | None, now_s: float, new: bool = False, limit: bool = True
    ) -> str | None:
        """From the key alone: None to decode the report, else the drop reason.

        ``unknown_uid`` for a drone not tracked (nothing is allocated for it),
        ``rate_limited`` once its bucket is empty.  ``new``: a node that tracks
        drones from their first report lets untracked ones through, all of them
        together at most at ``new_rate_per_s`` (``new_drones_limited`` beyond).
        ``limit`` False (the lockstep clock, where the bench paces every drone):
        no rate limits, only the tracking rules.
        """
        d = self._drones.get(uid) if uid is not None else None
        if d is None:
            if uid is None:
                return "bad_key"
            if not new:
                return "unknown_uid"
            if not limit:
                return None
            if self._new is None:
                self._new = TokenBucket(*self._new_rate, now_s)
            return None if self._new.take(now_s) else "new_drones_limited"
        return None if not limit or d.bucket.take(now_s) else "rate_limited"

    def check_time(self, uid: str, t_s: float, now_s: float) -> tuple[str, str] | None:
        """Real time: None if report time ``t_s`` fits the drone's clock, else (reason, message)."""
        d = self._drones.get(uid)
        if d is None:
            return None
        if d.offset_s is None:
            return None
        drift = (t_s - now_s) - d.offset_s
        if drift < -self.max_drift_s:
            return "stale_time", (
                f"telemetry from {uid!r}: t {t_s:.3f} s is {-drift:.1f} s behind the drone's "
                f"clock as the service knows it (at most {self.max_drift_s:g} s)"
            )
        if drift > self.max_drift_s:
            return "future_time", (
                f"telemetry from {uid!r}: t {t_s:.3f} s is {drift:.1f} s ahead of the drone's "
                f"clock as the service knows it (at most {self.max_drift_s:g} s)"
            )
        return None

    def seen(self, uid: str, t_s: float, now_s: float) -> float | None:
        """An accepted report: the drone is alive; its first report sets its clock offset.
        Returns how much later than the drone's fastest report this one came (s): the
        time it waited on the way (None for an untracked drone)."""
        d = self._drones.get(uid)
        if d is None:
            return None
        d.last_seen_s = now_s
        offset = t_s - now_s
        if d.offset_s is None:
            d.offset_s = offset
        if d.best_offset_s is None or offset > d.best_offset_s:
            d.best_offset_s = offset
        return d.best_offset_s - offset

    # --- registration ---------------------------------------------------------------

    def admit_register(
        self, uid: str | None, now_s: float, limit: bool = True
    ) -> tuple[str, str] | None:
        """From the key alone: None to decode the registration, else (reason, message).

        ``limit`` False (lockstep): only the cap on tracked drones applies.
        """
        if uid is None:
            return "bad_key", "register: the key names no drone"
        if not limit:
            return self._room(uid)
        bucket = self._reg.get(uid)
        if bucket is None:
            bucket = self._reg[uid] = TokenBucket(
                self.register_rate_per_s, self.register_burst, now_s
            )
            while len(self._reg) > self.max_register_buckets:
                self._reg.popitem(last=False)
        else:
            self._reg.move_to_end(uid)
        if not bucket.take(now_s):
            return "rate_limited", (
                f"register from {uid!r}: too many registrations (at most "
                f"{self.register_rate_per_s:g}/s, {self.register_burst:g} at once); try later"
            )
        return self._room(uid)

    def _room(self, uid: str) -> tuple[str, str] | None:
        if uid not in self._drones and self.full():
            return "full", (
                f"register from {uid!r}: this node tracks {self.max_tracked} drones, "
                "its limit; try another node or later"
            )
        return None
