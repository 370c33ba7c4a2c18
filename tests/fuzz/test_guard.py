"""The admission rules (``aatc.wire.guard``) alone, and as the nodes apply them."""

from __future__ import annotations

import json

import pytest
from fuzzkit import FakeQuery
from nodes import START, WPS, ask, commands_for, frontend, service_node, tel

from aatc.wire import keys
from aatc.wire.guard import SILENT_EXPIRY_S, DroneGuard, DropLog, TokenBucket
from aatc.wire.messages import ErrorReply, RegisterRequest, StatusReply, Telemetry

P = tuple(float(x) for x in START)


def _key(uid: str, pos: tuple[float, ...] = P) -> str:
    """The telemetry key of ``uid`` reporting from ``pos``."""
    return keys.drone_telemetry_at(uid, pos[0], pos[1])


def test_token_bucket_allows_the_burst_then_the_rate() -> None:
    b = TokenBucket(5.0, 10.0, 0.0)
    assert sum(b.take(0.0) for _ in range(50)) == 10
    assert sum(b.take(1.0) for _ in range(50)) == 5
    assert not b.take(0.5)  # a clock that went back refills nothing


def test_drop_log_says_once_per_period_with_the_count() -> None:
    log = DropLog(5.0)
    assert log.note("x", 0.0) == 1
    assert [log.note("x", t) for t in (1.0, 2.0)] == [None, None]
    assert log.note("x", 6.0) == 3 and log.note("y", 6.0) == 1


def test_guard_tracks_expires_and_bounds() -> None:
    g = DroneGuard(max_tracked=2, max_register_buckets=3)
    assert g.admit_telemetry("a", 0.0) == "unknown_uid" and len(g) == 0
    assert g.track("a", 0.0) and g.track("b", 0.0) and not g.track("c", 0.0)
    assert g.admit_register("c", 0.0)[0] == "full"
    assert g.admit_register("a", 0.0) is None  # re-registering a tracked drone is fine
    for i in range(10):
        g.admit_register(f"r{i}", 0.0)
    assert g.sizes()["register_buckets"] == 3
    assert sum(g.admit_telemetry("a", 0.0) is None for _ in range(20)) == 10
    assert g.admit_telemetry("a", 0.0) == "rate_limited"
    assert g.admit_telemetry("a", 0.0, limit=False) is None
    g.seen("a", 5.0, 0.0)
    g.seen("b", 100.0, 10.0)
    assert g.expire(SILENT_EXPIRY_S + 1.0) == ["a"] and "b" in g
    g.track("c", 0.0)  # never heard from: waits on its pad, not expired
    assert g.expire(10 * SILENT_EXPIRY_S) == ["b"] and "c" in g


def test_guard_learns_each_drones_clock_and_bounds_the_drift() -> None:
    g = DroneGuard(max_drift_s=5.0)
    g.track("a", 0.0)
    assert g.check_time("a", 1000.0, 2.0) is None  # the first report sets the offset
    g.seen("a", 1000.0, 2.0)
    assert g.check_time("a", 1010.0, 10.0) is None
    assert g.check_time("a", 1001.0, 12.0)[0] == "stale_time"
    assert g.check_time("a", 1020.0, 12.0)[0] == "future_time"


def test_guard_new_drones_share_one_bucket() -> None:
    g = DroneGuard(new_rate_per_s=1.0, new_burst=3.0)
    got = [g.admit_telemetry(f"u{i}", 0.0, new=True) for i in range(5)]
    assert got == [None, None, None, "new_drones_limited", "new_drones_limited"]
    assert len(g) == 0  # admitting allocates nothing


