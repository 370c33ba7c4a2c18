"""Registrations while the load test flies, from a process of their own.

The load generator registers drones as it runs: the new drones of a ramp
step, and landed drones for their next mission.  Done by threads of the
generator, they shared its GIL with the loop that flies thousands of drones
and got through about 21 a second at 8,000 drones, where another process got
111 a second from the same service: the ramp then asked for drones it could
not bring in.  Here one child process (its own Zenoh session, ``in_flight``
queries at a time) registers what it is given and sends back, per drone,
whether the service accepted it and why not.

A registration refused as ``busy`` with a retry-after (a service at capacity,
``docs/protocol.md``) is asked again after it, with a second of jitter, as a
real fleet would; it comes back only once it is answered otherwise, and the
parent counts the refusals (``Registrar.busy``).
"""

from __future__ import annotations

import heapq
import itertools
import multiprocessing as mp
import queue
import random
import time
from typing import Any

import numpy as np

from aatc.loadgen.child import Child
from aatc.wire.messages import RegisterReply

__all__ = ["Registrar", "outcome", "tally"]


def outcome(reply: RegisterReply | Exception) -> tuple[bool, str | None]:
    """(accepted, what to count among the failures): an error's code, or a route the
    service could not plan (accepted all the same: the drone is told to HOLD)."""
    if isinstance(reply, Exception):
        return False, str(getattr(reply, "code", type(reply).__name__))
    why = None if reply.status == "ok" else f"no_route:{reply.status}"
    return bool(reply.accepted), why


def tally(failures: dict[str, int], why: str | None) -> None:
    """Count ``why`` (an ``outcome``'s second half) among ``failures``."""
    if why is not None:
        failures[why] = failures.get(why, 0) + 1


class Registrar:
    """The registering process: ``start``, ``submit`` jobs, ``take`` results, ``close``.

    ``failures`` counts what ``outcome`` names, over every job taken.
    """

    def __init__(
        self,
        endpoints: list[str],
        config_file: str | None,
        uids: list[str],
        in_flight: int,
        failures: dict[str, int] | None = None,
    ) -> None:
        self._jobs: Any = mp.get_context("spawn").Queue()
        self._child = Child(
            _serve, (endpoints, config_file, in_flight, self._jobs), "aatc-registrar"
        )
        self._done = self._child.out
        self._uids = uids
        self.failures: dict[str, int] = {} if failures is None else failures
        self.error: str | None = None
        #: Registrations refused as ``busy`` (each asked again after its retry-after).
        self.busy = 0

    @property
    def pid(self) -> int | None:
        return self._child.pid

    def start(self, timeout_s: float = 60.0) -> None:
        """Start the process; returns once its session is open (raises if it cannot)."""
        first = self._child.start(timeout_s)
        what, doc = first if first is not None else ("error", "it did not start in time")
        if what != "ready":
            self.close()
            raise RuntimeError(f"load test registrar: {doc}")

    def submit(self, index: np.ndarray, waypoints: list[np.ndarray]) -> None:
        """Register the drones ``index`` (of ``uids``) with these missions."""
        idx = [int(i) for i in index]
        jobs = [np.asarray(w, float).tolist() for w in waypoints]
        self._jobs.put((idx, [self._uids[i] for i in idx], jobs))

    def take(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The jobs' results that are in: (indices, accepted flags) per chunk."""
        out = []
        while True:
            try:
                what, doc = self._done.get_nowait()
            except queue.Empty:
                return out
            if what == "error":
                self.error = str(doc)
                continue
            if what == "busy":
                self.busy += int(doc)
                continue
            idx, results = doc
            for _, why in results:
                tally(self.failures, why)
            out.append((np.asarray(idx, np.int64), np.array([ok for ok, _ in results], bool)))

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop: registrations still under way are abandoned."""
        if self._child.pid is None:
            return
        self._jobs.put(None)
        self._child.join(timeout_s)


#: Registrations sent back together (a result per chunk, not per drone).
CHUNK = 256


def _serve(
    endpoints: list[str], config_file: str | None, in_flight: int, jobs: Any, done: Any
) -> None:
    from aatc.client.core import Client
    from aatc.client.fleet import register_many

    try:
        client = Client(endpoints, config_file)
    except Exception as exc:  # reported, not raised: the parent says what went wrong
        done.put(("error", f"cannot open a session: {type(exc).__name__}: {exc}"))
        return
    #: Refused as busy: (when to ask again, a tie-breaker, the job), soonest first.
    later: list[tuple[float, int, tuple[list[int], list[str], list[Any]]]] = []
    order = itertools.count()
    try:
        done.put(("ready", None))
        while True:
            if later and later[0][0] <= time.monotonic():
                job = heapq.heappop(later)[2]
            else:
                try:
                    wait = None if not later else max(later[0][0] - time.monotonic(), 0.0)
                    job = jobs.get(timeout=wait)
                except queue.Empty:
                    continue
                if job is None:
                    return
            idx, uids, wps = job
            for a in range(0, len(idx), CHUNK):
                replies = register_many(
                    client, uids[a : a + CHUNK], [np.asarray(w) for w in wps[a : a + CHUNK]],
                    in_flight,
                )  # fmt: skip
                busy = [_retry_after(r) for r in replies]
                again = [j for j, r in enumerate(busy) if r is not None]
                if again:
                    when = time.monotonic() + max(busy[j] or 0.0 for j in again)
                    retry = ([idx[a + j] for j in again], [uids[a + j] for j in again],
                             [wps[a + j] for j in again])  # fmt: skip
                    heapq.heappush(later, (when + random.uniform(0.0, 1.0), next(order), retry))
                    done.put(("busy", len(again)))
                answered = [j for j, r in enumerate(busy) if r is None]
                done.put((
                    "done",
                    ([idx[a + j] for j in answered], [outcome(replies[j]) for j in answered]),
                ))  # fmt: skip
    except Exception as exc:  # the parent counts the drones it never heard of as not back
        done.put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        client.close()


def _retry_after(reply: object) -> float | None:
    """The retry-after of a ``busy`` refusal (ask again after it), else None."""
    if getattr(reply, "code", None) == "busy" and getattr(reply, "retry_s", None) is not None:
        return float(reply.retry_s)  # type: ignore[attr-defined]
    return None
