"""An area backend: one member (active or backup) of an area pair in the cluster.

``aatc backend --config deploy/cluster.local.json5 --area NAME --role active|backup``

Both members of a pair receive every input (the frontends query both) and
keep the same ``Area`` model; only the **active** one publishes the tick's
commands.  Roles live in the members' liveliness tokens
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
cannot override the new one.

Like the service node, Zenoh callbacks only queue; one worker thread owns
the ``Area``.  Halo rows (drones of neighbouring areas near the border) are
ingested as obstacles; after each tick the active sends hand-over records
(route and progress) of its drones to the areas whose halo they are in, so
the neighbour can take a drone over the tick it crosses.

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
from collections import Counter
from typing import Any

import numpy as np
import zenoh

from aatc.constants import TICK_S
from aatc.geo.areas import AssignmentTable
from aatc.nodes.airspace import take_zone
from aatc.nodes.live_manned import take_live_manned
from aatc.nodes.routes import (
    ATTEMPT_TIMEOUT_S,
    ROUTE_ATTEMPTS,
    RouteFetcher,
    RouteNews,
    apply_route_news,
    fetcher_for,
    submit_route_asks,
)
from aatc.reactive.constants import ConstantsBook, ConstantsError
from aatc.scenario.io import ScenarioError, parse_scenario
from aatc.service.airspace import AreaAirspace
from aatc.service.area import Area, DroneStatus
from aatc.service.environment import Environment, RegionTooLargeError
from aatc.service.live_manned import LiveManned
from aatc.service.types import CommandBatch, Registration, TelemetryBatch
from aatc.wire import keys
from aatc.wire.cluster import (
    AreaEnv,
    AreaRows,
    AreaTick,
    CommandBatchMsg,
    HandoverMsg,
    MemberReply,
    SnapshotReply,
)
from aatc.wire.live_manned import LIVE_MANNED
from aatc.wire.messages import (
    AirspaceReply,
    AirspaceRequest,
    EnvReply,
    EnvRequest,
    ErrorReply,
    IngestReply,
    RegisterReply,
    RegisterRequest,
    TickReply,
    WireError,
)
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


def command_seq(t: float) -> int:
    """The seq of every command of tick ``t``: both members, and every area, agree."""
    return round(t / TICK_S) + 1


class AreaMember:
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
    ) -> None:
        """``start_worker`` False: no worker thread; the caller drives ``_handle`` itself
        (the in-process fuzzers do).  ``route_timeout_s``, ``route_attempts``: asking the
        planner replicas for a long route (``aatc.nodes.routes``).  ``airspace``: this
        area's share of a region's airspace (``aatc.service.airspace``): the area then
        plans by it, in its own frame over its own box, whatever zones a posted scenario
        has, and every route that leaves the box is asked of the planner replicas."""
        if area not in table.areas:
            raise ValueError(
                f"area {area!r} is not in the assignment table (areas: {', '.join(table.areas)})"
            )
        if role not in keys.ROLES:
            raise ValueError(f"role must be active or backup, got {role!r}")
        self.session = session
        self.table = table
        self.area = area
        self.node_id = node_id
        self.role = role
        self.term = 1 if role == "active" else 0
        self.drops: Counter[str] = Counter()
        self.served: Counter[str] = Counter()
        self._inbox: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._stop = threading.Event()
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
        self._halo_of: dict[str, tuple[str, ...]] = {}
        self._sent: dict[tuple[str, str], tuple[int, int]] = {}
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
        self._entities = [
            session.declare_subscriber(
                keys.area_key(area, "handover"), lambda s: put(("handover", s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.area_key(area, "rows"), lambda s: put(("rows", s.payload.to_bytes()))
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
        for ent in self._entities:
            ent.undeclare()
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
            try:
                item = self._inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            if item is None:
                return
            try:
                self._handle(item)
            except Exception:
                log.exception("area %s: internal error (still serving)", self.area)

    def _handle(self, item: tuple[Any, ...]) -> None:
        if self._stale and time.monotonic() >= self._next_catch_up:
            self._check_roles()  # a demoted member not caught up yet: ask again
        if item[0] == "members":
            self._check_roles()
            return
        if item[0] == "handover":
            self._on_handover(item[1])
            return
        if item[0] == "rows":
            self._on_rows(item[1])
            return
        if item[0] == "live":
            self._on_live_manned(item[1])
            return
        if item[0] == "route":
            self._on_route_news(item[1])
            return
        _, kind, query = item
        with query:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                if kind == "snapshot":
                    if self.role != "active" or self._area_core is None or self._env_req is None:
                        return  # only the active answers; the querier takes its reply
                    out = self._snapshot().encode()
                    query.reply(query.key_expr, out)
                    return
                body, published = self._answer(kind, payload)
                reply = MemberReply(self.area, self.node_id, self.role, self.term, body, published)
                query.reply(query.key_expr, reply.encode())
            except WireError as exc:
                self.drops[exc.code] += 1
                log.warning("area %s: refused a %s query: %s", self.area, kind, exc.message)
                query.reply_err(ErrorReply.of(exc).encode())
            except Exception as exc:  # never leave a querier without an answer
                self.drops["internal"] += 1
                log.exception("area %s: internal error on a %s query", self.area, kind)
                query.reply_err(ErrorReply("internal", f"internal error: {exc}").encode())

    def _answer(self, kind: str, payload: bytes) -> tuple[bytes, bool]:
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
        try:
            scenario = parse_scenario(req.scenario, source="env.scn")
            constants = (
                ConstantsBook.from_dict(req.constants, "env.apf")
                if req.constants
                else ConstantsBook()
            )
            if self.airspace is not None:
                # The region's airspace, not the scenario's: the scenario's zones must be
                # some of it (the bench checks against them), and the grid is this area's.
                scenario = self.airspace.scenario_for(scenario)
                env = Environment.over_box(scenario, self.airspace.frame, self.airspace.bounds_m)
            else:
                try:
                    env = Environment.from_scenario(scenario)
                except RegionTooLargeError:
                    # Too large for a grid: every route comes from the planner replicas.
                    env = Environment.from_scenario(scenario, grid=False)
        except (ScenarioError, ConstantsError, ValueError) as exc:
            raise WireError("invalid", str(exc)) from None
        region = scenario.settings.region or self.airspace is not None
        self._area_core = Area(env, constants=constants, remote_routes=region)
        self._routes = fetcher_for(
            self._routes, region, self.session, self._inbox.put, self.node_id,
            self._route_attempts, self._route_timeout_s,
        )  # fmt: skip
        if req.clock == "realtime":  # the session's t = 0 is its epoch on the wall clock
            self._area_core.live_manned = LiveManned(env.frame)
            self._area_core.live_epoch_s = epoch / 1000.0
        self._env_req = req
        self._clock = req.clock
        self._next_handover = 0.0
        self._env_name = scenario.name
        self._epoch = epoch
        self._seq.clear()
        self._last_tick = -np.inf
        self._last_batch = None
        self._halo_of.clear()
        self._sent.clear()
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

    def _on_rows(self, payload: bytes) -> None:
        """Real time: take a frontend's batch and command its drones at once."""
        try:
            msg = AreaRows.decode(payload)
            area = self._need(msg.epoch)
            if self._clock != "realtime":
                raise WireError("wrong_clock", f"area {self.area}: rows put outside real time")
        except WireError as exc:
            self.drops[exc.code] += 1
            log.warning("area %s: real-time rows dropped: %s", self.area, exc.message)
            return
        rep = self._ingest_rows(area, msg)
        self.served["rt_batches"] += 1
        if self.role != "active":
            # A backup only keeps its model: it ingests every batch, and advances
            # waypoints and rogue state with one whole tick a second instead of
            # computing commands nobody will receive (half of a pair's CPU).
            if msg.t >= self._last_tick + BACKUP_TICK_S:
                self._last_tick = msg.t
                area.tick(msg.t)
                area.drain_events()
                self._ask_routes(area)
            return
        refused = {u for u, _ in rep.rejected}
        due = [
            u
            for u, own in zip(msg.uids, msg.owned.tolist(), strict=True)
            if own and u not in refused
        ]
        now = max(msg.t, self._last_tick)
        self._last_tick = now
        cmds = area.tick(now, uids=due)
        self._events.extend(area.drain_events())
        self._ask_routes(area)
        if len(cmds):
            self._publish(cmds)
        # Records every half second are enough at 5 m/s against a 400 m halo.
        if time.monotonic() >= self._next_handover:
            self._next_handover = time.monotonic() + 0.5
            self._send_handovers(area)
        for ev in self._events:  # nobody collects events in real time: log them
            log.info("area %s event: %s", self.area, ev)
        self._events.clear()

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
        refused = {u for u, _ in rep.rejected}
        for i in idx:
            uid = msg.uids[i]
            if uid not in refused:
                self._seq.accept(uid, int(msg.seq[i]))
            elif uid not in area:
                continue  # refused and unknown here: nothing of it to hand over
            if msg.owned[i]:
                # Leaving a neighbour's halo: it forgets the drone in time, so a
                # record must go again when the drone comes back.
                for gone in set(self._halo_of.get(uid, ())) - set(msg.halo[i]):
                    self._sent.pop((uid, gone), None)
                self._halo_of[uid] = msg.halo[i]
            elif uid in self._halo_of:
                # Handed over: its records now come from the new owner only.
                for other in self._halo_of.pop(uid):
                    self._sent.pop((uid, other), None)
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
        n = len(cmds.uids)
        msg = CommandBatchMsg(
            self.area, self.node_id, self.term, self._epoch, float(cmds.tick_s), tuple(cmds.uids),
            np.full(n, command_seq(cmds.tick_s), np.int64), cmds.kind, cmds.vel_enu_mps,
            cmds.next_waypoint, cmds.waypoint_index, tuple(cmds.reason),
        )  # fmt: skip
        self._cmd_pub.put(msg.encode())
        self.served["commands"] += n

    def _send_handovers(self, area: Area) -> None:
        """Route records of this area's drones to the areas whose halo they are in."""
        out: dict[str, list[dict[str, Any]]] = {}
        # A drone this core no longer holds (a snapshot taken over without it) has
        # nothing to hand over: one unknown uid must not fail the area's every tick.
        for uid in [u for u in self._halo_of if u not in area]:
            del self._halo_of[uid]
        for uid, halo in self._halo_of.items():  # drones near a border only
            if not halo:
                continue
            status = area.status_of(uid)
            if status == DroneStatus.HALO:
                continue
            ver = area.record_version(uid)
            terminal = status in (DroneStatus.LANDED, DroneStatus.LOST)
            for other in halo:
                if self._sent.get((uid, other)) != ver or terminal:
                    out.setdefault(other, []).append(area.handover_record(uid))
                    self._sent[(uid, other)] = ver
            if terminal:
                self._halo_of[uid] = ()
        for other, records in out.items():
            pub = self._handover_pubs.get(other)
            if pub is None:
                pub = self.session.declare_publisher(
                    keys.area_key(other, "handover"),
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                self._handover_pubs[other] = pub
            pub.put(HandoverMsg(self.area, self._epoch, tuple(records)).encode())

    def _snapshot(self) -> SnapshotReply:
        assert self._area_core is not None and self._env_req is not None
        return SnapshotReply(
            self.area, self.node_id, self.term, self._epoch, self._env_req,
            self._area_core.export_state(), float(max(self._last_tick, -1e9)),
        )  # fmt: skip