@pytest.mark.parametrize("clock", ["realtime"])
def test_service_node_rate_limits_and_counts_by_reason(clock: str) -> None:
    node, _ = service_node(clock, guard=DroneGuard())
    q = ask(node, "register", keys.drone_register("d1"), RegisterRequest("d1", WPS["d1"]).encode())
    assert q.replies
    key = _key("d1")
    for seq in range(1, 101):
        tel(node, key, Telemetry("d1", seq, node._now(), P, (0.0, 0.0, 0.0)).encode())
    tel(node, _key("nobody"), b"junk")
    st = node._status()
    assert st.served["telemetry"] == 10 and st.drops["rate_limited"] == 90
    assert st.drops["unknown_uid"] == 1


def test_service_node_rejects_reports_off_the_drones_clock() -> None:
    node, _ = service_node("realtime", guard=DroneGuard())
    ask(node, "register", keys.drone_register("d1"), RegisterRequest("d1", WPS["d1"]).encode())
    key = _key("d1")
    tel(node, key, Telemetry("d1", 1, 500.0, P, (0.0, 0.0, 0.0)).encode())
    tel(node, key, Telemetry("d1", 2, 490.0, P, (0.0, 0.0, 0.0)).encode())  # 10 s old
    tel(node, key, Telemetry("d1", 3, 520.0, P, (0.0, 0.0, 0.0)).encode())  # 20 s ahead
    tel(node, key, Telemetry("d1", 4, 501.0, P, (0.0, 0.0, 0.0)).encode())
    st = node._status()
    assert st.drops == {"stale_time": 1, "future_time": 1} and st.served["telemetry"] == 2


def test_service_node_forgets_silent_drones_and_frees_their_state() -> None:
    node, session = service_node("realtime", guard=DroneGuard())
    for uid in ("d1", "d2"):
        ask(node, "register", keys.drone_register(uid), RegisterRequest(uid, WPS[uid]).encode())
    tel(
        node,
        _key("d1"),
        Telemetry("d1", 1, 0.0, P, (0.0,) * 3).encode(),
    )
    node._realtime_tick()
    assert node.state_sizes()["tracked"] == node.state_sizes()["area_rows"] == 2
    # No sooner than the core declares a drone lost (it could come back until then).
    expiry = max(SILENT_EXPIRY_S, node._area.config.lost_after_s)
    assert node._gate.guard.expiry_s == expiry
    node._t0 -= expiry + 1.0  # the service clock jumps on: d1 fell silent
    node._next_expiry_s = 0.0
    p2 = tuple(float(x) for x in WPS["d2"][0])
    tel(
        node,
        _key("d2", p2),
        Telemetry("d2", 1, 0.0, p2, (0.0,) * 3).encode(),
    )
    node._realtime_tick()
    sizes = node.state_sizes()
    # d1 is forgotten with all its state, its row in the core too (it was lost by then);
    # d2, which had not taken off yet, stays.
    assert sizes["tracked"] == sizes["seq"] == sizes["rt_phase"] == sizes["cmd_keys"] == 1
    assert sizes["area_rows"] == 1
    assert node.served["expired"] == 1 and "d1" not in node._gate
    # Forgotten: its reports are now an unknown drone's, until it registers again.
    tel(
        node,
        _key("d1"),
        Telemetry("d1", 2, 40.0, P, (0.0,) * 3).encode(),
    )
    assert node._status().drops["unknown_uid"] == 1
    q = ask(node, "register", keys.drone_register("d1"), RegisterRequest("d1", WPS["d1"]).encode())
    assert q.replies, [ErrorReply.decode(e) for e in q.errors]
    # Its commands go on from above the last one it had.
    before = max(c.seq for c in commands_for(session, "d1"))
    tel(
        node,
        _key("d1"),
        Telemetry("d1", 1, 50.0, P, (0.0,) * 3).encode(),
    )
    node._realtime_tick()
    assert commands_for(session, "d1")[-1].seq > before


