"""The geo frontend: the drone-facing gateway of the cluster.

``aatc frontend --config deploy/cluster.local.json5 [--node fe-1]``

Drones and the bench speak the same protocol to the cluster as to a dev node
(``docs/protocol.md``); the frontends serve what is not per report.  In real
time the routers deliver each report straight to the members of the area its
key's cell is in, and the active commands its drones itself: a frontend
subscribes only to the cells no live area serves (an area with no live member,
the ring just outside the region) and tells those drones to HOLD, saying why
(degraded mode), each drone by one live frontend (rendezvous hashing).  In
lockstep every frontend keeps every drone's latest report, so any frontend can
answer the bench's ingest, and fans out the actives' command batches:

* ``aatc/drone/<uid>/register``: the area owning the start position plans
  the route (both members of its pair are asked; the active's answer wins);
* ``aatc/svc/env``: every area pair loads the environment; the reply's
  session is the cluster session (``epoch``: wall-clock ms at load);
* ``aatc/svc/lockstep/ingest``: once the listed telemetry is in, the rows
  are sent to their areas batched per area, each row flagged *owned* (the
  area its position lies in) or *halo* (another area within ``halo_m``);
* ``aatc/svc/lockstep/tick``: every member ticks; the actives publish
  command batches; a pair whose active died mid-tick is asked to take over;
  drones of an area with no live member, or at a position no area owns, get
  a HOLD with the reason (degraded mode);
* command batches (``aatc/area/*/cmd``) are fanned out to the drones: each
  drone by one frontend, chosen by rendezvous hashing over the live
  frontends, so when a frontend dies the others take its drones over.

Drone input passes the same ``aatc.wire.guard.DroneGuard`` rules as on the dev
node (rate limits from the key, clock bound in real time, bounded state), with
one difference: a frontend does not see the registrations other frontends
answer, so it tracks a drone from its first valid report (untracked drones are
decoded at a bounded shared rate) and forgets it after ``SILENT_EXPIRY_S`` of
silence on the session clock (real time) or on the lockstep ticks.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from aatc.geo.areas import NO_AREA, AssignmentTable
from aatc.nodes.backend import cell_cover, command_seq
from aatc.nodes.gate import TelemetryGate
from aatc.nodes.reports import Report, decode_reports
from aatc.nodes.service import INGEST_DEADLINE_S, MAX_BACKLOG
from aatc.nodes.worker import NodeWorker
from aatc.service.geofence import ZoneError, check_lnglat_zone
from aatc.service.types import CommandKind
from aatc.wire import keys
from aatc.wire.cluster import AreaEnv, AreaLoad, AreaRows, AreaTick, CommandBatchMsg, MemberReply
from aatc.wire.guard import DroneGuard
from aatc.wire.messages import (
    AirspaceReply,
    AirspaceRequest,
    Command,
    EnvReply,
    EnvRequest,
    ErrorReply,
    IngestReply,
    LockstepIngest,
    LockstepTick,
    RegisterRequest,
    StatusReply,
    TickReply,
    WireError,
)

__all__ = ["Frontend"]

log = logging.getLogger("aatc.nodes.frontend")

#: How long a frontend waits for the members of a pair to answer.
AREA_TIMEOUT_S = 5.0
#: Loading an environment (building an area's grid and indexes) may take long.
ENV_TIMEOUT_S = 120.0
#: Areas that did not answer an environment are asked again, this many times.
ENV_RETRIES = 2
ENV_RETRY_PAUSE_S = 1.0
#: Real time: how often a frontend sends the reports that came in to their areas.
RT_FLUSH_S = 0.1
#: How long, once the answers that matter are in, the other members may still answer.
BACKUP_GRACE_S = 0.05
#: How often silent drones are looked for.
EXPIRY_CHECK_S = 1.0
#: How long a frontend waits for the members to apply a live zone (a new grid each).
AIRSPACE_TIMEOUT_S = 30.0
#: Largest epoch (wall-clock ms) a session announcement may carry: exact in a double.
MAX_EPOCH_MS = 2**53
#: How long a registration may wait for its area's members (a long route is planned).
REGISTER_TIMEOUT_S = 120.0
#: An area's load report (``AreaLoad``) counts this long after it came; older, the area
#: is taken to admit (its active is gone or silent: failover decides, not load).
LOAD_FRESH_S = 3.0
#: The retry-after for a drone refused because its area's room is used up.
LOAD_RETRY_S = 5.0
#: Registrations asked of the members at once; more are refused ``busy`` (retry).
MAX_REGISTERING = 5_000


@dataclass
class _Registering:
    """A drone's registration query while its area's members plan it."""

    #: None once answered (later answers are ignored).
    query: Any
    area: str
    replies: list[MemberReply] = field(default_factory=list)
    error: ErrorReply | None = None


class Frontend(NodeWorker):
    def __init__(
        self,
        session: zenoh.Session,
        table: AssignmentTable,
        node_id: str,
        guard: DroneGuard | None = None,
        start_worker: bool = True,
        env_retries: int = ENV_RETRIES,
    ) -> None:
        """``start_worker`` False: no threads; the caller drives ``_handle``, ``_fan_out``
        and ``_flush_realtime`` itself (the in-process fuzzers do).  ``env_retries``: how
        many times an area that did not answer an environment is asked again."""
        self.session = session
        self.env_retries = env_retries
        self.table = table
        self.node_id = node_id
        super().__init__(f"frontend {node_id}", log)
        self._latest: dict[str, Report] = {}
        self._barrier: tuple[Any, LockstepIngest, float] | None = None
        #: Registrations being planned by their areas' members (``_start_register``).
        self._registering: dict[int, _Registering] = {}
        self._next_register = 0
        self._epoch = 0
        self._clock = "lockstep"
        #: Real time: reports of the drones this frontend forwards, since the last flush.
        self._rt_pending: dict[str, tuple[Report, float]] = {}
        self._next_flush = 0.0
        self._view_lock = threading.Lock()
        self._frontends: set[str] = {node_id}
        #: uid -> whether this frontend serves it, for the current set of frontends.
        self._serves: dict[str, bool] = {}
        #: Real time: reports left to the frontend that serves their drone.
        self._elsewhere = 0
        #: area -> {member key: (node, role, term)}
        self._members: dict[str, dict[str, tuple[str, str, int]]] = {}
        self._max_term: dict[str, int] = {}
        #: uid -> its command key, for tracked drones (behind ``_pub_lock``).
        self._cmd_keys: dict[str, zenoh.KeyExpr] = {}
        self._pub_lock = threading.Lock()
        self._fanout: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        # Tracked drones and their buckets (the worker's; behind the gate's lock).
        self._gate = TelemetryGate(
            guard if guard is not None else DroneGuard(), f"frontend {node_id}", new=True
        )
        #: Lockstep: the last tick's time, the clock of rate limits and expiry.
        self._last_t = 0.0
        self._next_expiry = 0.0
        #: Real time: each area's latest load report (``AreaLoad``) and when it came, and
        #: this frontend's share of the area's room left (None: no limit known).
        self._area_load: dict[str, tuple[AreaLoad, float]] = {}
        self._area_room: dict[str, int | None] = {}

        put = self._inbox.put
        live = session.liveliness()
        self._subs = [
            live.declare_subscriber(keys.ALIVE_FE_ALL, self._on_fe_alive, history=True),
            live.declare_subscriber(keys.alive_area_all(), self._on_area_alive, history=True),
        ]
        #: Telemetry subscribers by key (``_sync_telemetry``): every report in lockstep;
        #: in real time only the cells no live area serves (the routers deliver the rest
        #: straight to the area members).
        self._tel_subs: dict[str, Any] = {}
        self._outside = table.outside_ring()
        self._sync_telemetry()
        self._entities = [
            session.declare_subscriber(
                keys.AREA_CMD_ALL, lambda s: self._fanout.put(s.payload.to_bytes())
            ),
            session.declare_subscriber(
                keys.FE_SESSION, lambda s: put(("session", s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.AREA_LOAD_ALL, lambda s: put(("load", s.payload.to_bytes()))
            ),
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
        self._token = live.declare_token(keys.alive_fe(node_id))
        self._threads = [
            threading.Thread(target=self._run, name=f"aatc-{node_id}", daemon=True),
            threading.Thread(target=self._run_fanout, name=f"aatc-{node_id}-out", daemon=True),
        ]
        if start_worker:
            for th in self._threads:
                th.start()

    def close(self) -> None:
        self._stop.set()
        self._inbox.put(None)
        self._fanout.put(None)
        for th in self._threads:
            if th.is_alive():
                th.join(5.0)
        for ent in [*self._entities, *self._subs, *self._tel_subs.values()]:
            ent.undeclare()
        self._tel_subs = {}
        self._token.undeclare()

    # --- views (on Zenoh threads: update and return) ---------------------------------

    def _on_fe_alive(self, sample: zenoh.Sample) -> None:
        node = keys.parse_alive_fe(str(sample.key_expr))
        if node is None:
            return
        with self._view_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._frontends.add(node)
                self._serves = {}
            elif node != self.node_id:
                self._frontends.discard(node)
                self._serves = {}

    def _on_area_alive(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        parsed = keys.parse_alive_area(key)
        if parsed is None:
            return
        area, node, role, term = parsed
        with self._view_lock:
            members = self._members.setdefault(area, {})
            if sample.kind == zenoh.SampleKind.PUT:
                members[key] = (node, role, term)
                if role == "active":
                    self._max_term[area] = max(self._max_term.get(area, 0), term)
            else:
                members.pop(key, None)
        self._inbox.put(("areas",))

    def _sync_telemetry(self) -> None:
        """Subscribe to the telemetry this frontend must see, and to no other (worker)."""
        if self._clock != "realtime":
            wanted = {keys.DRONE_TELEMETRY_ALL}
        else:
            live = self._live_areas()
            dead = [a for a in self.table.areas if a not in live]
            cells = [c for a in dead for c in cell_cover(self.table, a)]
            wanted = {keys.telemetry_in_cell(c) for c in [*cells, *self._outside]}
        for key in set(self._tel_subs) - wanted:
            self._tel_subs.pop(key).undeclare()
        for key in sorted(wanted - set(self._tel_subs)):
            self._tel_subs[key] = self.session.declare_subscriber(key, self._on_telemetry_sample)

    def _live_areas(self) -> set[str]:
        with self._view_lock:
            return {a for a, m in self._members.items() if m}

    def _fans_out(self, uid: str) -> bool:
        """Rendezvous hashing: the live frontend with the highest score serves ``uid``.

        Answers are cached until the set of live frontends changes: the hash
        runs once per drone and view, not once per message.
        """
        with self._view_lock:
            mine = self._serves.get(uid)
            if mine is not None:
                return mine
            fes = sorted(self._frontends)
        best = max(
            fes, key=lambda fe: hashlib.blake2b(f"{fe}|{uid}".encode(), digest_size=8).digest()
        )
        # Cached for tracked drones, and for others (the drones another frontend serves in
        # real time, never tracked here) while the cache is below the tracking cap.
        with self._view_lock:
            if fes == sorted(self._frontends) and (
                uid in self._gate or len(self._serves) < self._gate.guard.max_tracked
            ):
                self._serves[uid] = best == self.node_id
        return best == self.node_id

    def _on_telemetry_sample(self, sample: zenoh.Sample) -> None:
        try:
            admitted = self._admit_telemetry(str(sample.key_expr))
            if admitted is None:
                return
            if self._inbox.qsize() >= MAX_BACKLOG:
                self._gate.count("overload")
                return
            self._inbox.put(("tel", admitted, sample.payload.to_bytes()))
        except Exception:  # never raise into Zenoh
            log.exception("frontend %s: telemetry callback failed", self.node_id)

    def _clock_s(self) -> float:
        """The clock of rate limits and expiry: the session's in real time, else the ticks."""
        return self._service_time() if self._clock == "realtime" else self._last_t

    def _admit_telemetry(self, key: str) -> tuple[str, str] | None:
        """From the key alone: the drone's (uid, cell) if its report is worth decoding
        here, else None (a drop counted, or a drone another frontend serves in real time)."""
        parsed = keys.parse_telemetry_key(key)
        uid = None if parsed is None else parsed[0]
        realtime = self._clock == "realtime"
        if realtime and uid is not None and not self._fans_out(uid):
            self._elsewhere += 1  # a statistic: a lost update between threads is harmless
            return None
        return parsed if self._gate.admit(uid, self._clock_s(), limit=realtime) else None

    def _expire(self) -> None:
        """Forget the drones silent too long, and free all their state."""
        now = self._clock_s()
        gone = self._gate.expire(now)
        if not gone:
            return
        # Real time: a drone another frontend took over (one joined) is silent only here.
        handed = {u for u in gone if not self._fans_out(u)} if self._clock == "realtime" else set()
        with self._view_lock:
            for uid in gone:
                self._serves.pop(uid, None)
        with self._pub_lock:
            for uid in gone:
                self._cmd_keys.pop(uid, None)
        for uid in gone:
            self._latest.pop(uid, None)
            self._rt_pending.pop(uid, None)
        self.served["handed_over"] += len(handed)
        silent = [u for u in gone if u not in handed]
        self.served["expired"] += len(silent)
        if silent:
            log.warning(
                "frontend %s: %d drone(s) silent for %g s forgotten: %s",
                self.node_id, len(silent), self._gate.guard.expiry_s,
                ", ".join(repr(u) for u in silent[:5]) + (", ..." if len(silent) > 5 else ""),
            )  # fmt: skip

    def state_sizes(self) -> dict[str, int]:
        """Sizes of every per-drone structure (bounded: the fuzzers check it)."""
        sizes = self._gate.sizes()
        with self._view_lock:
            sizes.update(serves=len(self._serves), areas_seen=len(self._max_term))
        sizes.update(
            latest=len(self._latest), rt_pending=len(self._rt_pending),
            cmd_keys=len(self._cmd_keys), inbox=self._inbox.qsize(),
        )  # fmt: skip
        return sizes

    # --- the worker ----------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            wait = 0.5
            if self._barrier is not None:
                wait = min(wait, max(self._barrier[2] - time.monotonic(), 0.0))
            if self._clock == "realtime":
                wait = min(wait, max(self._next_flush - time.monotonic(), 0.0))
            try:
                item = self._inbox.get(timeout=wait)
            except queue.Empty:
                item = None
            try:
                if item is not None:
                    self._handle(item)
                self._check_barrier()
                if self._clock == "realtime" and time.monotonic() >= self._next_flush:
                    self._next_flush = time.monotonic() + RT_FLUSH_S
                    self._flush_realtime()
                if time.monotonic() >= self._next_expiry:
                    self._next_expiry = time.monotonic() + EXPIRY_CHECK_S
                    self._expire()
            except Exception:  # never let one bad moment stop the frontend
                self._internal()

    def _handle(self, item: tuple[Any, ...]) -> None:
        if item[0] == "tel":
            self._on_telemetry(item[1], item[2])
            return
        if item[0] == "session":
            self._on_session(item[1])
            return
        if item[0] == "areas":
            self._sync_telemetry()
            return
        if item[0] == "reg":
            self._on_register_reply(item[1], item[2])
            return
        if item[0] == "reg_done":
            self._end_register(item[1])
            return
        if item[0] == "load":
            self._on_area_load(item[1])
            return
        _, kind, query = item
        if kind in ("ingest", "register"):  # answered later, when their answers are in
            try:
                if kind == "ingest":
                    self._on_ingest(query)
                else:
                    self._start_register(query)
            except Exception as exc:
                with query:
                    self._reply_error(query, kind, exc)
            return
        answers: dict[str, Callable[[bytes], bytes]] = {
            "env": self._on_env,
            "tick": self._on_tick,
            "airspace": self._on_airspace,
        }
        self._answer(query, kind, answers.get(kind, lambda _p: self._status().encode()))

    def _on_telemetry(self, admitted: tuple[str, str], payload: bytes) -> None:
        """A report admitted from its key (``admitted``: the uid and cell the key names)."""
        now = self._clock_s()
        msgs, bad = decode_reports([(*admitted, payload)])
        for exc in bad:
            self._drop(exc)
        if not msgs:
            return
        msg = msgs[0]
        last = self._latest.get(msg.uid)
        newer = last is None or msg.seq > last.seq
        try:
            # Tracks a new drone, checks the report's time; a replay does not keep it alive.
            why = self._gate.accept(
                msg.uid, msg.t, now, check_time=self._clock == "realtime", seen=newer
            )
            if why is not None:
                raise WireError(*why)
        except WireError as exc:
            self._drop(exc)
            return
        if newer:
            self._latest[msg.uid] = msg
            if self._clock == "realtime" and self._fans_out(msg.uid):
                # Stamped on the service clock at arrival, like the dev node does.
                self._rt_pending[msg.uid] = (msg, self._service_time())
        else:
            assert last is not None
            self.drops["replayed_seq" if msg.seq == last.seq else "out_of_order_seq"] += 1
        self.served["telemetry"] += 1

    def _service_time(self) -> float:
        """Real time: seconds since the cluster session began (wall clock, shared)."""
        return time.time() - self._epoch / 1000.0

    def _flush_realtime(self) -> None:
        """Real time: HOLD the drones reporting from cells no live area serves.

        The routers deliver every other report straight to its area's members; this
        frontend subscribes only to the cells of areas with no live member and to the
        ring of cells round the region (``_sync_telemetry``), so what it holds here is
        the cluster's degraded mode.  A report from an area that came back meanwhile is
        the area's to answer."""
        if not self._rt_pending or not self._epoch:
            return
        rows = list(self._rt_pending.values())
        self._rt_pending = {}
        now = self._service_time()
        msgs = [m for m, _ in rows]
        pos = np.array([m.pos for m in msgs], float)
        owners = self.table.owners(pos[:, 0], pos[:, 1]).tolist()
        live = self._live_areas()
        for m, own in zip(msgs, owners, strict=True):
            if own == NO_AREA or own not in live:
                self._publish_hold(m, str(own), now, command_seq(now), self._epoch)
        self.served["rt_flushes"] += 1

    def _route_rows(
        self, pos: np.ndarray
    ) -> tuple[dict[str, list[int]], np.ndarray, list[set[str]]]:
        """Rows per area (owned or halo), the owner of each row and its halo areas."""
        owners = self.table.owners(pos[:, 0], pos[:, 1])
        halos = self.table.halo_areas(pos[:, 0], pos[:, 1])
        per_area: dict[str, list[int]] = {}
        for i, (own, halo) in enumerate(zip(owners.tolist(), halos, strict=True)):
            if own != NO_AREA:
                per_area.setdefault(own, []).append(i)
            for a in halo:
                per_area.setdefault(a, []).append(i)
        return per_area, owners, halos

    # --- area queries ----------------------------------------------------------------------

    def _query(self, key: str, payload: bytes, timeout_s: float = AREA_TIMEOUT_S) -> Any:
        return self.session.get(
            key, payload=payload, target=zenoh.QueryTarget.ALL, timeout=timeout_s,
            consolidation=zenoh.ConsolidationMode.NONE,
        )  # fmt: skip

    def _ask(
        self,
        key: str,
        payload: bytes,
        timeout_s: float = AREA_TIMEOUT_S,
        done: Callable[[list[MemberReply]], bool] | None = None,
    ) -> list[MemberReply]:
        """Query every member behind ``key``; their decoded replies (errors raise the first)."""
        return self._collect(self._query(key, payload, timeout_s), done)

    def _collect(
        self,
        handle: Any,
        done: Callable[[list[MemberReply]], bool] | None = None,
        grace_s: float = BACKUP_GRACE_S,
    ) -> list[MemberReply]:
        """Replies until all are in, or until ``done(replies)`` plus a short grace.

        The grace lets a backup's answer in, but a slow or frozen member
        never holds the cluster up once the answers that matter are here:
        the member still works through the query in its own time.
        """
        out: list[MemberReply] = []
        self._receive(handle, out, done, grace_s)
        return out

    def _collect_areas(
        self, handles: list[tuple[str, Any]], done: Callable[[list[MemberReply]], bool]
    ) -> list[tuple[str, list[MemberReply]]]:
        """Each area's replies, with one backup grace for all of them.

        Areas are waited for one after the other, so a grace per area would add up to
        ``BACKUP_GRACE_S`` times the number of areas on every lockstep step; instead each
        area is read until ``done`` and the late answers of all areas share one grace.
        """
        replies = [(area, self._collect(handle, done, grace_s=0.0)) for area, handle in handles]
        until = time.monotonic() + BACKUP_GRACE_S
        for (_, handle), (_, out) in zip(handles, replies, strict=True):
            self._receive(handle, out, None, max(0.0, until - time.monotonic()), late=True)
        return replies

    def _receive(
        self,
        handle: Any,
        out: list[MemberReply],
        done: Callable[[list[MemberReply]], bool] | None,
        grace_s: float,
        late: bool = False,
    ) -> None:
        """Appends ``handle``'s replies to ``out`` (see ``_collect``); raises a refusal only
        when no member answered.  ``late``: only what arrives within ``grace_s``."""
        error = None
        done_at = time.monotonic() if late else None
        while True:
            try:
                if done_at is None:
                    reply = handle.recv()
                else:
                    reply = handle.try_recv()
                    if reply is None:
                        if time.monotonic() - done_at >= grace_s:
                            break
                        time.sleep(0.002)
                        continue
            except zenoh.ZError:  # every matching member has answered
                break
            if reply.ok is not None:
                try:
                    out.append(MemberReply.decode(reply.ok.payload.to_bytes()))
                except WireError as exc:
                    log.warning("frontend %s: bad member reply: %s", self.node_id, exc)
            else:
                with contextlib.suppress(WireError):
                    error = ErrorReply.decode(reply.err.payload.to_bytes())
                    # Other members' answers may hide it from the caller: keep it in the log.
                    log.info(
                        "frontend %s: a member refused: %s: %s",
                        self.node_id, error.code, error.message,
                    )  # fmt: skip
            if done_at is None and done is not None and done(out):
                done_at = time.monotonic()
        if not out and error is not None:
            raise WireError(error.code, error.message)

    @staticmethod
    def _best(replies: list[MemberReply]) -> MemberReply | None:
        """The active member's reply (highest term), else any."""
        if not replies:
            return None
        return max(replies, key=lambda r: (r.role == "active", r.term))

    # --- environment and registration --------------------------------------------------------

    def _on_env(self, payload: bytes) -> bytes:
        req = EnvRequest.decode(payload)
        epoch = int(time.time() * 1000)
        body = AreaEnv(req, epoch).encode()
        replies = self._ask(keys.AREA_ENV_ALL, body, ENV_TIMEOUT_S)
        answered = {r.area for r in replies}
        missing = sorted(set(self.table.areas) - answered)
        for _ in range(self.env_retries):
            if not missing:
                break
            # Seen right after a cluster's start: an area's members are up (their tokens
            # are seen) but the wildcard query reached neither of them.  Ask that area by
            # its own key again; loading the same session twice is harmless.
            log.warning(
                "frontend %s: no answer from area(s) %s to the environment; asking again",
                self.node_id, ", ".join(missing),
            )  # fmt: skip
            time.sleep(ENV_RETRY_PAUSE_S)
            for area in missing:
                replies += self._ask(keys.area_key(area, "env"), body, ENV_TIMEOUT_S)
            answered = {r.area for r in replies}
            missing = sorted(set(self.table.areas) - answered)
        if missing:
            raise WireError(
                "unavailable", f"no member of area(s) {', '.join(missing)} loaded the environment"
            )
        self._set_session(epoch, req.clock)
        # The other frontends learn the session from the members' replies too.
        self.session.put(keys.FE_SESSION, json.dumps({"ep": epoch, "clock": req.clock}).encode())
        self.served["environments"] += 1
        name = EnvReply.decode(replies[0].body).name
        return EnvReply(epoch, name, req.clock, self.node_id, 0).encode()

    def _set_session(self, epoch: int, clock: str) -> None:
        if epoch > self._epoch:
            # A new session: drones register again in it, so forget them all.
            self._gate.clear()
            self._latest.clear()
            with self._view_lock:
                self._serves = {}
            self._last_t = 0.0
        if epoch >= self._epoch:
            self._epoch, self._clock = epoch, clock
            self._rt_pending = {}
            self._sync_telemetry()

    def _on_session(self, payload: bytes) -> None:
        try:
            doc = json.loads(payload)
            epoch, clock = doc["ep"], doc["clock"]
            if isinstance(epoch, bool) or not isinstance(epoch, int):
                raise TypeError("ep must be an integer")
            if not 0 < epoch < MAX_EPOCH_MS or clock not in ("lockstep", "realtime"):
                raise ValueError("ep or clock out of range")
        except Exception as exc:  # any payload at all: a bad one is dropped, never raised
            self.drops["bad_session"] += 1
            log.warning("frontend %s: bad session announcement dropped: %s", self.node_id, exc)
            return
        self._set_session(epoch, clock)

    def _on_area_load(self, payload: bytes) -> None:
        """An active member's load: while it says so, its area's new drones are refused."""
        try:
            msg = AreaLoad.decode(payload)
        except WireError as exc:
            self.drops[exc.code] += 1
            log.warning("frontend %s: bad area load report: %s", self.node_id, exc.message)
            return
        if msg.area not in self.table.areas:
            self.drops["unknown_area"] += 1
            return
        before = self._area_load.get(msg.area)
        self._area_load[msg.area] = (msg, time.monotonic())
        with self._view_lock:
            live = max(len(self._frontends), 1)
        # Every live frontend takes its share of the room, so that together they cannot
        # admit more than the area has (each hears the same report).
        self._area_room[msg.area] = None if msg.room < 0 else msg.room // live
        if (before is None or not before[0].refuse) and msg.refuse:
            log.warning("frontend %s: area %s refuses new drones: %s", self.node_id, msg.area,
                        msg.refuse)  # fmt: skip
        elif before is not None and before[0].refuse and not msg.refuse:
            log.warning("frontend %s: area %s takes new drones again", self.node_id, msg.area)

    def _check_area_load(self, uid: str, area: str) -> None:
        """Real time: refuse (``busy``) a drone whose area is at capacity by its latest
        load report, or has no room left of this frontend's share; count it in if not."""
        loaded = self._area_load.get(area) if self._clock == "realtime" else None
        if loaded is None or time.monotonic() - loaded[1] >= LOAD_FRESH_S:
            return  # no recent report: failover, not load, decides
        msg = loaded[0]
        room = self._area_room.get(area)
        if msg.refuse:
            why = msg.refuse
        elif room is not None and room <= 0:
            why = (
                f"the area is at capacity: it has no room for more drones before its load "
                f"shows them (its real-time work takes {100 * msg.share:.0f} % of its time): "
                f"retry in {LOAD_RETRY_S:g} s"
            )
        else:
            if room is not None:
                self._area_room[area] = room - 1
            return
        raise WireError(
            "busy", f"register from {uid!r}: area {area}: {why}", msg.retry_s or LOAD_RETRY_S
        )

    def _start_register(self, query: Any) -> None:
        """Check a registration and ask the pair owning its start to plan it; the drone is
        answered when the active member's answer comes (``_on_register_reply``).

        The worker does not wait for it: a registration costs a member a route plan, and
        waiting for each in turn held a frontend to a few dozen a second while thousands
        of drones flew.  At most ``MAX_REGISTERING`` are asked at once."""
        key = str(query.key_expr)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        why = self._gate.admit_register(
            keys.uid_from_key(key), self._clock_s(), limit=self._clock == "realtime"
        )
        if why is not None:
            raise WireError(*why)
        req = RegisterRequest.decode(payload)
        if keys.uid_from_key(key) != req.uid:
            raise WireError("uid_mismatch", f"register.uid {req.uid!r} does not match the key")
        start = req.waypoints[0]
        area = str(self.table.owners(start[:1], start[1:2])[0])
        if area == NO_AREA:
            cell = self.table.cell_of(float(start[0]), float(start[1]))
            raise WireError(
                "refused",
                f"drone {req.uid!r}: start position ({start[0]:.6f}, {start[1]:.6f}) is in cell "
                f"{cell}, which no area of this cluster owns",
            )
        self._check_area_load(req.uid, area)
        if len(self._registering) >= MAX_REGISTERING:
            raise WireError(
                "busy",
                f"{len(self._registering)} registrations are being planned: retry in 1 s",
                1.0,
            )
        token = self._next_register = self._next_register + 1
        self._registering[token] = _Registering(query, area)
        put = self._inbox.put
        self.session.get(
            keys.area_key(area, "register"), payload=payload, target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE, timeout=REGISTER_TIMEOUT_S,
            handler=zenoh.handlers.Callback(
                lambda reply: put(("reg", token, reply)), drop=lambda: put(("reg_done", token))
            ),
        )  # fmt: skip

    def _on_register_reply(self, token: int, reply: Any) -> None:
        """A member's answer to registration ``token``: the active's goes to the drone."""
        reg = self._registering.get(token)
        if reg is None or reg.query is None:
            return  # answered already
        try:
            if reply.ok is not None:
                got = MemberReply.decode(reply.ok.payload.to_bytes())
                reg.replies.append(got)
                if got.role == "active":
                    self._answer_register(reg, got.body)
            else:
                reg.error = ErrorReply.decode(reply.err.payload.to_bytes())
                log.info("frontend %s: a member refused a registration: %s: %s",
                         self.node_id, reg.error.code, reg.error.message)  # fmt: skip
        except WireError as exc:
            log.warning("frontend %s: bad member reply: %s", self.node_id, exc)

    def _end_register(self, token: int) -> None:
        """Every member answered registration ``token``, or its time ran out."""
        reg = self._registering.pop(token, None)
        if reg is None or reg.query is None:
            return
        best = self._best(reg.replies)
        if best is not None:
            self._answer_register(reg, best.body)
            return
        err = reg.error or ErrorReply("unavailable", f"no live backend for area {reg.area}")
        with reg.query:
            self.drops[err.code] += 1
            reg.query.reply_err(err.encode())
        reg.query = None

    def _answer_register(self, reg: _Registering, body: bytes) -> None:
        assert reg.query is not None
        with reg.query:
            reg.query.reply(reg.query.key_expr, body)
        reg.query = None
        self.served["registrations"] += 1

    # --- live geofences ------------------------------------------------------------------------

    def _on_airspace(self, payload: bytes) -> bytes:
        """The operator's live zone: to both members of every area it concerns.

        An add goes to every area owning a cell within ``halo_m`` of the zone's bounds
        (an area steers its halo drones too), after the zone is checked here: a bad one
        is ``bad_zone`` and no area sees it.  The other live areas are asked to remove
        the id, so a zone changed away from an area leaves it.  A remove goes to every
        live area.  The reply names the areas that took it and those that did not, and why.
        """
        req = AirspaceRequest.decode(payload)
        if req.op == "add":
            try:
                bounds = check_lnglat_zone(
                    req.zone_id, req.polygon, req.lower_m, req.upper_m, req.start_s, req.end_s
                )
            except ZoneError as exc:
                raise WireError("bad_zone", str(exc)) from None
            targets = self.table.areas_near(bounds, self.table.halo_m)
            if not targets:
                w, s, e, n = bounds
                raise WireError(
                    "outside_region",
                    f"zone {req.zone_id!r}: its bounds [{w:.6f}, {s:.6f}, {e:.6f}, {n:.6f}] "
                    f"are more than halo_m {self.table.halo_m:g} m outside the cluster's "
                    f"region {list(self.table.bbox)}: no area would take it",
                )
            # Only a live area can hold an old version of the zone to drop.
            others = sorted((self._live_areas() & set(self.table.areas)) - set(targets))
            unzone = AirspaceRequest("remove", req.zone_id, session=req.session).encode()
        else:
            # An area with no live member holds no zone: its next members load afresh.
            targets = tuple(sorted(self._live_areas() & set(self.table.areas)))
            others, unzone = [], b""
            if not targets:
                raise WireError("unavailable", "no area of the cluster has a live member")
        body = req.encode()
        handles = [(a, self._query(keys.area_key(a, "airspace"), body, AIRSPACE_TIMEOUT_S))
                   for a in targets]  # fmt: skip
        handles += [(a, self._query(keys.area_key(a, "airspace"), unzone, AIRSPACE_TIMEOUT_S))
                    for a in others]  # fmt: skip
        # Every planner replica too, at the same time: long routes go round the zone.
        replicas = self._query(keys.PLANNER_AIRSPACE, body, AIRSPACE_TIMEOUT_S)
        took: list[str] = []
        failed: list[tuple[str, str, str]] = []  # area, code, message
        answers: list[AirspaceReply] = []
        for area, handle in handles:
            oks, errors = self._area_answers(area, handle)
            target = area in targets
            if target and errors and all(e.code == "unknown_zone" for e in errors) and not oks:
                continue  # a remove: this area does not hold the zone
            if not target:
                errors = [e for e in errors if e.code != "unknown_zone"]
                if not errors:
                    continue  # it held no old version, or dropped it
            if errors or not oks:
                why = "; ".join(f"{e.code}: {e.message}" for e in errors)
                failed.append((area, errors[0].code if errors else "unavailable",
                               why or f"no live member of area {area} answered"))  # fmt: skip
                continue
            took.append(area)
            answers += oks
        planners = self._planner_answers(req, replicas)
        self._log_airspace(req, took, failed)
        if not took:
            if not failed:
                raise WireError("unknown_zone", f"zone {req.zone_id!r}: no area holds such a zone")
            codes = {code for _, code, _ in failed}
            raise WireError(
                codes.pop() if len(codes) == 1 else "unavailable",
                f"zone {req.zone_id!r}: no area took the {req.op}: "
                + "; ".join(f"{a}: {why}" for a, _, why in failed),
            )
        self.served["zones_added" if req.op == "add" else "zones_removed"] += 1
        return AirspaceReply(
            req.op, req.zone_id,
            tuple(sorted({z for r in answers for z in r.zones})),
            tuple(sorted({z for r in answers for z in r.in_force})),
            max(r.t for r in answers), tuple(sorted(took)),
            tuple((a, why) for a, _, why in failed), planners,
        ).encode()  # fmt: skip

    def _planner_answers(self, req: AirspaceRequest, handle: Any) -> tuple[str, ...]:
        """The replicas that took the zone (a refusal is logged: the areas decide the
        answer, and refuse a replica's route through a zone they hold)."""
        took: list[str] = []
        for reply in handle:
            try:
                if reply.ok is not None:
                    took += AirspaceReply.decode(reply.ok.payload.to_bytes()).planners
                    continue
                err = ErrorReply.decode(reply.err.payload.to_bytes())
                if not (req.op == "remove" and err.code == "unknown_zone"):
                    log.warning(
                        "frontend %s: a planner replica refused live zone %r: %s: %s",
                        self.node_id, req.zone_id, err.code, err.message,
                    )  # fmt: skip
            except WireError as exc:
                log.warning("frontend %s: bad planner airspace reply: %s", self.node_id, exc)
        return tuple(sorted(took))

    def _area_answers(self, area: str, handle: Any) -> tuple[list[AirspaceReply], list[ErrorReply]]:
        """Every member's answer to area ``area``'s airspace query, successes and refusals
        apart (``_receive`` keeps a refusal only when no member succeeded: here a pair
        whose members disagree must be told)."""
        oks: list[AirspaceReply] = []
        errors: list[ErrorReply] = []
        for reply in handle:
            try:
                if reply.ok is not None:
                    member = MemberReply.decode(reply.ok.payload.to_bytes())
                    if member.area != area:
                        raise WireError("invalid", f"a member of area {member.area!r} answered")
                    oks.append(AirspaceReply.decode(member.body))
                else:
                    errors.append(ErrorReply.decode(reply.err.payload.to_bytes()))
            except WireError as exc:
                log.warning("frontend %s: bad member airspace reply: %s", self.node_id, exc)
                errors.append(
                    ErrorReply("invalid", f"a member's reply did not decode: {exc.message}")
                )
        return oks, errors

    def _log_airspace(
        self, req: AirspaceRequest, took: list[str], failed: list[tuple[str, str, str]]
    ) -> None:
        log.log(
            logging.WARNING if failed else logging.INFO,
            "frontend %s: live zone %r %s: taken by %s%s", self.node_id, req.zone_id, req.op,
            ", ".join(took) or "no area",
            "".join(f"; not by {a} ({why})" for a, _, why in failed),
        )  # fmt: skip

    # --- lockstep ----------------------------------------------------------------------------

    def _on_ingest(self, query: Any) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        req = LockstepIngest.decode(payload)
        if self._barrier is not None:
            raise WireError("busy", "another lockstep ingest is still waiting for its telemetry")
        self._barrier = (query, req, time.monotonic() + INGEST_DEADLINE_S)
        self._check_barrier()

    def _check_barrier(self) -> None:
        if self._barrier is None:
            return
        query, req, deadline = self._barrier
        latest = self._latest
        missing = [u for u, s in req.expect if (m := latest.get(u)) is None or m.seq < s]
        if missing and time.monotonic() < deadline:
            return
        self._barrier = None
        with query:
            try:
                out = self._forward(req, set(missing))
                query.reply(query.key_expr, out)
            except Exception as exc:
                self._reply_error(query, "ingest", exc)

    def _forward(self, req: LockstepIngest, missing: set[str]) -> bytes:
        started = time.monotonic()
        if missing:
            log.warning(
                "frontend %s: ingest %g: %d expected report(s) did not arrive (e.g. %s)",
                self.node_id, req.t, len(missing), sorted(missing)[:3],
            )  # fmt: skip
        rows = [self._latest[u] for u, _ in req.expect if u not in missing]
        rejected = [(u, "telemetry did not arrive before the deadline") for u in sorted(missing)]
        if not rows:
            return IngestReply(req.t, 0, tuple(rejected)).encode()
        pos = np.array([m.pos for m in rows], float)
        per_area, owners, halos = self._route_rows(pos)
        live = self._live_areas()
        handles = []
        for area, idx in per_area.items():
            if area not in live:
                continue
            sel = [rows[i] for i in idx]
            msg = AreaRows(
                req.session, req.t, tuple(m.uid for m in sel),
                np.array([m.seq for m in sel], np.int64), np.array([m.t for m in sel], float),
                pos[idx], np.array([m.vel for m in sel], float), owners[idx] == area,
                tuple(tuple(sorted(halos[i])) for i in idx),
            )  # fmt: skip
            handles.append((area, self._query(keys.area_key(area, "ingest"), msg.encode())))
        accepted = 0
        answered = set()
        for area, replies in self._collect_areas(handles, _has_active):
            best = self._best(replies)
            if best is None:
                continue
            answered.add(area)
            rep = IngestReply.decode(best.body)
            accepted += rep.accepted
            rejected.extend(rep.rejected)
        # Rows no live pair took: degraded; the tick answers them with HOLD.
        accepted += sum(1 for own in owners.tolist() if own == NO_AREA or own not in answered)
        self.served["ingests"] += 1
        _log_slow("ingest", self.node_id, req.t, started, sorted(answered))
        return IngestReply(req.t, accepted, tuple(rejected)).encode()

    def _on_tick(self, payload: bytes) -> bytes:
        started = time.monotonic()
        req = LockstepTick.decode(payload)
        self._last_t = max(self._last_t, float(req.t))
        tick = AreaTick(req.session, req.t).encode()
        live = self._live_areas()
        replies = self._ask(
            keys.AREA_TICK_ALL,
            tick,
            done=lambda reps: live <= {r.area for r in reps if r.published},
        )
        by_area: dict[str, list[MemberReply]] = {}
        for r in replies:
            by_area.setdefault(r.area, []).append(r)
        commanded: list[tuple[str, int]] = []
        events: list[dict[str, Any]] = []
        for area, reps in by_area.items():
            pub = [r for r in reps if r.published]
            if not pub:
                # The active died during this tick: the backup commands now.
                log.warning(
                    "frontend %s: no member of area %s commanded tick %g (%s); asking for a "
                    "takeover", self.node_id, area, req.t,
                    ", ".join(f"{r.node} {r.role} term {r.term}" for r in reps),
                )  # fmt: skip
                takeover = self._ask(keys.area_key(area, "takeover"), tick, done=_has_published)
                pub = [r for r in takeover if r.published]
            best = self._best(pub or reps)
            if best is None:
                continue
            rep = TickReply.decode(best.body)
            if pub:
                commanded.extend(rep.commanded)
            events.extend(rep.events)
        silent = live - set(by_area)
        if silent:
            log.warning(
                "frontend %s: tick %g: no reply from area(s) %s", self.node_id, req.t,
                ", ".join(sorted(silent)),
            )  # fmt: skip
        commanded.extend(self._hold_degraded(req, set(by_area)))
        self.served["ticks"] += 1
        _log_slow("tick", self.node_id, req.t, started, sorted(by_area))
        return TickReply(req.t, tuple(commanded), events).encode()

    def _hold_degraded(self, req: LockstepTick, answered: set[str]) -> list[tuple[str, int]]:
        """HOLD every drone reporting this tick whose area has no live member, or no area."""
        now = [m for m in self._latest.values() if m.t == req.t]
        if not now:
            return []
        pos = np.array([m.pos for m in now], float)
        owners = self.table.owners(pos[:, 0], pos[:, 1]).tolist()
        seq = command_seq(req.t)
        out = []
        for m, own in zip(now, owners, strict=True):
            if own in answered:
                continue
            self._publish_hold(m, own, req.t, seq, req.session)
            out.append((m.uid, seq))
        return out

    def _publish_hold(self, m: Report, owner: str, t: float, seq: int, session: int) -> None:
        """HOLD, with the reason, for a drone no live area can command (degraded mode)."""
        if owner == NO_AREA:
            why = (
                f"position in cell {self.table.cell_of(m.pos[0], m.pos[1])}, "
                "which no area of this cluster owns: hover"
            )
        else:
            why = f"no live backend for area {owner}: hover (degraded mode)"
        cmd = Command(
            m.uid, seq, t, int(CommandKind.HOLD), (0.0, 0.0, 0.0), None, 0, why,
            self.node_id, 0, session,
        )  # fmt: skip
        self._publish(m.uid, cmd.encode())
        self.served["degraded_holds"] += 1

    # --- fan-out -------------------------------------------------------------------------------

    def _run_fanout(self) -> None:
        while True:
            data = self._fanout.get()
            if data is None:
                return
            try:
                self._fan_out(data)
            except Exception:
                log.exception("frontend %s: fan-out failed (still serving)", self.node_id)

    def _fan_out(self, data: bytes) -> None:
        try:
            msg = CommandBatchMsg.decode(data)
        except WireError as exc:
            self.drops[exc.code] += 1
            log.warning("frontend %s: command batch dropped: %s", self.node_id, exc.message)
            return
        if msg.area not in self.table.areas:
            self.drops["unknown_area"] += 1
            log.warning("frontend %s: command batch of unknown area %r dropped", self.node_id,
                        msg.area)  # fmt: skip
            return
        with self._view_lock:
            known = self._max_term.get(msg.area, 0)
            if msg.term < known:
                self.drops["stale_term"] += 1
                log.warning(
                    "frontend %s: dropped a batch of area %s from term %d (current %d)",
                    self.node_id, msg.area, msg.term, known,
                )  # fmt: skip
                return
            self._max_term[msg.area] = msg.term
        vel = msg.vel.tolist()
        wp = msg.next_waypoint
        has_wp = np.isfinite(wp).all(axis=1).tolist()
        wpl = wp.tolist()
        for i, uid in enumerate(msg.uids):
            if not self._fans_out(uid):
                continue
            cmd = Command(
                uid, int(msg.seq[i]), msg.t, int(msg.kind[i]), tuple(vel[i]),
                tuple(wpl[i]) if has_wp[i] else None, int(msg.waypoint_index[i]), msg.reason[i],
                msg.node, msg.term, msg.epoch,
            )  # fmt: skip
            self._publish(uid, cmd.encode())
        self.served["command_batches"] += 1

    def _publish(self, uid: str, payload: bytes) -> None:
        # A plain put on a cached key, never a publisher per drone: with thousands of
        # publishers declared, every other put and declaration of the session cost
        # O(publishers) (1.6 ms a put with 3,000 declared, against 6 us with none).
        key = None
        if uid in self._gate:
            with self._pub_lock:
                key = self._cmd_keys.get(uid)
                if key is None:
                    key = self._cmd_keys[uid] = zenoh.KeyExpr(keys.drone_command(uid))
        self.session.put(
            keys.drone_command(uid) if key is None else key,
            payload,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def _status(self) -> StatusReply:
        self.drops.update(self._gate.take_drops())
        with self._view_lock:
            members = {a: len(m) for a, m in self._members.items()}
        # Real time: the most loaded area's share and the drones held, by the areas'
        # latest reports (what the admission above goes by).
        now = time.monotonic()
        fresh = [m for m, at in self._area_load.values() if now - at < LOAD_FRESH_S]
        load = (
            {
                "load_pct": round(100 * max(m.share for m in fresh)),
                "held": sum(m.held for m in fresh),
            }
            if fresh
            else {}
        )
        # The cluster's clock in real time (a client learns its offset from it), else the
        # last lockstep tick.
        t = max(self._clock_s(), 0.0) if self._epoch else 0.0
        return StatusReply(
            self.node_id, 0, self._clock, None, self._epoch, t,
            {f"area:{a}": n for a, n in sorted(members.items())},
            dict(self.drops), {}, dict(self.served, elsewhere=self._elsewhere, **load),
        )  # fmt: skip


def _has_active(replies: list[MemberReply]) -> bool:
    return any(r.role == "active" for r in replies)


def _has_published(replies: list[MemberReply]) -> bool:
    return any(r.published for r in replies)


#: A lockstep step slower than this is logged (a failover in progress, or overload).
SLOW_S = 0.5


def _log_slow(what: str, node: str, t: float, started: float, areas: list[str]) -> None:
    took = time.monotonic() - started
    if took > SLOW_S:
        log.warning(
            "frontend %s: %s %g took %.2f s (areas answering: %s)",
            node, what, t, took, ", ".join(areas),
        )  # fmt: skip
