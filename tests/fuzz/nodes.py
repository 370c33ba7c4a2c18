"""Nodes on a ``FakeSession`` for the fuzzers, their valid messages, and the probes
that check, after a fuzz run, that a node still serves a valid drone and that its
per-drone state stayed bounded."""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from fuzzkit import FakeQuery, FakeSession, check_answered

from aatc.geo.areas import AssignmentTable
from aatc.nodes.backend import AreaMember
from aatc.nodes.frontend import Frontend
from aatc.nodes.service import ServiceNode
from aatc.scenario.io import load_scenario, scenario_to_json
from aatc.scenario.local import waypoints_array
from aatc.wire import keys
from aatc.wire.cluster import AreaEnv, AreaRows, AreaTick, CommandBatchMsg, MemberReply
from aatc.wire.guard import DroneGuard
from aatc.wire.messages import (
    Command,
    EnvRequest,
    ErrorReply,
    LockstepIngest,
    LockstepTick,
    RegisterReply,
    RegisterRequest,
    Telemetry,
)

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(ROOT / "scenarios" / "head_on.json")
SCENARIO_DOC = scenario_to_json(SCENARIO)
WPS = {d.uid: waypoints_array(d.waypoints) for d in SCENARIO.drones}
START = WPS["d1"][0]
#: The per-drone bound the fuzzed nodes run with (small, so that floods reach it).
MAX_TRACKED = 64
#: Every per-drone structure stays within this (tracked drones plus a few in flight).
BOUND = 2 * MAX_TRACKED
#: The table the cluster nodes are fuzzed with: one area over central London.
TABLE = AssignmentTable.build(4, [-0.3, 51.45, -0.05, 51.55], {"x": ["gcpu", "gcpv"]}, 100.0)
AREA = "x"
EPOCH = 1_700_000_000_000
_probe_no = itertools.count(1)


def permissive_guard() -> DroneGuard:
    """Rate limits out of the way (so every case reaches decoding); a small tracking cap."""
    return DroneGuard(
        telemetry_rate_per_s=1e12, telemetry_burst=1e12, register_rate_per_s=1e12,
        register_burst=1e12, max_tracked=MAX_TRACKED, max_register_buckets=MAX_TRACKED,
    )  # fmt: skip


def probe_uid() -> str:
    return f"probe-{next(_probe_no)}"


def commands_for(session: FakeSession, uid: str) -> list[Command]:
    return [Command.decode(p) for p in session.puts_on(keys.drone_command(uid))]


# --- valid messages -----------------------------------------------------------------


def valid_telemetry(uid: str = "d1") -> list[bytes]:
    p = tuple(float(x) for x in START)
    return [
        Telemetry(uid, seq, t, p, (1.0, 0.5, 0.0), st).encode()
        for seq, t, st in ((10**6, 3.0, "flying"), (10**6 + 1, 4.0, "hovering"), (7, 0.0, "landed"))
    ]


def valid_register(uid: str = "d1") -> list[bytes]:
    w = WPS["d1"]
    return [
        RegisterRequest(uid, w, 0.0).encode(),
        RegisterRequest(uid, w, 1.0, 30.0, 10.0).encode(),
        RegisterRequest(uid, np.vstack([w, w[:1]]), 2.0, drone_class="quad").encode(),
    ]


def valid_env() -> list[bytes]:
    return [EnvRequest(SCENARIO_DOC, "lockstep").encode(), EnvRequest(SCENARIO_DOC, "realtime",
            {"default": {}}).encode()]  # fmt: skip


# --- the dev service node --------------------------------------------------------------


def service_node(clock: str = "lockstep", guard: DroneGuard | None = None) -> tuple[Any, Any]:
    session = FakeSession()
    node = ServiceNode(
        session, ingest_deadline_s=0.0, initial_env=EnvRequest(SCENARIO_DOC, clock),
        guard=guard if guard is not None else permissive_guard(), start_worker=False,
    )  # fmt: skip
    return node, session


