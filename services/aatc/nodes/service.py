"""The service node: the ``Area`` core behind the AATC wire protocol.

A thin adapter.  One worker thread owns the ``Area`` (so it needs no locks):
queries reach it through a queue (their Zenoh callbacks never block and never
call back into Zenoh), telemetry through a ring Zenoh fills without taking
the GIL (``MAX_BACKLOG`` reports, oldest dropped first).  The worker
validates every message with ``aatc.wire.messages`` and answers:

* ``aatc/svc/env`` (query): load an environment (a scenario document) with a
  clock, ``lockstep`` or ``realtime``; this replaces the area and forgets
  every drone, and names a new *session*;
* ``aatc/drone/<uid>/register`` (query): plan the drone's route; in a region scenario
  (``settings.region``) a route that leaves the planning box is asked of the planner
  replicas (``aatc.nodes.routes``, off the worker) while the drone holds with the reason
  ``route_pending``, and flown once it comes;
* ``aatc/t/<uid>/<cell>`` (put, ``keys.drone_telemetry``): checked against its key's
  uid and cell (``aatc.nodes.reports``) and kept as the drone's latest report
  until the next tick takes all of them as one batch;
* lockstep clock: ``aatc/svc/lockstep/ingest`` waits until the telemetry the
  bench lists has arrived and ingests it as one batch; ``.../tick`` runs one
  tick and publishes every command;
* real-time clock: every ``RT_BATCH_S`` (100 ms) of wall time the node takes
  the telemetry that has arrived and commands the drones whose reports are
  new, each on its own phase of the second (at most one command per drone
  per tick period, ``tick`` a whole second), from the latest state of all
  the others; it announces each whole second;
* ``aatc/svc/status`` (query): status and counters;
* ``aatc/svc/airspace`` (query, the operator's): add, change or remove a live no-fly zone
  (``Area.add_zone`` / ``Area.remove_zone``, on the worker like everything else); the
  answer lists the live zones, or is an error reply: ``bad_zone`` with the core's
  ``ZoneError`` message, ``unknown_zone`` for a remove of no such zone.

Bad input never stops the node and never touches the ``Area``: a query gets an
error reply naming the problem; a publication is dropped, counted by reason
(``StatusReply.drops``) and logged (at most once per reason every few seconds).
What drones send passes ``aatc.wire.guard.DroneGuard`` first: telemetry of an
unregistered drone, or beyond a drone's rate limit, is dropped from its key
alone (nothing decoded, nothing allocated);
registrations are rate limited per uid and refused once the node tracks its
maximum of drones; in real time, reports off the drone's clock are rejected
and drones silent for ``SILENT_EXPIRY_S`` are forgotten.

Past its capacity (real time) the node sheds load, never safety
(``aatc.service.admission``): it measures the share of the worker's wall time
its per-report work takes, refuses new registrations with ``busy`` and a
retry-after above one share, and commands the newest drones HOLD above a
higher one.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from aatc.constants import MAX_ACCEL_MPS2, MAX_SPEED_MPS, TICK_S
from aatc.nodes.airspace import take_zone
from aatc.nodes.commands import put_commands
from aatc.nodes.environment import build_environment
from aatc.nodes.gate import TelemetryGate
from aatc.nodes.live_manned import take_live_manned
from aatc.nodes.reports import KeyedPayload, Report, decode_reports
from aatc.nodes.routes import (
    ATTEMPT_TIMEOUT_S,
    ROUTE_ATTEMPTS,
    RouteFetcher,
    RouteNews,
    apply_route_news,
    fetcher_for,
    submit_route_asks,
)
from aatc.nodes.worker import NodeWorker
from aatc.service.admission import Admissions, LoadGovernor, LoadLimits
from aatc.service.area import Area
from aatc.service.live_manned import LiveManned
from aatc.service.schedule import RealtimeSchedule
from aatc.service.types import CommandBatch, Registration, TelemetryBatch
from aatc.wire import keys
from aatc.wire.guard import DroneGuard
from aatc.wire.live_manned import LIVE_MANNED
from aatc.wire.messages import (
    AirspaceReply,
    AirspaceRequest,
    ClockTick,
    EnvReply,
    EnvRequest,
    ErrorReply,
    IngestReply,
    LockstepIngest,
    LockstepTick,
    RegisterReply,
    RegisterRequest,
    StatusReply,
    TickReply,
    WireError,
)
from aatc.wire.ring import declare_ring, take_waiting
from aatc.wire.seq import SeqFilter

__all__ = ["ServiceNode"]

log = logging.getLogger("aatc.nodes.service")

#: How long a lockstep ingest waits for the telemetry it was told to expect.
INGEST_DEADLINE_S = 2.0
#: Telemetry waiting for the worker is kept in a ring of this many reports (the
#: oldest go first): a flood must not grow the node's memory without bound.
#: Queries are never dropped (each one is bounded by its querier's timeout).
MAX_BACKLOG = 200_000
#: Real-time clock: how often the worker commands the drones whose telemetry has
#: arrived.  Drones report spread over the second, so one tick for everyone would
#: make a drone wait up to a whole second; this bounds the wait by about one batch.
RT_BATCH_S = 0.1
#: How long the worker waits for a query before it looks at the telemetry ring again.
TELEMETRY_POLL_S = 0.005
#: How long the worker may spend on waiting queries (registrations, say) in one round
#: before it looks at the telemetry again.  One query a round starved registrations
#: under load (about 25 a second with 10,000 drones reporting); a whole second's
#: worth at once would delay the real-time batches.
QUERY_BUDGET_S = 0.025


class ServiceNode(NodeWorker):
    """Declare the service's queryables and subscribers on ``session``; serve until ``close``."""

    def __init__(
        self,
        session: zenoh.Session,
        node_id: str = "svc-1",
        term: int = 1,
        ingest_deadline_s: float = INGEST_DEADLINE_S,
        initial_env: EnvRequest | None = None,
        rt_batch_s: float = RT_BATCH_S,
        guard: DroneGuard | None = None,
        start_worker: bool = True,
        route_timeout_s: float = ATTEMPT_TIMEOUT_S,
        route_attempts: int = ROUTE_ATTEMPTS,
        load_limits: LoadLimits | None = None,
        governor: LoadGovernor | None = None,
    ) -> None:
        """``start_worker`` False: no worker thread; the caller drives ``_handle`` and
        ``_realtime_tick`` itself (the in-process fuzzers do).  ``route_timeout_s`` and
        ``route_attempts``: how long one ask of a planner replica waits, and how many
        replicas are tried, for a long route (``aatc.nodes.routes``).  ``load_limits``:
        when the real-time clock sheds load (``aatc.service.admission``); ``governor``:
        the one that measures and decides (a test may script its load), else a new one."""
        if not 0.0 < rt_batch_s <= TICK_S:
            raise ValueError(f"rt_batch_s must be in (0, {TICK_S:g}] s, got {rt_batch_s!r}")
        self.session = session
        self.rt_batch_s = rt_batch_s
        self.node_id = node_id
        self.term = term
        self.ingest_deadline_s = ingest_deadline_s
        #: Refused queries by code (``drops``: dropped publications).
        self.errors: Counter[str] = Counter()
        super().__init__(f"service node {node_id}", log, refusals=self.errors)
        # State owned by the worker thread only.
        self._area: Area | None = None
        self._env_name: str | None = None
        self._clock: str | None = None
        self._session_no = 0
        self._t0 = time.monotonic()
        #: The registered drones and their buckets (the worker's; the lock lets
        #: ``state_sizes`` be read from any thread).
        self._gate = TelemetryGate(
            guard if guard is not None else DroneGuard(), f"service node {node_id}", delays=True
        )
        #: A drone is forgotten no sooner than its core declares it lost: until then it
        #: may come back, and the core would refuse it a new registration.
        self._expiry_floor_s = self._gate.guard.expiry_s
        self._next_expiry_s = 0.0
        self._seq = SeqFilter()
        self._pending: dict[str, tuple[Report, float]] = {}
        self._barrier: tuple[Any, LockstepIngest, float] | None = None
        self._last_tick = -np.inf
        self._next_rt_tick = 0.0
        #: Real-time clock: which drones are due a command in the next batch.
        self._schedule = RealtimeSchedule()
        #: Real-time compute of the last whole second (worst batch), for status.
        self._rt_max_us = 0
        self._rt_max_us_prev = 0
        # Command seqs run on across environments and, starting from the node's start
        # time in ms, across restarts too: a drone never sees one go back.
        self._cmd_seq: dict[str, int] = {}
        self._cmd_seq_base = int(time.time() * 1000)
        self._events: list[dict[str, Any]] = []
        self._epoch_ms = 0
        # Load shedding (real time): the measured share of the worker's time the
        # per-report work takes; each drone's admission number (the newest are held
        # first) and the drones held for overload this second.
        self._load = governor if governor is not None else LoadGovernor(load_limits)
        self._admitted = Admissions(self._load)
        self._held: tuple[str, ...] = ()
        #: Long routes from the planner replicas: started with the first region scenario.
        self._routes: RouteFetcher | None = None
        self._route_timeout_s = route_timeout_s
        self._route_attempts = route_attempts
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._cmd_keys: dict[str, zenoh.KeyExpr] = {}
        if initial_env is not None:
            self._load_env(initial_env)

        put = self._inbox.put
        block = zenoh.CongestionControl.BLOCK
        self._clock_pub = session.declare_publisher(keys.CLOCK_TICK, congestion_control=block)
        self._entities = [
            *(
                session.declare_queryable(key, lambda q, k=kind: put(("q", k, q)), complete=True)
                for key, kind in (
                    (keys.DRONE_REGISTER_ALL, "register"),
                    (keys.ENV, "env"),
                    (keys.LOCKSTEP_INGEST, "ingest"),
                    (keys.LOCKSTEP_TICK, "tick"),
                    (keys.STATUS, "status"),
                    (keys.AIRSPACE, "airspace"),
                )
            ),
        ]
        # Telemetry waits in a ring (``aatc.wire.ring``): no callback takes the GIL.
        self._telemetry = declare_ring(session, keys.DRONE_TELEMETRY_ALL, MAX_BACKLOG)
        self._entities.append(self._telemetry)
        # Live manned traffic (aatc adsb-feed): a few messages a second, through the inbox.
        self._entities.append(
            session.declare_subscriber(LIVE_MANNED, lambda s: put(("live", s.payload.to_bytes())))
        )
        self._token = session.liveliness().declare_token(keys.alive_svc(node_id))
        self._thread = threading.Thread(target=self._run, name=f"aatc-{node_id}", daemon=True)
        if start_worker:
            self._thread.start()

    def _admit_telemetry(self, key: str) -> tuple[str, str] | None:
        """From the key alone: the drone's (uid, cell) if its report is worth decoding,
        else None (the drop counted)."""
        parsed = keys.parse_telemetry_key(key)
        if self._area is None:  # the worker says why: no environment loaded
            if parsed is None:
                self._drop(WireError("bad_key", f"telemetry on {key!r}: the key names no drone"))
            return parsed
        uid = self._gate.admit(
            None if parsed is None else parsed[0], self._clock_s(), limit=self._clock == "realtime"
        )
        return parsed if uid is not None else None

    def _clock_s(self) -> float:
        """The service clock for rate limits: real time, else the last lockstep tick."""
        if self._clock == "realtime":
            return self._now()
        return max(float(self._last_tick), 0.0)

    def close(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._inbox.put(None)
        if self._thread.ident is not None:  # started (the fuzzers drive the worker themselves)
            self._thread.join(timeout_s)
        for ent in self._entities:
            ent.undeclare()
        self._token.undeclare()
        if self._routes is not None:
            self._routes.close()
        for pub in [self._clock_pub, *self._publishers.values()]:
            pub.undeclare()

    def __enter__(self) -> ServiceNode:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # --- the worker --------------------------------------------------------------

    def _now(self) -> float:
        """Seconds on the real-time service clock: since the environment was loaded."""
        return time.monotonic() - self._t0

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                t0 = time.perf_counter()
                took = self._pull_telemetry()
                self._load.note(time.perf_counter() - t0)
            except Exception:  # never let one bad moment stop the service
                took = 0
                self._internal()
            # Queries wake the worker at once; the ring is looked at again this soon.
            wait = 0.0 if took else TELEMETRY_POLL_S
            if self._barrier is not None:
                wait = min(wait, self._barrier[2] - time.monotonic())
            if self._clock == "realtime":
                wait = min(wait, self._next_rt_tick - self._now())
            try:
                item = self._inbox.get(timeout=max(wait, 0.0))
            except queue.Empty:
                item = None
            try:
                if item is not None:
                    self._handle_waiting(item)
                self._check_barrier()
                if self._clock == "realtime" and self._now() >= self._next_rt_tick:
                    self._realtime_tick()
            except Exception:  # never let one bad moment stop the service
                self._internal()

    def _handle_waiting(self, item: tuple[Any, ...]) -> None:
        """``item``, then the queries behind it until the inbox is empty, the round's
        ``QUERY_BUDGET_S`` is spent or a real-time batch is due."""
        until = time.monotonic() + QUERY_BUDGET_S
        while True:
            try:
                self._handle(item)
            except Exception:  # one bad query must not cost the others
                self._internal()
            if time.monotonic() >= until or self._stop.is_set():
                return
            if self._clock == "realtime" and self._now() >= self._next_rt_tick:
                return
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return
            if item is None:  # close: the loop sees the stop flag
                return

    def _pull_telemetry(self) -> int:
        """Handle every report waiting in the ring; returns how many there were.

        They are stamped with the time they are taken (the worker looks at the
        ring between any two things it does, so within about one real-time
        batch of their arrival).  Each is admitted from its key first (rate
        limits count every report); then, in real time, of a drone's several
        reports only the newest is decoded: a worker that fell behind would
        otherwise spend its time on reports a newer one already replaces, and
        fall further behind (``served["superseded"]`` counts the others).
        """
        samples = take_waiting(self._telemetry, MAX_BACKLOG)
        if not samples:
            return 0
        arrived = time.monotonic()
        admit = self._admit_telemetry
        keyed = [(got, smp) for smp in samples if (got := admit(str(smp.key_expr))) is not None]
        if self._clock == "realtime":
            newest = {got[0]: (got, smp) for got, smp in keyed}
            self.served["superseded"] += len(keyed) - len(newest)
            keyed = list(newest.values())
        try:
            self._take_reports(
                [(uid, cell, smp.payload.to_bytes()) for (uid, cell), smp in keyed], arrived
            )
        except Exception:  # never let one bad moment stop the service
            self._internal()
        return len(samples)

    def _handle(self, item: tuple[Any, ...]) -> None:
        if item[0] == "tel":
            self._on_telemetry(item[1], item[2], item[3])
            return
        if item[0] == "live":
            self._on_live_manned(item[1])
            return
        if item[0] == "route":
            self._on_route_news(item[1])
            return
        _, kind, query = item
        # A reply is final only once the query is dropped: ``with query`` drops it
        # right after the answer, instead of whenever the last reference goes.
        if kind == "ingest":  # answered when its telemetry is in (``_check_barrier``)
            try:
                self._on_ingest(query, self._payload(query))
            except Exception as exc:
                with query:
                    self._reply_error(query, kind, exc)
            return
        answers: dict[str, Callable[[bytes], bytes]] = {
            "register": lambda p: self._on_register(str(query.key_expr), p),
            "env": self._on_env,
            "tick": self._on_tick,
            "airspace": self._on_airspace,
        }
        self._answer(query, kind, answers.get(kind, lambda _p: self._status().encode()))

    def _need_area(self, clock: str | None = None) -> Area:
        if self._area is None:
            raise WireError(
                "not_ready", f"no environment loaded: send one as a query on {keys.ENV} first"
            )
        if clock is not None and self._clock != clock:
            raise WireError(
                "wrong_clock", f"this service runs the {self._clock} clock, not the {clock} one"
            )
        return self._area

    # --- environment ----------------------------------------------------------------

    def _on_env(self, payload: bytes) -> bytes:
        req = EnvRequest.decode(payload)
        self._load_env(req)
        self.served["environments"] += 1
        return EnvReply(
            self._session_no, self._env_name or "", req.clock, self.node_id, self.term
        ).encode()

    def _load_env(self, req: EnvRequest) -> None:
        loaded = build_environment(req)
        scenario, env, region = loaded.scenario, loaded.env, loaded.remote_routes
        if self._barrier is not None:
            query = self._barrier[0]
            self._barrier = None
            with query:
                query.reply_err(
                    ErrorReply(
                        "session", "the environment was replaced during this ingest"
                    ).encode()
                )
        self._area = Area(env, constants=loaded.constants, remote_routes=region)
        self._routes = fetcher_for(
            self._routes, region, self.session, self._inbox.put, self.node_id,
            self._route_attempts, self._route_timeout_s,
        )  # fmt: skip
        self._gate.guard.expiry_s = max(self._expiry_floor_s, self._area.config.lost_after_s)
        self._env_name = scenario.name
        self._clock = req.clock
        self._session_no += 1
        # Wall time: a drone keeps ordering commands right across service restarts.
        self._epoch_ms = int(time.time() * 1000)
        self._t0 = time.monotonic()
        if req.clock == "realtime":  # live traffic is timed by the wall clock
            self._area.live_manned = LiveManned(env.frame)
            self._area.live_epoch_s = time.time() - self._now()
        self._next_rt_tick = self.rt_batch_s
        self._schedule.clear()
        self._gate.clear()
        self._cmd_keys.clear()
        self._load.reset()
        self._admitted.clear()
        self._held = ()
        # Forget command seqs too, but never let a drone's next one go back.
        self._cmd_seq_base = max(self._cmd_seq_base, *self._cmd_seq.values(), 0)
        self._cmd_seq.clear()
        self._seq.clear()
        self._pending.clear()
        self._events.clear()
        self._last_tick = -np.inf
        log.info(
            "service node %s: environment %r loaded, %s clock, session %d",
            self.node_id,
            scenario.name,
            req.clock,
            self._session_no,
        )

    def _on_live_manned(self, payload: bytes) -> None:
        """Live manned positions: kept by the area (real-time clock) as obstacles."""
        bad = take_live_manned(self._area, payload, self.drops, self.served)
        if bad is not None:
            self._log_bad("live manned message dropped", bad, self.drops[f"live_manned_{bad.code}"])

    # --- registration -----------------------------------------------------------------

    def _on_register(self, key: str, payload: bytes) -> bytes:
        area = self._need_area()
        key_uid = keys.uid_from_key(key)
        # Rate limit and capacity first, from the key: a registration flood costs no decoding.
        why = self._gate.admit_register(key_uid, self._clock_s(), limit=self._clock == "realtime")
        if why is not None:
            raise WireError(*why)
        refusal = self._load.refusal() if self._clock == "realtime" else None
        if refusal is not None:  # at capacity: the drones flying keep their service
            raise WireError("busy", f"register from {key_uid!r}: {refusal[0]}", refusal[1])
        req = RegisterRequest.decode(payload)
        if key_uid != req.uid:
            raise WireError(
                "uid_mismatch", f"register.uid {req.uid!r} does not match the key's uid {key_uid!r}"
            )
        if req.max_speed_mps is not None and req.max_speed_mps < MAX_SPEED_MPS:
            raise WireError(
                "invalid",
                f"register.lim.vmax: the service commands up to {MAX_SPEED_MPS:g} m/s; "
                f"a drone limited to {req.max_speed_mps:g} m/s cannot be served",
            )
        if req.max_accel_mps2 is not None and req.max_accel_mps2 < MAX_ACCEL_MPS2:
            raise WireError(
                "invalid",
                f"register.lim.amax: the service assumes {MAX_ACCEL_MPS2:g} m/s^2; "
                f"a drone limited to {req.max_accel_mps2:g} m/s^2 cannot be served",
            )
        t = req.t if self._clock == "lockstep" else self._now()
        res = area.register(
            Registration(req.uid, req.waypoints, time_s=t, drone_class=req.drone_class)
        )
        self._events.extend(area.drain_events())
        self._ask_routes(area)
        if not res.accepted:
            # The core's message names the drone and the problem; pass it on as it is,
            # so a bench over Zenoh reports exactly what one in process does.
            raise WireError("refused", res.message)
        # admit_register checked the room; only a race gets here
        if not self._gate.track(req.uid, self._clock_s()):
            raise WireError("full", f"register from {req.uid!r}: this node tracks its limit")
        self._seq.reset(req.uid)
        self._pending.pop(req.uid, None)
        self._admitted.admit(req.uid)
        self.served["registrations"] += 1
        events, self._events = self._events, []
        return RegisterReply(
            req.uid, True, res.status, res.message, res.route, res.route_length_m, events
        ).encode()

    # --- live geofences ---------------------------------------------------------------------

    def _on_airspace(self, payload: bytes) -> bytes:
        """Add, change or remove a live zone; the core is untouched by a bad one."""
        area = self._need_area()
        req = AirspaceRequest.decode(payload)
        if req.session is not None:
            self._check_session(req.session)
        take_zone(area, req)
        self._events.extend(area.drain_events())
        self.served["zones_added" if req.op == "add" else "zones_removed"] += 1
        log.info("service node %s: live zone %r: %s", self.node_id, req.zone_id, req.op)
        t = self._now() if self._clock == "realtime" else float(max(self._last_tick, 0.0))
        return AirspaceReply(
            req.op, req.zone_id, tuple(area.zones), tuple(area.zones_in_force()), t
        ).encode()

    # --- long routes from the planner replicas -----------------------------------------

    def _ask_routes(self, area: Area) -> None:
        """Hand the core's route asks to the fetcher (its threads query the replicas)."""
        submit_route_asks(self._routes, area, self._session_no, self.served)

    def _on_route_news(self, news: RouteNews) -> None:
        """An attempt's progress or a route's outcome, for the core (the worker's own)."""
        if self._area is None:
            return
        now = self._now() if self._clock == "realtime" else float(max(self._last_tick, 0.0))
        if apply_route_news(self._area, news, self._session_no, now, self.served):
            self._events.extend(self._area.drain_events())

    # --- telemetry -----------------------------------------------------------------------

    def _on_telemetry(self, admitted: tuple[str, str], payload: bytes, arrived: float) -> None:
        """One report admitted from its key (``admitted``: the uid and cell it names)."""
        self._take_reports([(*admitted, payload)], arrived)

    def _take_reports(self, items: list[KeyedPayload], arrived: float) -> None:
        """Reports admitted from their keys: decoded and checked against their keys in one
        pass (``aatc.nodes.reports``), then each checked against its drone's state."""
        msgs, bad = decode_reports(items)
        for exc in bad:
            self._drop(exc)
        for msg in msgs:
            try:
                self._accept_report(msg, arrived)
            except Exception:  # one bad report must not cost the others
                self._internal()

    def _accept_report(self, msg: Report, arrived: float) -> None:
        try:
            if self._area is None:
                raise WireError("not_ready", f"telemetry from {msg.uid!r}: no environment loaded")
            if msg.uid not in self._gate:
                raise WireError("unknown_uid", f"telemetry from {msg.uid!r}: drone not registered")
            why = self._seq.check(msg.uid, msg.seq)
            if why is not None:
                raise WireError(
                    why,
                    f"telemetry from {msg.uid!r}: seq {msg.seq} is not above the last accepted "
                    f"{self._seq.last(msg.uid)}",
                )
            late = self._gate.accept(
                msg.uid, msg.t, arrived - self._t0, check_time=self._clock == "realtime"
            )
            if late is not None:
                raise WireError(*late)
        except WireError as exc:
            self._drop(exc)
            return
        self._seq.accept(msg.uid, msg.seq)
        self._admitted.reported((msg.uid,))
        self.served["telemetry"] += 1
        # The latest report per drone is what the next tick uses.
        self._pending[msg.uid] = (msg, arrived - self._t0)
        if self._clock == "realtime":
            self._schedule.report(msg.uid, arrived - self._t0)

    def _take_pending(self, lockstep: bool) -> tuple[TelemetryBatch, list[tuple[str, str]]]:
        """Ingest every pending report as one batch; (batch, refused rows)."""
        area = self._need_area()
        rows = list(self._pending.values())
        self._pending.clear()
        if not rows:
            return TelemetryBatch((), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))), []
        batch = TelemetryBatch(
            tuple(m.uid for m, _ in rows),
            # Lockstep: the bench's clock is the clock.  Real time: the service
            # stamps arrival on its own clock, so drone clocks need not agree.
            np.array([m.t if lockstep else arr for m, arr in rows], float),
            np.array([m.pos for m, _ in rows], float),
            np.array([m.vel for m, _ in rows], float),
        )
        rep = area.ingest(batch)
        for uid, why in rep.rejected:
            self._drop(WireError("refused", f"telemetry from {uid!r} refused: {why}"))
        self._events.extend(area.drain_events())
        return batch, list(rep.rejected)

    # --- lockstep clock ---------------------------------------------------------------------

    def _check_session(self, session: int) -> None:
        if session != self._session_no:
            raise WireError(
                "session",
                f"session {session} is not the current one ({self._session_no}): "
                "the environment was replaced",
            )

    def _on_ingest(self, query: Any, payload: bytes) -> None:
        self._need_area("lockstep")
        req = LockstepIngest.decode(payload)
        self._check_session(req.session)
        if self._barrier is not None:
            raise WireError("busy", "another lockstep ingest is still waiting for its telemetry")
        unknown = [u for u, _ in req.expect if u not in self._gate]
        if unknown:
            raise WireError("unknown_uid", f"lockstep_ingest.exp: not registered: {unknown[:5]}")
        self._barrier = (query, req, time.monotonic() + self.ingest_deadline_s)
        self._check_barrier()

    def _check_barrier(self) -> None:
        if self._barrier is None:
            return
        self._pull_telemetry()
        query, req, deadline = self._barrier
        missing = [(u, s) for u, s in req.expect if self._seq.last(u) < s]
        if missing and time.monotonic() < deadline:
            return
        self._barrier = None
        _, refused = self._take_pending(lockstep=True)
        expected = {u for u, _ in req.expect}
        rejected = [(u, why) for u, why in refused if u in expected]
        rejected += [(u, "telemetry did not arrive before the deadline") for u, _ in missing]
        with query:
            query.reply(
                query.key_expr,
                IngestReply(req.t, len(req.expect) - len(rejected), tuple(rejected)).encode(),
            )

    def _on_tick(self, payload: bytes) -> bytes:
        area = self._need_area("lockstep")
        req = LockstepTick.decode(payload)
        self._check_session(req.session)
        if req.t <= self._last_tick:
            raise WireError(
                "out_of_order",
                f"lockstep_tick.t {req.t:g} is not after the last {self._last_tick:g}",
            )
        if self._barrier is not None:  # a tick ends any ingest still waiting
            self._barrier = (self._barrier[0], self._barrier[1], -np.inf)
            self._check_barrier()
        commanded = self._tick(area, req.t)
        events, self._events = self._events, []
        return TickReply(req.t, tuple(commanded), events).encode()

    # --- ticks ---------------------------------------------------------------------------

    def _tick(self, area: Area, t: float) -> list[tuple[str, int]]:
        self._last_tick = t
        cmds = area.tick(t)
        self._events.extend(area.drain_events())
        self._ask_routes(area)
        self.served["ticks"] += 1
        return self._publish(cmds)

    def _publish(
        self, cmds: CommandBatch, ticks: list[float] | None = None
    ) -> list[tuple[str, int]]:
        """One message per command; ``ticks`` (per command) overrides ``cmds.tick_s``."""
        tick = [float(cmds.tick_s)] * len(cmds) if ticks is None else ticks
        out = []
        for uid in cmds.uids:
            seq = self._cmd_seq.get(uid)
            # A drone new to this node (or forgotten after a silence) starts at the wall
            # clock in ms: above any seq it had before (far below 1000 commands a second).
            seq = (max(self._cmd_seq_base, int(time.time() * 1000)) if seq is None else seq) + 1
            self._cmd_seq[uid] = seq
            out.append((uid, seq))
        put_commands(
            self.session, self._cmd_keys, cmds, [s for _, s in out], tick, self.node_id,
            self.term, self._epoch_ms,
        )  # fmt: skip
        self.served["commands"] += len(out)
        return out

    def _realtime_tick(self) -> None:
        """Command the drones due one, from what has arrived; announce each whole second."""
        area = self._need_area("realtime")
        now = self._now()
        # Started late: the worker was busy, or the machine did not run it (load too).
        late_s = min(max(now - self._next_rt_tick, 0.0), self.rt_batch_s)
        # The next batch one period on; batches missed while busy are not made up.
        self._next_rt_tick = max(self._next_rt_tick + self.rt_batch_s, now)
        t0 = time.perf_counter()
        c0 = time.thread_time()
        self._pull_telemetry()  # what arrived since the worker last looked
        self._take_pending(lockstep=False)
        due = self._schedule.take_due()
        cmds = area.tick(now, uids=tuple(due), hold=self._held) if due else CommandBatch.empty(now)
        t1 = time.perf_counter()
        self._events.extend(area.drain_events())
        self._ask_routes(area)
        if len(cmds):
            self._publish(cmds, [float(due[u] * TICK_S) for u in cmds.uids])
        t2 = time.perf_counter()
        self.served["rt_batches"] += 1
        # The worker's own CPU time: on a shared machine wall time also counts waiting.
        self.served["batch_cpu_us"] += int((time.thread_time() - c0) * 1e6)
        # Cumulative microseconds: a poller takes differences over its own period.
        self.served["area_us"] += int((t1 - t0) * 1e6)
        self.served["batch_us"] += int((t2 - t0) * 1e6)
        self._rt_max_us = max(self._rt_max_us, int((t2 - t0) * 1e6))
        self._load.note(t2 - t0 + late_s, len(cmds), self._gate.take_delays())
        if self._load.update(now, self._admitted.waiting):
            self._shed_load()
        if now >= self._next_expiry_s:
            self._next_expiry_s = now + TICK_S
            self._expire(now)
        whole = float(np.floor(now / TICK_S) * TICK_S)
        if whole > self._last_tick:
            self._last_tick = whole
            self.served["ticks"] += 1
            self._rt_max_us_prev, self._rt_max_us = self._rt_max_us, 0
            self._clock_pub.put(ClockTick(whole, self.node_id, self.term).encode())
        for ev in self._events:  # nobody collects events in real time: log them
            log.info("event: %s", ev)
        self._events.clear()

    def _shed_load(self) -> None:
        """Once a second: hold the newest drones while the governor says so."""
        before = len(self._held)
        self._held = self._admitted.newest_share(self._load.hold_fraction)
        self.served["load_pct"] = round(100 * self._load.share)
        self.served["delay_ms"] = round(1000 * self._load.delay_s)
        self.served["held"] = len(self._held)
        if len(self._held) != before:
            log.warning(
                "service node %s: real-time work at %.0f %% of the worker: %d of %d drones "
                "held (the newest), new drones %s",
                self.node_id, 100 * self._load.share, len(self._held), len(self._admitted),
                "refused" if self._load.refusal() else "admitted",
            )  # fmt: skip

    def _expire(self, now: float) -> None:
        """Real time: forget the drones silent too long, and free all their state."""
        gone = self._gate.expire(now)
        if not gone:
            return
        for uid in gone:
            self._forget(uid)
        if self._area is not None:
            self._area.forget(gone)  # lost by now (the guard's expiry is no shorter)
        self.served["expired"] += len(gone)
        log.warning(
            "service node %s: %d drone(s) silent for %g s forgotten (register again to fly): %s",
            self.node_id, len(gone), self._gate.guard.expiry_s,
            ", ".join(repr(u) for u in gone[:5]) + (", ..." if len(gone) > 5 else ""),
        )  # fmt: skip

    def _forget(self, uid: str) -> None:
        self._seq.reset(uid)
        self._pending.pop(uid, None)
        self._schedule.forget(uid)
        self._cmd_keys.pop(uid, None)
        self._admitted.forget(uid)
        self._cmd_seq_base = max(self._cmd_seq_base, self._cmd_seq.pop(uid, 0))

    def state_sizes(self) -> dict[str, int]:
        """Sizes of every per-drone structure (bounded: the fuzzers check it)."""
        sizes = self._gate.sizes()
        sizes.update(
            seq=len(self._seq), pending=len(self._pending), **self._schedule.sizes(),
            cmd_keys=len(self._cmd_keys), cmd_seq=len(self._cmd_seq),
            admitted=len(self._admitted), waiting=self._admitted.waiting,
            inbox=self._inbox.qsize(), area_rows=len(self._area) if self._area is not None else 0,
        )  # fmt: skip
        return sizes

    # --- status ------------------------------------------------------------------------------

    def _status(self) -> StatusReply:
        self.drops.update(self._gate.take_drops())
        tracked = tuple(self._gate.tracked())
        drones: dict[str, int] = {}
        if self._area is not None and tracked:
            # One array pass: a status query must not stall the real-time worker.
            drones = self._area.status_counts(tracked)
        t = self._now() if self._clock == "realtime" else float(max(self._last_tick, 0.0))
        self.served["status"] += 1
        if self._clock == "realtime":
            # The worst real-time batch (ingest, tick and publish) of the last whole second.
            self.served["batch_max_us"] = self._rt_max_us_prev
        return StatusReply(
            self.node_id,
            self.term,
            self._clock,
            self._env_name,
            self._session_no,
            t,
            dict(drones),
            dict(self.drops),
            dict(self.errors),
            dict(self.served),
        )