def test_service_register_rate_limit_answers_clearly() -> None:
    node, _ = service_node("realtime", guard=DroneGuard())
    codes = []
    for _ in range(8):
        q = ask(node, "register", keys.drone_register("d1"),
                RegisterRequest("d1", WPS["d1"]).encode())  # fmt: skip
        codes.append(ErrorReply.decode(q.errors[0]) if q.errors else None)
    assert codes[0] is None
    assert [c.code for c in codes[1:5]] == ["refused"] * 4  # already flying
    assert all(c.code == "rate_limited" and "d1" in c.message for c in codes[5:])


def test_frontend_limits_and_expires_drones() -> None:
    fe, _ = frontend("realtime")
    fe._gate.guard = DroneGuard()
    now = fe._service_time()
    key = _key("d1")
    for seq in range(1, 31):
        tel(fe, key, Telemetry("d1", seq, now, P, (0.0,) * 3).encode())
    q = FakeQuery(keys.STATUS, b"")
    fe._handle(("q", "status", q))
    st = StatusReply.decode(q.replies[0])
    assert st.served["telemetry"] == 10 and st.drops["rate_limited"] == 20
    fe._epoch -= int((SILENT_EXPIRY_S + 1.0) * 1000)  # the session clock jumps on
    fe._expire()
    assert fe.state_sizes()["tracked"] == fe.state_sizes()["latest"] == 0
    assert fe.served["expired"] == 1


def test_real_time_frontends_share_the_drones_and_lockstep_ones_keep_all() -> None:
    fe, _ = frontend("realtime")
    uids = [f"d{i}" for i in range(40)]

    def report_all(seq: int) -> None:
        now = fe._service_time()
        for uid in uids:
            tel(
                fe,
                _key(uid),
                Telemetry(uid, seq, now, P, (0.0,) * 3).encode(),
            )

    with fe._view_lock:
        fe._frontends, fe._serves = {"fe-1", "fe-2"}, {}
    report_all(1)
    mine = {u for u in uids if fe._fans_out(u)}
    assert 0 < len(mine) < len(uids)  # rendezvous hashing splits them
    # Only its own drones are decoded and tracked here; the others are left to fe-2.
    assert set(fe._latest) == mine and fe.state_sizes()["tracked"] == len(mine)
    assert set(fe._rt_pending) == mine
    q = FakeQuery(keys.STATUS, b"")
    fe._handle(("q", "status", q))
    st = StatusReply.decode(q.replies[0])
    assert st.served["elsewhere"] == len(uids) - len(mine) and not st.drops
    # fe-2 dies: fe-1 takes every drone from its next report.
    with fe._view_lock:
        fe._frontends, fe._serves = {"fe-1"}, {}
    report_all(2)
    assert set(fe._latest) == set(uids)
    # fe-2 is back, and every drone falls silent here: those fe-2 serves again were
    # handed over, not lost, and only the others are logged as silent.
    with fe._view_lock:
        fe._frontends, fe._serves = {"fe-1", "fe-2"}, {}
    fe._epoch -= int((SILENT_EXPIRY_S + 1.0) * 1000)
    fe._expire()
    assert fe.served["handed_over"] == len(uids) - len(mine)
    assert fe.served["expired"] == len(mine)
    # Lockstep: the bench may ask any frontend to ingest every drone, so each keeps all.
    fe, _ = frontend("lockstep")
    with fe._view_lock:
        fe._frontends, fe._serves = {"fe-1", "fe-2"}, {}
    for uid in uids:
        tel(
            fe,
            _key(uid),
            Telemetry(uid, 1, 1.0, P, (0.0,) * 3).encode(),
        )
    assert set(fe._latest) == set(uids)


def test_frontend_drops_bad_session_announcements() -> None:
    fe, _ = frontend("lockstep")
    epoch = fe._epoch
    for bad in (b"[" * 100_000, b'{"ep": 1e400, "clock": "realtime"}', b'{"ep": -5, "clock": "x"}',
                json.dumps({"ep": 2**60, "clock": "realtime"}).encode(), b"\xff"):  # fmt: skip
        fe._on_session(bad)
    assert fe.drops["bad_session"] == 5 and fe._epoch == epoch