def ask(node: Any, kind: str, key: str, payload: bytes | None) -> FakeQuery:
    q = FakeQuery(key, payload)
    node._handle(("q", kind, q))
    if isinstance(node, Frontend):
        # A registration is answered once its members' answers are in (the worker's
        # next items): hand them to it as its loop would.
        while not node._inbox.empty():
            item = node._inbox.get()
            if item is not None:
                node._handle(item)
    barrier = getattr(node, "_barrier", None)
    if barrier is not None and barrier[0] is q:
        # An ingest waits for its telemetry: end the wait now (a tick would, too).
        node._barrier = (q, barrier[1], -np.inf)
        node._check_barrier()
    return q


def tel_key(uid: str, payload: bytes) -> str:
    """The telemetry key a drone reporting ``payload`` puts on: the cell of its position
    when it has one (so decoding goes past the key's checks), else a cell of London."""
    try:
        lng, lat = (float(x) for x in msgpack.unpackb(payload)["pos"][:2])
        if abs(lng) <= 180.0 and abs(lat) <= 90.0:  # NaN too fails: the fallback below
            return keys.drone_telemetry_at(uid, lng, lat)
    except Exception:
        pass
    return keys.drone_telemetry(uid, "gcpvj0")


def tel(node: Any, key: str, payload: bytes) -> None:
    """A telemetry put as the node's subscriber gets it: admitted from the key, then handled."""
    uid = node._admit_telemetry(key)
    if uid is not None:
        if isinstance(node, ServiceNode):
            node._handle(("tel", uid, payload, time.monotonic()))
        else:
            node._handle(("tel", uid, payload))


def assert_service_serves(node: ServiceNode, session: FakeSession) -> None:
    """A new drone registers, reports, and gets a command (either clock)."""
    uid = probe_uid()
    st = node._status()
    if node._clock == "lockstep":
        t = max(float(node._last_tick), 0.0) + 1.0
        if t > 1e9 - 10:  # a fuzzed tick reached the end of time: start a session afresh
            q = ask(node, "env", keys.ENV, EnvRequest(SCENARIO_DOC, "lockstep").encode())
            check_answered(q, ErrorReply.decode)
            t, st = 1.0, node._status()
        q = ask(node, "register", keys.drone_register(uid),
                RegisterRequest(uid, WPS["d1"], t).encode())  # fmt: skip
        check_answered(q, ErrorReply.decode)
        assert q.replies, [ErrorReply.decode(e) for e in q.errors]
        assert RegisterReply.decode(q.replies[0]).accepted
        p = tuple(float(x) for x in START)
        tel(
            node,
            keys.drone_telemetry_at(uid, p[0], p[1]),
            Telemetry(uid, 1, t, p, (0.0, 0.0, 0.0)).encode(),
        )
        q = ask(node, "ingest", keys.LOCKSTEP_INGEST,
                LockstepIngest(st.session, t, ((uid, 1),)).encode())  # fmt: skip
        assert q.replies, [ErrorReply.decode(e) for e in q.errors]
        q = ask(node, "tick", keys.LOCKSTEP_TICK, LockstepTick(st.session, t).encode())
        assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    else:
        q = ask(node, "register", keys.drone_register(uid),
                RegisterRequest(uid, WPS["d1"]).encode())  # fmt: skip
        assert q.replies, [ErrorReply.decode(e) for e in q.errors]
        p = tuple(float(x) for x in START)
        t = node._now()
        tel(
            node,
            keys.drone_telemetry_at(uid, p[0], p[1]),
            Telemetry(uid, 1, t, p, (0.0, 0.0, 0.0)).encode(),
        )
        node._realtime_tick()
    cmds = commands_for(session, uid)
    assert cmds and cmds[-1].uid == uid, f"no command for {uid}"


def assert_service_bounded(node: ServiceNode) -> None:
    sizes = node.state_sizes()
    assert all(n <= BOUND for n in sizes.values()), sizes
    assert node.errors.get("internal", 0) == 0, node.errors


# --- the cluster frontend ----------------------------------------------------------------


def frontend(clock: str = "lockstep") -> tuple[Frontend, FakeSession]:
    session = FakeSession()
    # No member answers here: asking the areas again would only sleep between attempts.
    fe = Frontend(
        session, TABLE, "fe-1", guard=permissive_guard(), start_worker=False, env_retries=0
    )
    fe._on_session(json.dumps({"ep": EPOCH, "clock": clock}).encode())
    return fe, session


