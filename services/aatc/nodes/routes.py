"""Long routes at registration: asking the planner replicas, off the service's worker.

The node edge of ``Area(remote_routes=True)`` (``aatc.service.area``): the core answers a
registration whose waypoints leave its planning box with ``route_pending`` and lists a
``RouteAsk``; the node hands each ask to a ``RouteFetcher``, whose own threads query the
replicas (``docs/protocol.md``, "Global planner replicas") and give every outcome back
through ``deliver`` (the node puts it in its worker's inbox, so the core is only ever
touched by its worker and a tick never waits for a replica).

Which replica: the live ones, from their liveliness tokens (``aatc/alive/planner/<node>``,
a subscriber with history, so no one-off liveliness query), in an order of their own per
drone (rendezvous hashing of the uid, which spreads drones over the replicas).  Each
attempt asks one replica by name (``aatc/planner/node/<node>/route``) and waits at most
``timeout_s``; a replica that does not answer in time, answers with an error, or is gone
mid-query costs one attempt, and the next attempt goes to the next replica in the order.
With no replica alive the attempt waits ``no_replica_wait_s`` for one.  After ``attempts``
attempts the drone gets no route (``planner_unavailable``, every attempt's failure named);
it may register again.  Meanwhile each attempt is reported (``RouteNews`` with ``done``
False), and the drone's HOLD reason says which replica is being asked.
"""

from __future__ import annotations

import hashlib
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from aatc.service.area import Area
from aatc.service.types import RouteAsk
from aatc.wire import keys
from aatc.wire.messages import ErrorReply, RouteReply, RouteRequest, WireError

__all__ = [
    "ATTEMPT_TIMEOUT_S",
    "PLANNER_UNAVAILABLE",
    "ROUTE_ATTEMPTS",
    "RouteFetcher",
    "RouteNews",
    "apply_route_news",
    "fetcher_for",
    "replica_order",
    "submit_route_asks",
]

log = logging.getLogger("aatc.nodes.routes")

#: Attempts per route, each on the next replica of the drone's order.
ROUTE_ATTEMPTS = 4
#: How long one attempt waits for its replica (a long route with a cold cache takes about a
#: second on a busy machine).
ATTEMPT_TIMEOUT_S = 10.0
#: With no replica alive, an attempt waits this long for one to appear.
NO_REPLICA_WAIT_S = 2.0
#: Routes asked at once: a slow replica holds one thread, not every drone's route.
FETCH_THREADS = 2
#: The status of a drone whose route no replica gave after every attempt.
PLANNER_UNAVAILABLE = "planner_unavailable"


@dataclass(frozen=True, eq=False)
class RouteNews:
    """How the asking for one route goes: an attempt under way (``done`` False: ``message``
    says which replica is asked), or its outcome (the replica's status, message and
    route, or ``planner_unavailable``)."""

    uid: str
    ask: int
    done: bool
    status: str
    message: str
    route: np.ndarray | None = None
    node: str = ""
    #: What the asker attached to the ask (the service node: its session).
    tag: object = None
    #: An outcome's wall-clock wait since the ask was submitted (ms): the fetcher's queue,
    #: every attempt, and the replica's planning.
    wait_ms: float | None = None


def replica_order(uid: str, replicas: list[str] | set[str]) -> list[str]:
    """The order in which ``uid``'s route asks the replicas (rendezvous hashing)."""

    def weight(node: str) -> bytes:
        return hashlib.sha256(f"{uid}\x00{node}".encode()).digest()

    return sorted(replicas, key=weight, reverse=True)


class _AskFailedError(Exception):
    pass


