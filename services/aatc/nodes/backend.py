"""An area backend: one member (active or backup) of an area pair in the cluster.

``aatc backend --config deploy/cluster.local.json5 --area NAME --role active|backup``

Both members of a pair receive every input and keep the same ``Area``
model; only the **active** one commands.  In real time both subscribe to the
area's cells (``keys.telemetry_in_cell``, one ring per prefix of
``cell_cover``), so the routers deliver every report from inside the area to
both and to nobody else; every ``RT_BATCH_S`` a member admits the waiting
reports from their keys, decodes and checks them (``aatc.nodes.reports``:
uid and cell against the key), ingests them, and the active commands their
drones on their own command keys and puts the rows of its drones near a
border to the neighbours whose halo they are in (``aatc/area/<B>/halo``).  In
lockstep the frontends query both members with the bench's rows and ticks,
and the active publishes each tick's command batch for them to fan out.
Roles live in the members' liveliness tokens
``aatc/alive/area/<area>/<node>/<role>/<term>``:

* a backup that finds no active token (the active died: a SIGKILLed
  process's token goes in milliseconds, a frozen one's after its 500 ms
  lease) promotes itself with ``term`` = highest term seen + 1;
* an active that sees another active with a higher term (it was frozen and
  has been replaced) demotes itself to backup and catches up;
* a member that starts while an active exists starts as backup and takes a
  snapshot of the active's state (``snapshot`` query) before serving.

Every command carries the term, and the frontends drop batches of a term
lower than the highest they know for the area, so a resumed old active
cannot override the new one; in real time an active whose batches stopped
for ``FROZEN_GAP_S`` asks the routers for the pair's tokens before it
commands again.

Like the service node, Zenoh callbacks only queue (telemetry waits in rings
Zenoh fills without Python); one worker thread owns the ``Area``.  Halo rows
(drones of neighbouring areas near the border) are ingested as obstacles;
after each tick the active sends hand-over records (route and progress) of
its drones to the areas whose halo they are in, so the neighbour can take a
drone over the tick it crosses.

In a region scenario (``settings.region``) a registration whose waypoints leave the
planning box is asked of the planner replicas (``aatc.nodes.routes``, on the fetcher's
threads, never in a tick): the drone holds with ``route_pending`` until its route comes.
Both members ask (each keeps its own model; the replicas answer alike), and the route goes
with the drone to the next area in its hand-over records, as any route does.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from typing import Any

import numpy as np
import zenoh

from aatc.constants import TICK_S
from aatc.geo.areas import AssignmentTable
from aatc.nodes.airspace import take_zone
from aatc.nodes.commands import put_commands
from aatc.nodes.environment import build_environment
from aatc.nodes.gate import TelemetryGate
from aatc.nodes.live_manned import take_live_manned
from aatc.nodes.reports import decode_reports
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
from aatc.service.admission import Admissions, LoadGovernor
from aatc.service.airspace import AreaAirspace
from aatc.service.area import Area
from aatc.service.handover import HandoverBook
from aatc.service.live_manned import LiveManned
from aatc.service.schedule import RealtimeSchedule
from aatc.service.types import CommandBatch, Registration, TelemetryBatch
from aatc.wire import keys
from aatc.wire.cluster import (
    AreaEnv,
    AreaLoad,
    AreaRows,
    AreaTick,
    CommandBatchMsg,
    HandoverMsg,
    MemberReply,
    SnapshotReply,
)
from aatc.wire.guard import DroneGuard
from aatc.wire.live_manned import LIVE_MANNED
from aatc.wire.messages import (
    AirspaceReply,
    AirspaceRequest,
    EnvReply,
    EnvRequest,
    IngestReply,
    RegisterReply,
    RegisterRequest,
    TickReply,
    WireError,
)
from aatc.wire.ring import declare_ring, take_waiting
from aatc.wire.seq import SeqFilter

__all__ = ["AreaMember", "command_seq"]

log = logging.getLogger("aatc.nodes.backend")

#: How long a starting member looks for an active one before it serves alone.
DISCOVER_S = 1.0
SNAPSHOT_TIMEOUT_S = 2.0
#: Real time: how often a backup runs a whole tick to keep its model's progress.
BACKUP_TICK_S = 1.0
#: A member without an environment asks the active for one at most this often.
CATCH_UP_RETRY_S = 1.0
#: A demoted member whose snapshot query went unanswered asks again this often.
STALE_RETRY_S = 4.0
#: A session epoch (the frontend's wall clock in ms when the environment was posted) this
#: far ahead of this member's clock is refused: accepted, it would make every later,
#: genuine session look older, and the member would refuse them all as stale.
MAX_EPOCH_AHEAD_MS = 10 * 60 * 1000
#: The queries a member serves on ``aatc/area/<area>/<kind>`` (``keys.AREA_KINDS``).
MEMBER_QUERIES = ("env", "register", "ingest", "tick", "takeover", "snapshot", "airspace")
#: Real time: how often a member takes the telemetry of its cells and commands its drones.
RT_BATCH_S = 0.1
#: Real time: how often the active sends hand-over records of its border drones.
HANDOVER_EVERY_S = 0.5
#: Real-time telemetry waiting for the worker, per cell ring (the oldest go first).
RING_CAPACITY = 50_000
#: A worker whose batches stopped for this long may have been frozen and replaced: it
#: asks the routers for the pair's tokens before it commands anyone again.
FROZEN_GAP_S = 0.4
#: Real time: worker time a member may spend planning registrations per batch period.
#: A burst of registrations (2,000 drones joining at once) would otherwise take every
#: core from the real-time batches, and every flying drone's command would come late.
REGISTER_BUDGET_S = 0.025


def cell_cover(table: AssignmentTable, area: str) -> list[str]:
    """The fewest geohash prefixes whose cells are exactly ``area``'s cells of ``table``:
    what its members subscribe to (``keys.telemetry_in_cell``), one ring each."""
    cover = {c for c, a in table.cells.items() if a == area}
    for length in range(table.precision, 1, -1):
        level = Counter(c[:-1] for c in cover if len(c) == length)
        full = {parent for parent, n in level.items() if n == 32}
        cover = {c for c in cover if len(c) != length or c[:-1] not in full} | full
    return sorted(cover)


def command_seq(t: float) -> int:
    """The seq of every command of tick ``t``: both members, and every area, agree."""
    return round(t / TICK_S) + 1


class AreaMember(NodeWorker):
    """Serve area ``area`` in role ``role`` on ``session`` until ``close``."""

    def __init__(
        self,
        session: zenoh.Session,
        table: AssignmentTable,
        area: str,
        role: str,
        node_id: str,
        start_worker: bool = True,
        route_timeout_s: float = ATTEMPT_TIMEOUT_S,
        route_attempts: int = ROUTE_ATTEMPTS,
        airspace: AreaAirspace | None = None,
        guard: DroneGuard | None = None,
        governor: LoadGovernor | None = None,
    ) -> None:
        """``start_worker`` False: no worker thread; the caller drives ``_handle`` itself
        (the in-process fuzzers do).  ``route_timeout_s``, ``route_attempts``: asking the
        planner replicas for a long route (``aatc.nodes.routes``).  ``airspace``: this
        area's share of a region's airspace (``aatc.service.airspace``): the area then
        plans by it, in its own frame over its own box, whatever zones a posted scenario
        has, and every route that leaves the box is asked of the planner replicas.
        ``guard``: the admission rules for the telemetry of this area's cells (real time).
        ``governor``: measures the real-time load and decides what to shed
        (``aatc.service.admission``; a test may script it), else a new one."""
        if area not in table.areas:
            raise ValueError(
                f"area {area!r} is not in the assignment table (areas: {', '.join(table.areas)})"
            )
        if role not in keys.ROLES:
            raise ValueError(f"role must be active or backup, got {role!r}")
        if table.precision > keys.TELEMETRY_CELL_PRECISION:
            raise ValueError(
                f"the assignment table's precision {table.precision} is finer than the "
                f"telemetry keys' cells ({keys.TELEMETRY_CELL_PRECISION})"
            )
        self.session = session
        self.table = table
        self.area = area
        self.node_id = node_id
        self.role = role
        self.term = 1 if role == "active" else 0
        super().__init__(f"area {area}", log)
        # Worker-owned state.
        self._area_core: Area | None = None
        self._env_req: EnvRequest | None = None
        self._epoch = 0
        self._clock = "lockstep"
        self._next_handover = 0.0
        self._next_catch_up = 0.0
        #: A demoted member whose snapshot query went unanswered: its model is the one it
        #: had as active, which may lack what the new active took in since.
        self._stale = False
        self._seq = SeqFilter()
        self._last_tick = -np.inf
        self._last_batch: tuple[float, CommandBatch] | None = None
        #: The route records this area owes its neighbours (``aatc.service.handover``).
        self._handovers = HandoverBook()
        #: Real time: which drones are due a command, for which whole-second tick.
        self._schedule = RealtimeSchedule()
        self._events: list[dict[str, Any]] = []
        # Other members, from their liveliness tokens: key -> (node, role, term).
        self._members: dict[str, tuple[str, str, int]] = {}
        self._members_lock = threading.Lock()
        #: The highest term any member of the pair has announced: a promotion goes above it.
        self._highest_term = self.term
        #: Long routes from the planner replicas: started with the first region scenario.
        self._routes: RouteFetcher | None = None
        self._route_timeout_s = route_timeout_s
        self._route_attempts = route_attempts
        self.airspace = airspace
        #: Real time: the reports of this area's cells come straight from the routers
        #: (``keys.telemetry_in_cell``), admitted from their keys by this gate.
        self._gate = TelemetryGate(
            guard if guard is not None else DroneGuard(), f"area {area} member {node_id}",
            new=True, delays=True,
        )  # fmt: skip
        self._cells = cell_cover(table, area)
        self._rings: list[Any] = []
        self._next_rt = 0.0
        self._last_rt = time.monotonic()
        self._next_expiry = 0.0
        self._cmd_keys: dict[str, zenoh.KeyExpr] = {}
        self._halo_pubs: dict[str, zenoh.Publisher] = {}
        #: Real time: registrations waiting for the worker's planning budget, oldest first.
        self._registrations: deque[tuple[Any, ...]] = deque()
        self._register_spent_s = 0.0
        #: Load shedding (real time, the active): the measured share of the worker's time
        #: the batches take; each drone's admission number here (registered or handed
        #: over: the newest are held first), and the drones held for overload.
        self._load = governor if governor is not None else LoadGovernor()
        self._admitted = Admissions(self._load)
        self._held: tuple[str, ...] = ()

        put = self._inbox.put
        self._live_sub = session.liveliness().declare_subscriber(
            keys.alive_area_all(area), self._on_alive, history=True
        )
        self._join()
        self._token = session.liveliness().declare_token(self._token_key())
        block = zenoh.CongestionControl.BLOCK
        self._cmd_pub = session.declare_publisher(
            keys.area_key(area, "cmd"), congestion_control=block
        )
        self._handover_pubs: dict[str, zenoh.Publisher] = {}
        self._load_pub = session.declare_publisher(keys.area_key(area, "load"))
        self._entities = [
            self._load_pub,
            session.declare_subscriber(
                keys.area_key(area, "handover"), lambda s: put(("handover", s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.area_key(area, "halo"), lambda s: put(("halo", s.payload.to_bytes()))
            ),
            # Live manned traffic (aatc adsb-feed), every member: both keep the same picture.
            session.declare_subscriber(LIVE_MANNED, lambda s: put(("live", s.payload.to_bytes()))),
            *(
                session.declare_queryable(
                    keys.area_key(area, kind), lambda q, k=kind: put(("q", k, q)), complete=False
                )
                for kind in MEMBER_QUERIES
            ),
        ]
        self._thread = threading.Thread(target=self._run, name=f"aatc-{node_id}", daemon=True)
        if start_worker:
            self._thread.start()
        log.info("area %s: member %s serving as %s, term %d", area, node_id, self.role, self.term)

    def close(self) -> None:
        self._stop.set()
        self._inbox.put(None)
        if self._thread.is_alive():
            self._thread.join(5.0)
        for ent in [*self._entities, *self._rings]:
            ent.undeclare()
        self._rings = []
        self._token.undeclare()
        self._live_sub.undeclare()
        if self._routes is not None:
            self._routes.close()

    # --- membership ------------------------------------------------------------------

    def _token_key(self) -> str:
        return keys.alive_area(self.area, self.node_id, self.role, self.term)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        # On a Zenoh thread: update the view and wake the worker; nothing else.
        key = str(sample.key_expr)
        parsed = keys.parse_alive_area(key)
        if parsed is None or parsed[1] == self.node_id:
            return
        with self._members_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._members[key] = (parsed[1], parsed[2], parsed[3])
                self._highest_term = max(self._highest_term, parsed[3])
            else:
                self._members.pop(key, None)
        self._inbox.put(("members",))

    def _others(self) -> list[tuple[str, str, int]]:
        with self._members_lock:
            return list(self._members.values())

    def _active_other(self) -> tuple[str, str, int] | None:
        actives = [m for m in self._others() if m[1] == "active"]
        return max(actives, key=lambda m: m[2]) if actives else None

    def _set_role(self, role: str, term: int) -> None:
        if (role, term) == (self.role, self.term):
            return
        self.role, self.term = role, term
        old = self._token
        self._token = self.session.liveliness().declare_token(self._token_key())
        old.undeclare()
        log.warning("area %s: member %s is now %s, term %d", self.area, self.node_id, role, term)

    def _join(self) -> None:
        """Start as backup behind an existing active, with its state."""
        deadline = time.monotonic() + DISCOVER_S
        while time.monotonic() < deadline and self._active_other() is None:
            time.sleep(0.05)
        other = self._active_other()
        if other is None:
            if self.role == "backup":
                log.info(
                    "area %s: no active member found; %s waits as backup", self.area, self.node_id
                )
            return
        self.role, self.term = "backup", other[2]
        self._catch_up()

    def _catch_up(self) -> bool:
        """Take the active's whole state (a restarted or demoted member); False if no
        snapshot came (it is asked for again: ``_check_roles``)."""
        self._next_catch_up = time.monotonic() + CATCH_UP_RETRY_S
        try:
            replies = self.session.get(
                keys.area_key(self.area, "snapshot"),
                payload=b"",
                target=zenoh.QueryTarget.ALL,
                # Every reply as it comes: this member's own queryable cannot
                # answer while it waits here, so never wait for all of them.
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=SNAPSHOT_TIMEOUT_S,
            )
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    snap = SnapshotReply.decode(reply.ok.payload.to_bytes())
                except WireError as exc:
                    log.warning("area %s: bad snapshot reply: %s", self.area, exc)
                    continue
                if snap.node == self.node_id:
                    continue
                self._load_env(snap.env, snap.epoch)
                assert self._area_core is not None
                self._area_core.import_state(snap.state)
                for uid in snap.state["uids"]:  # in the rows' order, oldest rows first
                    self._admitted.admit(str(uid), waiting=False)
                self._ask_routes(self._area_core)
                self._last_tick = snap.last_tick
                self.term = max(self.term, snap.term)
                log.info(
                    "area %s: %s caught up from %s (%d drones, tick %g)",
                    self.area, self.node_id, snap.node, len(snap.state["uids"]), snap.last_tick,
                )  # fmt: skip
                self._stale = False
                return True
        except Exception:
            log.exception("area %s: catching up failed", self.area)
        self._stale = self._area_core is not None
        # A stale member still serves as backup meanwhile: a query that times out
        # holds its worker, so it is not asked again at once.
        wait_s = STALE_RETRY_S if self._stale else CATCH_UP_RETRY_S
        self._next_catch_up = time.monotonic() + wait_s
        # Without a model it is the usual wait for an active that has no environment
        # yet (nothing lost); with one, this member may lack the active's latest drones.
        log.log(
            logging.WARNING if self._stale else logging.DEBUG,
            "area %s: %s got no snapshot from an active member; it asks again in %g s",
            self.area, self.node_id, wait_s,
        )  # fmt: skip
        return False

    def _check_roles(self) -> None:
        """Promote a backup without an active; demote an active that was replaced."""
        other = self._active_other()
        with self._members_lock:
            highest = max(self._highest_term, self.term)
        # Without an environment this member can serve nothing: it never takes over,
        # and, like a stale backup, it catches up once an active member can give it one.
        behind = self._area_core is None or (self._stale and self.role == "backup")
        if behind and other is not None and time.monotonic() >= self._next_catch_up:
            self._catch_up()
        if self._area_core is None:
            return
        if self.role == "backup" and other is None:
            self._stale = False  # the only member left: its model is all there is
            self._set_role("active", highest + 1)
            with self._members_lock:
                self._highest_term = self.term
        elif (
            self.role == "active"
            and other is not None
            and (other[2], other[0])
            > (
                self.term,
                self.node_id,
            )
        ):
            # Replaced while frozen or cut off (equal terms: the node name decides,
            # so that two actives can never both stay).
            self._set_role("backup", other[2])
            self._catch_up()

    # --- the worker -------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            wait = 0.5
            if self._rings:
                wait = min(wait, max(self._next_rt - time.monotonic(), 0.0))
            planning = self._registrations and self._register_spent_s < REGISTER_BUDGET_S
            try:
                item = self._inbox.get(timeout=0.0 if planning else wait)
            except queue.Empty:
                item = None
            if item is None and self._stop.is_set():
                return
            try:
                if item is not None:
                    self._handle(item)
                elif planning:
                    t0 = time.monotonic()
                    self._handle(self._registrations.popleft(), waited=True)
                    self._register_spent_s += time.monotonic() - t0
                if self._rings and time.monotonic() >= self._next_rt:
                    # Started late: busy, or the machine did not run it (load too).
                    late_s = min(time.monotonic() - self._next_rt, RT_BATCH_S)
                    self._next_rt = max(self._next_rt + RT_BATCH_S, time.monotonic())
                    self._register_spent_s = 0.0
                    t0 = time.perf_counter()
                    commanded = self._realtime_batch()
                    delays = self._gate.take_delays()
                    self._load.note(time.perf_counter() - t0 + late_s, commanded, delays)
                    if self._load.update(time.monotonic(), self._admitted.waiting):
                        self._shed_load()
            except Exception:  # never let one bad moment stop the member
                self._internal()

    def _handle(self, item: tuple[Any, ...], waited: bool = False) -> None:
        """One inbox item.  In real time with a worker, a registration waits for the
        planning budget (``REGISTER_BUDGET_S``); ``waited``: it has."""
        if (
            not waited and item[0] == "q" and item[1] == "register" and self._rings
            and self._thread.is_alive()
        ):  # fmt: skip
            self._registrations.append(item)
            return
        if self._stale and time.monotonic() >= self._next_catch_up:
            self._check_roles()  # a demoted member not caught up yet: ask again
        if item[0] == "members":
            self._check_roles()
            return
        if item[0] == "handover":
            self._on_handover(item[1])
            return
        if item[0] == "halo":
            self._on_halo(item[1])
            return
        if item[0] == "live":
            self._on_live_manned(item[1])
            return
        if item[0] == "route":
            self._on_route_news(item[1])
            return
        _, kind, query = item
        if kind == "snapshot":
            if self.role != "active" or self._area_core is None or self._env_req is None:
                with query:
                    return  # only the active answers; the querier takes its reply
            self._answer(query, kind, lambda _p: self._snapshot().encode())
            return
        self._answer(query, kind, lambda p: self._member_reply(kind, p))

    def _member_reply(self, kind: str, payload: bytes) -> bytes:
        """This member's answer to an area query, saying who answers and in which role."""
        body, published = self._member_answer(kind, payload)
        return MemberReply(self.area, self.node_id, self.role, self.term, body, published).encode()

    def _member_answer(self, kind: str, payload: bytes) -> tuple[bytes, bool]:
        if kind == "env":
            return self._on_env(payload), False
        if kind == "register":
            return self._on_register(payload), False
        if kind == "ingest":
            return self._on_ingest(payload), False
        if kind == "tick":
            return self._on_tick(payload)
        if kind == "airspace":
            return self._on_airspace(payload), False
        return self._on_takeover(payload)

    def _need(self, epoch: int | None = None) -> Area:
        if self._area_core is None:
            self._check_roles()  # a member that started late: catch up now
        if self._area_core is None:
            raise WireError("not_ready", f"area {self.area}: no environment loaded")
        if epoch is not None and epoch != self._epoch:
            raise WireError(
                "session", f"area {self.area}: session {epoch} is not the current {self._epoch}"
            )
        return self._area_core

    # --- environment and registration ---------------------------------------------------

    def _on_env(self, payload: bytes) -> bytes:
        msg = AreaEnv.decode(payload)
        # An environment load of an older session can still arrive (a client that retried
        # its request, a frontend that was slow to forward it): loading it would reset the
        # area under the session that replaced it, so it is refused.
        if self._area_core is not None and msg.epoch < self._epoch:
            raise WireError(
                "stale_session",
                f"area {self.area}: session {msg.epoch} is older than the current {self._epoch}",
            )
        ahead_ms = msg.epoch - time.time() * 1000
        if ahead_ms > MAX_EPOCH_AHEAD_MS:
            raise WireError(
                "invalid",
                f"area {self.area}: session {msg.epoch} is {ahead_ms / 60000:.0f} min ahead "
                "of this member's clock (check the frontends' clocks)",
            )
        self._load_env(msg.env, msg.epoch)
        self.served["environments"] += 1
        return EnvReply(msg.epoch, self._env_name, msg.env.clock, self.node_id, self.term).encode()

    def _load_env(self, req: EnvRequest, epoch: int) -> None:
        # A region's member plans by its share of the region's airspace, not the
        # scenario's: the scenario's zones must be some of it, and the grid is this area's.
        loaded = build_environment(req, self.airspace)
        scenario, env, region = loaded.scenario, loaded.env, loaded.remote_routes
        self._area_core = Area(env, constants=loaded.constants, remote_routes=region)
        self._routes = fetcher_for(
            self._routes, region, self.session, self._inbox.put, self.node_id,
            self._route_attempts, self._route_timeout_s,
        )  # fmt: skip
        if req.clock == "realtime":  # the session's t = 0 is its epoch on the wall clock
            self._area_core.live_manned = LiveManned(env.frame)
            self._area_core.live_epoch_s = epoch / 1000.0
        self._env_req = req
        self._clock = req.clock
        self._subscribe_cells(req.clock == "realtime")
        self._gate.clear()
        self._cmd_keys.clear()
        self._load.reset()
        self._admitted.clear()
        self._held = ()
        self._next_handover = 0.0
        self._env_name = scenario.name
        self._epoch = epoch
        self._seq.clear()
        self._last_tick = -np.inf
        self._last_batch = None
        self._handovers.clear()
        self._schedule.clear()
        self._events.clear()

    def _on_live_manned(self, payload: bytes) -> None:
        """Live manned positions: kept by the area (real-time clock) as obstacles."""
        bad = take_live_manned(self._area_core, payload, self.drops, self.served)
        if bad is not None:
            log.warning("area %s: live manned message dropped: %s", self.area, bad.message)

    def _on_register(self, payload: bytes) -> bytes:
        area = self._need()
        req = RegisterRequest.decode(payload)
        res = area.register(
            Registration(req.uid, req.waypoints, time_s=req.t, drone_class=req.drone_class)
        )
        events = area.drain_events()
        if not res.accepted:
            raise WireError("refused", res.message)
        self._ask_routes(area)
        self._seq.reset(req.uid)
        self._admitted.admit(req.uid)
        self.served["registrations"] += 1
        return RegisterReply(
            req.uid, True, res.status, res.message, res.route, res.route_length_m, events
        ).encode()

    # --- live geofences ---------------------------------------------------------------

    def _on_airspace(self, payload: bytes) -> bytes:
        """A frontend's live zone (``aatc/area/<area>/airspace``): add, change or remove it
        in this member's ``Area``, as the dev node does; a bad one changes nothing.  Both
        members of the pair get it, so both models (and the snapshot a restarted member
        takes: ``Area.export_state`` holds the zones) keep it."""
        req = AirspaceRequest.decode(payload)
        area = self._need(req.session)
        take_zone(area, req, f"area {self.area}: ")
        self._events.extend(area.drain_events())
        self.served["zones_added" if req.op == "add" else "zones_removed"] += 1
        log.info("area %s: member %s: live zone %r: %s", self.area, self.node_id, req.zone_id,
                 req.op)  # fmt: skip
        return AirspaceReply(
            req.op, req.zone_id, tuple(area.zones), tuple(area.zones_in_force()),
            float(max(self._last_tick, 0.0)),
        ).encode()  # fmt: skip

    # --- long routes from the planner replicas -----------------------------------------

    def _ask_routes(self, area: Area) -> None:
        """Hand the core's route asks to the fetcher (its threads query the replicas)."""
        submit_route_asks(self._routes, area, self._epoch, self.served)

    def _on_route_news(self, news: RouteNews) -> None:
        """An attempt's progress or a route's outcome, for the core (the worker's own)."""
        if self._area_core is None:
            return
        now = float(max(self._last_tick, 0.0))
        if apply_route_news(self._area_core, news, self._epoch, now, self.served):
            self._events.extend(self._area_core.drain_events())

    # --- telemetry -----------------------------------------------------------------------

    def _on_ingest(self, payload: bytes) -> bytes:
        msg = AreaRows.decode(payload)
        area = self._need(msg.epoch)
        return self._ingest_rows(area, msg).encode()

    # --- real time: telemetry straight from the routers ----------------------------------

    def _subscribe_cells(self, on: bool) -> None:
        """Real time: one ring per prefix of this area's cells (``cell_cover``); the
        routers deliver each report to the members of the area its key's cell is in, and
        to nobody else.  Lockstep: none (the frontends relay the bench's ticks)."""
        if on and not self._rings:
            self._rings = [
                declare_ring(self.session, keys.telemetry_in_cell(c), RING_CAPACITY)
                for c in self._cells
            ]
            self._next_rt = time.monotonic()
            self._last_rt = time.monotonic()
        elif not on and self._rings:
            for ring in self._rings:
                ring.undeclare()
            self._rings = []

    def _service_time(self) -> float:
        """Real time: seconds since the cluster session began (wall clock, shared)."""
        return time.time() - self._epoch / 1000.0

    def _take_cells(self, now_s: float) -> AreaRows | None:
        """The reports waiting in the cells' rings, admitted from their keys (rate limits
        before decoding), the newest of each drone decoded and checked against its key
        (``aatc.nodes.reports``): one batch of owned rows stamped ``now_s``."""
        admit = self._gate.admit
        newest: dict[str, tuple[str, str, bytes]] = {}
        taken = 0
        for ring in self._rings:
            for smp in take_waiting(ring, RING_CAPACITY):
                taken += 1
                parsed = keys.parse_telemetry_key(str(smp.key_expr))
                uid = admit(None if parsed is None else parsed[0], now_s, limit=True)
                if uid is not None and parsed is not None:
                    newest[uid] = (uid, parsed[1], smp.payload.to_bytes())
        self.served["superseded"] += taken - len(newest)
        if not newest:
            return None
        msgs, bad = decode_reports(list(newest.values()))
        for exc in bad:
            self._drop(exc)
        kept = []
        for m in msgs:
            why = self._gate.accept(m.uid, m.t, now_s, check_time=True)
            if why is None:
                kept.append(m)
            else:
                self._drop(WireError(*why))
        if not kept:
            return None
        self.served["telemetry"] += len(kept)
        pos = np.array([m.pos for m in kept], float)
        halo = self.table.halo_areas(pos[:, 0], pos[:, 1])
        n = len(kept)
        return AreaRows(
            self._epoch, now_s, tuple(m.uid for m in kept),
            np.array([m.seq for m in kept], np.int64), np.full(n, now_s), pos,
            np.array([m.vel for m in kept], float), np.ones(n, bool),
            tuple(tuple(sorted(h)) for h in halo),
        )  # fmt: skip

    def _realtime_batch(self) -> int:
        """Real time, every ``RT_BATCH_S``: take this area's reports, command their drones
        (active), send the border drones' rows to the neighbours whose halo they are in;
        returns how many drones it commanded (a backup: how many reports it took)."""
        area = self._area_core
        gap = time.monotonic() - self._last_rt
        self._last_rt = time.monotonic()
        if area is None or self._clock != "realtime" or not self._epoch:
            return 0
        now = self._service_time()
        if now >= self._next_expiry:
            self._next_expiry = now + 1.0
            for uid in self._gate.expire(now):
                self._cmd_keys.pop(uid, None)
                self._admitted.forget(uid)
                self._schedule.forget(uid)
        msg = self._take_cells(now)
        if self.role == "active" and gap > FROZEN_GAP_S:
            # Frozen (or starved) for longer than the pair's lease: a backup may have taken
            # over meanwhile.  Ask the routers for the tokens now rather than command
            # with a term that may be stale until the liveliness news arrives.
            self._refresh_members()
            self._check_roles()
        if msg is None:
            if self.role != "active" and now >= self._last_tick + BACKUP_TICK_S:
                self._backup_tick(area, now)
            return 0
        rep = self._ingest_rows(area, msg)
        self.served["rt_batches"] += 1
        # Both members label the reports alike (the same arrivals, the same rule), so a
        # backup that takes over goes on with the same ticks and command seqs.
        refused = {u for u, _ in rep.rejected}
        for uid in msg.uids:
            if uid not in refused:
                self._schedule.report(uid, now)
        due = self._schedule.take_due()
        if self.role != "active":
            if now >= self._last_tick + BACKUP_TICK_S:
                self._backup_tick(area, now)
            return len(msg.uids)
        self._send_halo_rows(msg)
        now = max(now, self._last_tick)
        self._last_tick = now
        cmds = area.tick(now, uids=tuple(due), hold=self._held) if due else CommandBatch.empty(now)
        self._events.extend(area.drain_events())
        self._ask_routes(area)
        if len(cmds):
            self._publish_direct(cmds, [float(due[u] * TICK_S) for u in cmds.uids])
        # Records every half second are enough at 5 m/s against a 400 m halo.
        if time.monotonic() >= self._next_handover:
            self._next_handover = time.monotonic() + HANDOVER_EVERY_S
            self._send_handovers(area)
        for ev in self._events:  # nobody collects events in real time: log them
            log.info("area %s event: %s", self.area, ev)
        self._events.clear()
        return len(cmds)

    def _shed_load(self) -> None:
        """Once a second: hold the newest drones while the governor says so (the active),
        and tell the frontends whether this area takes new drones."""
        before = len(self._held)
        frac = self._load.hold_fraction if self.role == "active" else 0.0
        self._held = self._admitted.newest_share(frac)
        self.served["load_pct"] = round(100 * self._load.share)
        self.served["delay_ms"] = round(1000 * self._load.delay_s)
        self.served["held"] = len(self._held)
        if self.role != "active" or self._clock != "realtime":
            return
        refusal = self._load.refusal()
        self._load_pub.put(
            AreaLoad(
                self.area, self.node_id, self.term, round(self._load.share, 4), len(self._held),
                -1 if self._load.room is None else max(self._load.room, 0),
                None if refusal is None else refusal[0], 0.0 if refusal is None else refusal[1],
            ).encode()
        )  # fmt: skip
        if len(self._held) != before:
            log.warning(
                "area %s: real-time work at %.0f %% of the worker: %d of %d drones held "
                "(the newest), new drones %s",
                self.area, 100 * self._load.share, len(self._held), len(self._admitted),
                "refused" if refusal else "admitted",
            )  # fmt: skip

    def _backup_tick(self, area: Area, now: float) -> None:
        """A backup only keeps its model: it ingests every batch, and advances waypoints
        and rogue state with one whole tick a second instead of computing commands
        nobody will receive (half of a pair's CPU)."""
        self._last_tick = now
        area.tick(now)
        area.drain_events()
        self._ask_routes(area)

    def _send_halo_rows(self, msg: AreaRows) -> None:
        """The rows of this batch's drones within a neighbour's halo, to that neighbour's
        pair (``aatc/area/<B>/halo``): one message per neighbour, as arrays."""
        per: dict[str, list[int]] = {}
        for i, halo in enumerate(msg.halo):
            for other in halo:
                per.setdefault(other, []).append(i)
        for other, rows in per.items():
            idx = np.array(rows)
            out = AreaRows(
                msg.epoch, msg.t, tuple(msg.uids[i] for i in rows), msg.seq[idx],
                msg.time_s[idx], msg.pos[idx], msg.vel[idx], np.zeros(len(rows), bool),
                tuple(() for _ in rows),
            )  # fmt: skip
            pub = self._halo_pubs.get(other)
            if pub is None:
                pub = self._halo_pubs[other] = self.session.declare_publisher(
                    keys.area_key(other, "halo"), congestion_control=zenoh.CongestionControl.BLOCK
                )
            pub.put(out.encode())
            self.served["halo_rows_out"] += len(rows)

    def _on_halo(self, payload: bytes) -> None:
        """Real time: a neighbour's border drones, ingested as this area's halo."""
        try:
            msg = AreaRows.decode(payload)
            area = self._need(msg.epoch)
            if self._clock != "realtime":
                raise WireError("wrong_clock", f"area {self.area}: halo rows outside real time")
        except WireError as exc:
            self.drops[exc.code] += 1
            log.warning("area %s: halo rows dropped: %s", self.area, exc.message)
            return
        if msg.owned.any():
            self.drops["owned_halo_rows"] += 1
            msg = AreaRows(msg.epoch, msg.t, msg.uids, msg.seq, msg.time_s, msg.pos, msg.vel,
                           np.zeros(len(msg.uids), bool), msg.halo)  # fmt: skip
        self._ingest_rows(area, msg)
        self.served["halo_rows_in"] += len(msg.uids)

    def _refresh_members(self) -> None:
        """The pair's tokens as the routers hold them now (a liveliness query)."""
        try:
            replies = self.session.liveliness().get(keys.alive_area_all(self.area), timeout=1.0)
            seen: dict[str, tuple[str, str, int]] = {}
            for reply in replies:
                if reply.ok is None:
                    continue
                key = str(reply.ok.key_expr)
                parsed = keys.parse_alive_area(key)
                if parsed is not None and parsed[1] != self.node_id:
                    seen[key] = (parsed[1], parsed[2], parsed[3])
        except Exception:
            log.exception("area %s: asking for the pair's tokens failed", self.area)
            return
        with self._members_lock:
            self._members = seen
            for _node, _role, term in seen.values():
                self._highest_term = max(self._highest_term, term)

    def _ingest_rows(self, area: Area, msg: AreaRows) -> IngestReply:
        """Ingest a frontend's rows (owned and halo); the owned rows' outcome."""
        fresh = np.array(
            [self._seq.check(u, int(s)) is None for u, s in zip(msg.uids, msg.seq, strict=True)],
            bool,
        )
        idx = np.nonzero(fresh)[0]
        batch = TelemetryBatch(
            tuple(msg.uids[i] for i in idx), msg.time_s[idx], msg.pos[idx], msg.vel[idx]
        )
        rep = area.ingest(batch, owned=msg.owned[idx])
        self._admitted.reported(batch.uids)  # flying now: their load shows
        refused = {u for u, _ in rep.rejected}
        for i in idx:
            uid = msg.uids[i]
            if uid not in refused:
                self._seq.accept(uid, int(msg.seq[i]))
            elif uid not in area:
                continue  # refused and unknown here: nothing of it to hand over
            if msg.owned[i]:
                self._handovers.owned_in(uid, msg.halo[i])
            else:  # a halo row: if it was ours, its records now come from its new owner
                self._handovers.handed_over(uid)
        self._events.extend(area.drain_events())
        owned = {msg.uids[i] for i in np.nonzero(msg.owned)[0]}
        rejected = [(u, why) for u, why in rep.rejected if u in owned]
        rejected += [
            (msg.uids[i], "replayed or out-of-order seq") for i in np.nonzero(~fresh & msg.owned)[0]
        ]
        self.served["rows"] += len(msg.uids)
        return IngestReply(msg.t, len(owned) - len(rejected), tuple(rejected))

    def _on_handover(self, payload: bytes) -> None:
        try:
            msg = HandoverMsg.decode(payload)
            area = self._need(msg.epoch)
        except WireError as exc:
            self.drops[exc.code] += 1
            log.warning("area %s: hand-over message dropped: %s", self.area, exc.message)
            return
        for rec in msg.records:
            try:
                taken = area.import_record(rec)
            except Exception as exc:  # one bad record must not cost the others
                self.drops["bad_record"] += 1
                log.warning("area %s: bad hand-over record from %s: %r", self.area, msg.source,
                            exc)  # fmt: skip
                continue
            if taken and rec.get("uid") not in self._admitted:
                self._admitted.admit(str(rec["uid"]), waiting=False)
            if not taken:
                log.debug(
                    "area %s: record of %s from %s not taken", self.area, rec.get("uid"),
                    msg.source,
                )  # fmt: skip
        self._events.extend(area.drain_events())
        self.served["handover_records"] += len(msg.records)

    # --- ticks ---------------------------------------------------------------------------

    def _on_tick(self, payload: bytes) -> tuple[bytes, bool]:
        msg = AreaTick.decode(payload)
        area = self._need(msg.epoch)
        if msg.t <= self._last_tick:
            raise WireError(
                "out_of_order", f"area {self.area}: tick {msg.t:g} is not after {self._last_tick:g}"
            )
        self._last_tick = msg.t
        cmds = area.tick(msg.t)
        self._events.extend(area.drain_events())
        self._ask_routes(area)
        self._last_batch = (msg.t, cmds)
        self.served["ticks"] += 1
        # A backup alone commands at once: the active is gone.
        self._check_roles()
        published = self.role == "active"
        if published:
            self._publish(cmds)
            self._send_handovers(area)
        seq = command_seq(msg.t)
        events, self._events = self._events, []
        body = TickReply(msg.t, tuple((u, seq) for u in cmds.uids), events).encode()
        return body, published

    def _on_takeover(self, payload: bytes) -> tuple[bytes, bool]:
        """The tick ran but no active published: command it now if the active is gone."""
        msg = AreaTick.decode(payload)
        self._need(msg.epoch)
        self._check_roles()
        if self.role != "active" or self._last_batch is None or self._last_batch[0] != msg.t:
            return TickReply(msg.t, ()).encode(), False
        cmds = self._last_batch[1]
        self._publish(cmds)
        assert self._area_core is not None
        self._send_handovers(self._area_core)
        seq = command_seq(msg.t)
        return TickReply(msg.t, tuple((u, seq) for u in cmds.uids)).encode(), True

    def _publish(self, cmds: CommandBatch) -> None:
        """A tick's commands as one batch for the frontends to fan out (lockstep)."""
        n = len(cmds.uids)
        msg = CommandBatchMsg(
            self.area, self.node_id, self.term, self._epoch, float(cmds.tick_s), tuple(cmds.uids),
            np.full(n, command_seq(cmds.tick_s), np.int64), cmds.kind, cmds.vel_enu_mps,
            cmds.next_waypoint, cmds.waypoint_index, tuple(cmds.reason),
        )  # fmt: skip
        self._cmd_pub.put(msg.encode())
        self.served["commands"] += n

    def _publish_direct(self, cmds: CommandBatch, ticks: list[float]) -> None:
        """Real time: each command straight to its drone's key, with its drone's own
        whole-second tick (``aatc.service.schedule``), numbered by it like every
        member's (``command_seq``), with this member's term."""
        put_commands(
            self.session, self._cmd_keys, cmds, [command_seq(t) for t in ticks], ticks,
            self.node_id, self.term, self._epoch,
        )  # fmt: skip
        self.served["commands"] += len(cmds.uids)

    def _send_handovers(self, area: Area) -> None:
        """Route records of this area's drones to the areas whose halo they are in."""
        out = self._handovers.records_due(area)
        for other, records in out.items():
            pub = self._handover_pubs.get(other)
            if pub is None:
                pub = self.session.declare_publisher(
                    keys.area_key(other, "handover"),
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                self._handover_pubs[other] = pub
            pub.put(HandoverMsg(self.area, self._epoch, tuple(records)).encode())

    def state_sizes(self) -> dict[str, int]:
        """Sizes of every per-drone structure (bounded: the fuzzers check it)."""
        sizes = self._gate.sizes()
        sizes.update(
            seq=len(self._seq), **self._handovers.sizes(), **self._schedule.sizes(),
            handover_pubs=len(self._handover_pubs), cmd_keys=len(self._cmd_keys),
            admitted=len(self._admitted), waiting=self._admitted.waiting,
        )  # fmt: skip
        return sizes

    def _snapshot(self) -> SnapshotReply:
        assert self._area_core is not None and self._env_req is not None
        return SnapshotReply(
            self.area, self.node_id, self.term, self._epoch, self._env_req,
            self._area_core.export_state(), float(max(self._last_tick, -1e9)),
        )  # fmt: skip
