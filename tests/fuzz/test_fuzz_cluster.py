"""Fuzz every endpoint of the cluster nodes in process, with real decoding.

The frontend: its drone-facing endpoints (telemetry, register, env, lockstep
ingest and tick, status, the operator's live zones) and what it receives from
members and frontends (command batches, session announcements).  The area member: env, register,
ingest, halo rows, tick, takeover, snapshot, airspace and hand-over.  Same checks as the
service node's fuzzers: every query answered once and never ``internal``, no
exception out of a handler, a valid drone still served, state bounded.
"""

from __future__ import annotations

import json
import time
from types import SimpleNamespace

import numpy as np
from fuzzkit import (
    BATCH,
    DRAWN,
    FakeQuery,
    FakeSession,
    check_answered,
    derive,
    fuzz_each,
    uid_of,
)
from hypothesis import strategies as st
from nodes import (
    AREA,
    BOUND,
    EPOCH,
    SCENARIO_DOC,
    START,
    TABLE,
    WPS,
    ask,
    assert_frontend_bounded,
    assert_frontend_serves,
    assert_member_bounded,
    assert_member_serves,
    commands_for,
    frontend,
    member,
    rows,
    tel,
    tel_key,
    valid_batch,
    valid_env,
    valid_register,
    valid_session,
    valid_telemetry,
)

from aatc.nodes.backend import STALE_RETRY_S, AreaMember
from aatc.wire import keys
from aatc.wire.cluster import AreaEnv, AreaRows, AreaTick, HandoverMsg, MemberReply
from aatc.wire.messages import (
    AirspaceRequest,
    EnvRequest,
    ErrorReply,
    LockstepIngest,
    LockstepTick,
    RegisterRequest,
)


def _count(label: str, node, n: int, took: float) -> None:
    print(f"{label}: {n} cases in {took:.1f} s; served {dict(node.served)}, "
          f"drops {dict(node.drops)}")  # fmt: skip


# --- the frontend -------------------------------------------------------------------------


def _fe_run(label: str, clock: str, valid: list[bytes], body, strategy=None) -> None:
    fe, session = frontend(clock)
    n, took = fuzz_each(lambda payload, i: body(fe, payload, i), valid, strategy)
    _count(f"frontend {label} ({clock})", fe, n, took)
    assert_frontend_bounded(fe)
    assert_frontend_serves(fe, session)
    assert_frontend_bounded(fe)


def _fe_query(kind: str, key: str | None = None):
    def body(fe, payload: bytes, i: int) -> None:
        k = key or keys.drone_register(uid_of(payload, "d1"))
        q = ask(fe, kind, k, None if i % 97 == 0 else payload)
        check_answered(q, ErrorReply.decode)

    return body


def test_fuzz_frontend_telemetry_lockstep() -> None:
    def body(fe, payload: bytes, i: int) -> None:
        uid = uid_of(payload, "d1") if i % 10 != 9 else f"made-up-{i}"
        tel(fe, tel_key(uid, payload), payload)

    _fe_run("telemetry", "lockstep", valid_telemetry(), body)


def test_fuzz_frontend_telemetry_realtime() -> None:
    def body(fe, payload: bytes, i: int) -> None:
        tel(fe, tel_key(uid_of(payload, "d1"), payload), payload)
        if i % 50 == 0:
            fe._flush_realtime()

    _fe_run("telemetry", "realtime", valid_telemetry(), body)


def test_fuzz_frontend_register() -> None:
    _fe_run("register", "lockstep", valid_register(), _fe_query("register"))


def test_fuzz_frontend_env() -> None:
    _fe_run("env", "lockstep", valid_env(), _fe_query("env", keys.ENV))