def valid_batch(uids: tuple[str, ...] = ("d1", "d2"), term: int = 1) -> bytes:
    n = len(uids)
    wp = np.full((n, 3), np.nan)
    wp[0] = WPS["d1"][1]
    return CommandBatchMsg(
        AREA, "m-1", term, EPOCH, 5.0, uids, np.full(n, 6, np.int64), np.ones(n, np.int64),
        np.ones((n, 3)), wp, np.ones(n, np.int64), tuple("ok" for _ in uids),
    ).encode()  # fmt: skip


def valid_session() -> list[bytes]:
    return [
        json.dumps({"ep": EPOCH, "clock": "lockstep"}).encode(),
        json.dumps({"ep": EPOCH + 1, "clock": "realtime"}).encode(),
    ]


def assert_frontend_serves(fe: Frontend, session: FakeSession) -> None:
    """A drone's report is taken, and a member's command batch reaches the drone."""
    uid = probe_uid()
    t = max(fe._last_t, 0.0) + 1.0
    p = tuple(float(x) for x in START)
    key = keys.drone_telemetry_at(uid, p[0], p[1])
    tel(fe, key, Telemetry(uid, 1, min(t, 1e9), p, (0.0, 0.0, 0.0)).encode())
    assert uid in fe._latest, fe.drops
    # The term must not be below any term a fuzzed batch established.
    term = max(fe._max_term.get(AREA, 0), 1)
    fe._fan_out(valid_batch((uid,), term))
    cmds = commands_for(session, uid)
    assert cmds and cmds[-1].uid == uid, f"no command for {uid}: {fe.drops}"


def assert_frontend_bounded(fe: Frontend) -> None:
    sizes = fe.state_sizes()
    assert all(n <= BOUND for n in sizes.values()), sizes


# --- the area member -------------------------------------------------------------------------


def member(clock: str = "lockstep") -> tuple[AreaMember, FakeSession]:
    session = FakeSession()
    m = AreaMember(session, TABLE, AREA, "active", "m-1", start_worker=False)
    q = ask(m, "env", keys.area_key(AREA, "env"),
            AreaEnv(EnvRequest(SCENARIO_DOC, clock), EPOCH).encode())  # fmt: skip
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    return m, session


def rows(uids: tuple[str, ...], t: float, seq: int = 1, epoch: int = EPOCH) -> bytes:
    n = len(uids)
    pos = np.tile(START, (n, 1))
    return AreaRows(
        epoch, t, uids, np.full(n, seq, np.int64), np.full(n, t), pos, np.zeros((n, 3)),
        np.ones(n, bool), tuple(() for _ in uids),
    ).encode()  # fmt: skip


def assert_member_serves(m: AreaMember, session: FakeSession) -> None:
    """A drone registers, its row is ingested, the tick commands it (in a published batch)."""
    uid = probe_uid()
    t = max(float(m._last_tick), 0.0) + 1.0
    # The member refuses sessions older than its newest (a fuzzed environment may have
    # moved it ahead of EPOCH): a fresh environment is posted under its newest epoch.
    epoch = max(int(m._epoch), EPOCH)
    if m._epoch != epoch or t > 1e9 - 10:
        q = ask(m, "env", keys.area_key(AREA, "env"),
                AreaEnv(EnvRequest(SCENARIO_DOC, "lockstep"), epoch).encode())  # fmt: skip
        assert q.replies, [ErrorReply.decode(e) for e in q.errors]
        t = 1.0
    q = ask(m, "register", keys.area_key(AREA, "register"),
            RegisterRequest(uid, WPS["d1"], t).encode())  # fmt: skip
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    q = ask(m, "ingest", keys.area_key(AREA, "ingest"), rows((uid,), t, epoch=epoch))
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    q = ask(m, "tick", keys.area_key(AREA, "tick"), AreaTick(epoch, t).encode())
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    assert MemberReply.decode(q.replies[0]).published
    batches = [CommandBatchMsg.decode(p) for p in session.puts_on(keys.area_key(AREA, "cmd"))]
    assert batches and uid in batches[-1].uids, f"no command for {uid}"


def assert_member_bounded(m: AreaMember, limit: int) -> None:
    sizes = m.state_sizes()
    assert all(n <= limit for n in sizes.values()), sizes
    assert "internal" not in m.drops, m.drops