class RouteFetcher:
    """Ask the planner replicas on ``session`` for each submitted ``RouteAsk``."""

    def __init__(
        self,
        session: zenoh.Session,
        deliver: Callable[[RouteNews], None],
        name: str = "routes",
        attempts: int = ROUTE_ATTEMPTS,
        timeout_s: float = ATTEMPT_TIMEOUT_S,
        no_replica_wait_s: float = NO_REPLICA_WAIT_S,
        threads: int = FETCH_THREADS,
    ) -> None:
        if attempts < 1 or timeout_s <= 0 or threads < 1:
            raise ValueError("attempts and threads must be >= 1, timeout_s > 0")
        self.session = session
        self.deliver = deliver
        self.name = name
        self.attempts = attempts
        self.timeout_s = timeout_s
        self.no_replica_wait_s = no_replica_wait_s
        self._live: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._jobs: queue.SimpleQueue[tuple[RouteAsk, object, float] | None] = queue.SimpleQueue()
        self._sub = session.liveliness().declare_subscriber(
            keys.ALIVE_PLANNER_ALL, self._on_alive, history=True
        )
        self._threads = [
            threading.Thread(target=self._run, name=f"aatc-{name}-{i}", daemon=True)
            for i in range(threads)
        ]
        for t in self._threads:
            t.start()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        # On a Zenoh thread: update the set, nothing else.
        node = keys.parse_alive_planner(str(sample.key_expr))
        if node is None:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._live.add(node)
            else:
                self._live.discard(node)

    def replicas(self) -> set[str]:
        """The replicas alive now (their liveliness tokens)."""
        with self._lock:
            return set(self._live)

    def submit(self, ask: RouteAsk, tag: object = None) -> None:
        """Ask for ``ask``'s route; ``tag`` comes back on every ``RouteNews`` of it."""
        self._jobs.put((ask, tag, time.monotonic()))

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        for _ in self._threads:
            self._jobs.put(None)
        for t in self._threads:
            t.join(timeout_s)
        self._sub.undeclare()

    def __enter__(self) -> RouteFetcher:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            job = self._jobs.get()
            if job is None:
                return
            try:
                self._fetch(*job)
            except Exception:  # never lose the thread; the drone is told why
                log.exception("%s: asking for the route of %r failed", self.name, job[0].uid)
                ask, tag, _t0 = job
                self.deliver(
                    RouteNews(
                        ask.uid, ask.ask, True, PLANNER_UNAVAILABLE, "internal error", tag=tag
                    )
                )

    def _fetch(self, ask: RouteAsk, tag: object, t0: float) -> None:
        payload = RouteRequest(ask.waypoints, "auto", ask.uid).encode()
        failures: list[str] = []
        for attempt in range(1, self.attempts + 1):
            if self._stop.is_set():
                return
            of = f"attempt {attempt} of {self.attempts}"
            order = replica_order(ask.uid, self.replicas())
            if not order:
                failures.append("no planner replica alive")
                self._note(ask, tag, f"no planner replica is alive ({of})")
                self._stop.wait(self.no_replica_wait_s)
                continue
            node = order[(attempt - 1) % len(order)]
            self._note(ask, tag, f"asking planner replica {node} ({of})")
            try:
                reply = self._query(node, payload)
            except _AskFailedError as exc:
                failures.append(f"{node}: {exc}")
                log.warning("%s: route of %r, %s: %s: %s", self.name, ask.uid, of, node, exc)
                continue
            self.deliver(
                RouteNews(
                    ask.uid, ask.ask, True, reply.status, reply.message,
                    reply.route if reply.status == "ok" else None, reply.node, tag,
                    1000.0 * (time.monotonic() - t0),
                )
            )  # fmt: skip
            return
        self.deliver(
            RouteNews(
                ask.uid, ask.ask, True, PLANNER_UNAVAILABLE,
                f"no planner replica gave a route in {self.attempts} attempts: "
                + "; ".join(failures), tag=tag, wait_ms=1000.0 * (time.monotonic() - t0),
            )
        )  # fmt: skip

    def _note(self, ask: RouteAsk, tag: object, message: str) -> None:
        self.deliver(RouteNews(ask.uid, ask.ask, False, "pending", message, tag=tag))

    def _query(self, node: str, payload: bytes) -> RouteReply:
        """One replica's answer, or ``_AskFailedError`` saying why there is none."""
        t0 = time.monotonic()
        replies = self.session.get(
            keys.planner_route_of(node), payload=payload, timeout=self.timeout_s
        )
        for reply in replies:
            if reply.ok is not None:
                try:
                    return RouteReply.decode(reply.ok.payload.to_bytes())
                except WireError as exc:
                    raise _AskFailedError(f"a bad reply: {exc.message}") from None
            raw = reply.err.payload.to_bytes()
            try:
                err = ErrorReply.decode(raw)
            except WireError:  # Zenoh's own (a timeout)
                raise _AskFailedError(f"no reply within {self.timeout_s:g} s") from None
            raise _AskFailedError(f"{err.code}: {err.message}")
        if time.monotonic() - t0 < 0.9 * self.timeout_s:
            raise _AskFailedError("no reply: the replica is gone")
        raise _AskFailedError(f"no reply within {self.timeout_s:g} s")


def submit_route_asks(
    fetcher: RouteFetcher | None, area: Area, tag: int, served: dict[str, int]
) -> None:
    """Hand ``area``'s route asks to ``fetcher`` under ``tag`` (the node's session or epoch,
    so news for a replaced one is recognised), counting them in ``served``."""
    if fetcher is None:
        return
    for ask in area.take_route_asks():
        fetcher.submit(ask, tag)
        served["route_asks"] += 1


def apply_route_news(
    area: Area | None, news: RouteNews, tag: int, now_s: float, served: dict[str, int]
) -> bool:
    """An attempt's progress or a route's outcome, given to ``area`` (by the node's worker,
    the core's only user) unless it is for a session or epoch other than ``tag``.  True
    when a route's outcome was taken (the area then has events to drain)."""
    if area is None or news.tag != tag:
        return False
    if not news.done:
        area.route_waiting(news.uid, news.ask, news.message)
        return False
    if not area.deliver_route(
        news.uid, news.ask, news.status, news.message, news.route, now_s, news.node, news.wait_ms
    ):
        return False
    served["routes_delivered" if news.status == "ok" else "routes_failed"] += 1
    return True


def fetcher_for(
    current: RouteFetcher | None,
    wanted: bool,
    session: zenoh.Session,
    put: Callable[[tuple[str, RouteNews]], None],
    node_id: str,
    attempts: int,
    timeout_s: float,
) -> RouteFetcher | None:
    """A node's fetcher: made when a region session first needs one (its news put in the
    node's inbox as ``("route", news)``), kept from then on."""
    if current is not None or not wanted:
        return current
    return RouteFetcher(
        session,
        lambda news: put(("route", news)),
        f"{node_id}-routes",
        attempts=attempts,
        timeout_s=timeout_s,
    )