def test_fuzz_frontend_lockstep_ingest() -> None:
    valid = [
        LockstepIngest(EPOCH, 1.0, (("d1", 1),)).encode(),
        LockstepIngest(EPOCH, 2.0, ()).encode(),
    ]

    def body(fe, payload: bytes, i: int) -> None:
        if i % 20 == 0:  # some drones whose reports the ingest can forward
            tel(fe, tel_key("d1", valid_telemetry()[0]), valid_telemetry()[0])
        _fe_query("ingest", keys.LOCKSTEP_INGEST)(fe, payload, i)

    _fe_run("lockstep ingest", "lockstep", valid, body)


def test_fuzz_frontend_lockstep_tick() -> None:
    valid = [LockstepTick(EPOCH, t).encode() for t in (1.0, 3.0)]
    _fe_run("lockstep tick", "lockstep", valid, _fe_query("tick", keys.LOCKSTEP_TICK))


def test_fuzz_frontend_status() -> None:
    _fe_run("status", "realtime", [b""], _fe_query("status", keys.STATUS))


def _airspace(session: int | None = None) -> list[bytes]:
    """Valid live-zone requests: a box round the scenario's first start, its removal."""
    lng, lat = float(START[0]), float(START[1])
    d = 0.001
    ring = np.array([(lng - d, lat - d), (lng + d, lat - d), (lng + d, lat + d),
                     (lng - d, lat + d), (lng - d, lat - d)])  # fmt: skip
    return [
        AirspaceRequest("add", "z1", ring, 0.0, 120.0, session=session).encode(),
        AirspaceRequest("add", "z2", ring, start_s=5.0, end_s=9.0, session=session).encode(),
        AirspaceRequest("remove", "z1", session=session).encode(),
    ]


def test_fuzz_frontend_airspace() -> None:
    # No member answers here: a valid zone is checked, routed and refused as unavailable.
    _fe_run("airspace", "lockstep", _airspace(), _fe_query("airspace", keys.AIRSPACE))


def test_fuzz_frontend_command_batches() -> None:
    def body(fe, payload: bytes, i: int) -> None:
        fe._fan_out(payload)

    _fe_run("command batch", "lockstep", [valid_batch(), valid_batch(("d1",), 3)], body)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                  max_size=4),
    max_leaves=8,
)  # fmt: skip


@st.composite
def _session_batches(draw: st.DrawFn) -> list[bytes]:
    """JSON documents: random, valid ones with one field changed, and deep nesting."""
    out = []
    for _ in range(DRAWN):
        doc = json.loads(draw(st.sampled_from(valid_session())))
        how = draw(st.integers(0, 3))
        if how == 0:
            doc = draw(json_values)
        elif how == 1:
            doc[draw(st.sampled_from(["ep", "clock", "x"]))] = draw(json_values)
        elif how == 2:
            doc.pop(draw(st.sampled_from(["ep", "clock"])))
        out.append(json.dumps(doc, allow_nan=True).encode())
    import random

    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    for _ in range(BATCH - DRAWN):
        r = rng.random()
        if r < 0.1:
            out.append(b"[" * rng.randint(1, 100_000))  # deep nesting
        elif r < 0.5:
            out.append(derive(rng, valid_session(), out))  # bytes-level mutations
        else:
            doc = json.loads(rng.choice(valid_session()))
            doc[rng.choice(["ep", "clock"])] = rng.choice(
                [None, -1, 0, 2**80, 1e308, float("inf"), "realtime", [], {}, True, "x"]
            )
            out.append(json.dumps(doc).encode())
    return out


def test_fuzz_frontend_session_announcements() -> None:
    def body(fe, payload: bytes, i: int) -> None:
        fe._on_session(payload)

    _fe_run("session", "lockstep", valid_session(), body, _session_batches())


# --- the area member -----------------------------------------------------------------------------


def _m_run(label: str, valid: list[bytes], body, clock: str = "lockstep") -> None:
    m, session = member(clock)
    # A drone of the area, flying while the fuzzing goes on.
    q = ask(m, "register", keys.area_key(AREA, "register"),
            RegisterRequest("d1", WPS["d1"], 0.0).encode())  # fmt: skip
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    n, took = fuzz_each(lambda payload, i: body(m, payload, i), valid)
    _count(f"area member {label}", m, n, took)
    registered = m.served.get("registrations", 0) + 2
    assert_member_bounded(m, max(BOUND, registered))
    assert_member_serves(m, session)


def _m_query(kind: str):
    def body(m, payload: bytes, i: int) -> None:
        q = ask(m, kind, keys.area_key(AREA, kind), None if i % 97 == 0 else payload)
        if kind == "snapshot":  # only an active member with an environment answers
            assert q.answered <= 1
            return
        check_answered(q, ErrorReply.decode)
        for r in q.replies:
            assert MemberReply.decode(r).area == AREA

    return body


def test_fuzz_member_env() -> None:
    valid = [AreaEnv(EnvRequest.decode(e), EPOCH).encode() for e in valid_env()]
    _m_run("env", valid, _m_query("env"))


def test_fuzz_member_register() -> None:
    _m_run("register", [*valid_register(), *valid_register("d2")], _m_query("register"))


def test_fuzz_member_ingest() -> None:
    _m_run("ingest", [rows(("d1",), 1.0), rows(("d1", "d2"), 2.0, 5)], _m_query("ingest"))


def test_fuzz_member_halo_rows() -> None:
    def body(m, payload: bytes, i: int) -> None:
        m._handle(("halo", payload))

    # A neighbour's border drones, in real time.
    _m_run("halo", [rows(("d1",), 1.0), rows(("d1", "d2"), 2.0, 5)], body, "realtime")


def test_fuzz_member_tick() -> None:
    _m_run("tick", [AreaTick(EPOCH, t).encode() for t in (1.0, 2.0, 9.0)], _m_query("tick"))


def test_fuzz_member_takeover() -> None:
    _m_run("takeover", [AreaTick(EPOCH, t).encode() for t in (0.0, 1.0)], _m_query("takeover"))


def test_fuzz_member_snapshot() -> None:
    _m_run("snapshot", [b"", b"\x80"], _m_query("snapshot"))


def test_fuzz_member_airspace() -> None:
    # For a session not the member's: decoded and refused before the core rebuilds its grid
    # (10,000 new grids would take minutes); a mutation that drops the session reaches it.
    _m_run("airspace", _airspace(EPOCH + 1), _m_query("airspace"))


def _records() -> list[bytes]:
    m, _ = member()
    ask(m, "register", keys.area_key(AREA, "register"),
        RegisterRequest("h1", WPS["d1"], 0.0).encode())  # fmt: skip
    rec = m._area_core.handover_record("h1")
    recs = [HandoverMsg("y", EPOCH, (rec,)).encode(), HandoverMsg("y", EPOCH, ()).encode()]
    m.close()
    return recs


def test_fuzz_member_handover() -> None:
    def body(m, payload: bytes, i: int) -> None:
        m._handle(("handover", payload))

    _m_run("handover", _records(), body)


def test_member_survives_a_record_its_core_cannot_take() -> None:
    m, _ = member()
    rec = {"uid": "h2", "status": 1, "route": [[0.0, 0.0, 0.0]] * 2, "goal": [False, True],
           "wp": 99_999, "ver": [1, 1], "last_replan": 0.0, "reason": ""}  # fmt: skip
    m._handle(("handover", HandoverMsg("y", EPOCH, (rec, rec)).encode()))
    assert np.isfinite(m._area_core._pos).all()


def test_a_member_that_lost_a_drone_of_its_halo_still_ticks() -> None:
    # Seen in a compose drill: a member that caught up from a snapshot without a
    # drone went on listing it among its border drones, and every tick failed.
    m, session = member()
    q = ask(m, "register", keys.area_key(AREA, "register"),
            RegisterRequest("d1", WPS["d1"], 0.0).encode())  # fmt: skip
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    p = np.array([START])
    for uid in ("d1", "ghost"):  # "ghost" was never registered here
        m._handle(("q", "ingest", FakeQuery(keys.area_key(AREA, "ingest"), AreaRows(
            EPOCH, 1.0, (uid,), np.ones(1, np.int64), np.ones(1), p, np.zeros((1, 3)),
            np.ones(1, bool), (("y",),)).encode())))  # fmt: skip
    assert "ghost" not in m._handovers
    m._handovers.owned_in("gone", ("y",))  # as after a snapshot that did not have it
    t = FakeQuery(keys.area_key(AREA, "tick"), AreaTick(EPOCH, 1.0).encode())
    m._handle(("q", "tick", t))
    assert t.replies and not t.errors, [ErrorReply.decode(e) for e in t.errors]
    assert "gone" not in m._handovers and m._handovers.halos("d1") == ("y",)
    assert commands_for(session, "d1") or m.served["commands"]


class _Snapshots(FakeSession):
    """A session whose snapshot query ``answer`` (None: nobody answers) replies to."""

    def __init__(self) -> None:
        super().__init__()
        self.answer: bytes | None = None

    def get(self, *args, **kwargs):
        if self.answer is None:
            return super().get(*args, **kwargs)
        self.gets += 1
        payload = SimpleNamespace(to_bytes=lambda: self.answer)
        return [SimpleNamespace(ok=SimpleNamespace(payload=payload))]


def test_a_demoted_member_that_got_no_snapshot_asks_again_until_it_has_one() -> None:
    # m-1 was active, then cut off while m-2 took over and registered d2.
    session = _Snapshots()
    m = AreaMember(session, TABLE, AREA, "active", "m-1", start_worker=False)
    env = AreaEnv(EnvRequest(SCENARIO_DOC, "lockstep"), EPOCH).encode()
    new, _ = member()
    new.node_id = "m-2"
    for node in (m, new):
        assert ask(node, "env", keys.area_key(AREA, "env"), env).replies
        assert ask(node, "register", keys.area_key(AREA, "register"),
                   RegisterRequest("d1", WPS["d1"], 0.0).encode()).replies  # fmt: skip
    assert ask(new, "register", keys.area_key(AREA, "register"),
               RegisterRequest("d2", WPS["d2"], 0.0).encode()).replies  # fmt: skip
    with m._members_lock:
        m._members["m-2's token"] = ("m-2", "active", 2)
    before = time.monotonic()
    m._handle(("members",))  # back in touch: it steps down, and nobody answers it
    assert m.role == "backup" and m._stale and "d2" not in m._area_core
    assert m._next_catch_up >= before + STALE_RETRY_S, "not asked again at once"
    session.answer = new._snapshot().encode()
    m._next_catch_up = 0.0  # as if STALE_RETRY_S had gone by
    m._handle(("halo", rows(("d1",), 1.0)))
    assert not m._stale and {"d1", "d2"} <= set(m._area_core.export_state()["uids"])


def test_a_member_refuses_an_older_session_and_one_far_ahead_of_its_clock() -> None:
    m, session = member()
    env = EnvRequest(SCENARIO_DOC, "lockstep")
    assert ask(m, "env", keys.area_key(AREA, "env"), AreaEnv(env, EPOCH + 5).encode()).replies
    # A late copy of the replaced session's load must not reset the area.
    late = ask(m, "env", keys.area_key(AREA, "env"), AreaEnv(env, EPOCH).encode())
    assert not late.replies
    assert [ErrorReply.decode(e).code for e in late.errors] == ["stale_session"]
    assert m._epoch == EPOCH + 5
    # Nor may a wrong clock lock the member out of every genuine session after it.
    ahead = int(time.time() * 1000) + 3_600_000
    far = ask(m, "env", keys.area_key(AREA, "env"), AreaEnv(env, ahead).encode())
    assert [ErrorReply.decode(e).code for e in far.errors] == ["invalid"]
    assert "ahead" in ErrorReply.decode(far.errors[0]).message
    assert m._epoch == EPOCH + 5
    assert_member_serves(m, session)
