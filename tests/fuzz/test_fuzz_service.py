"""Fuzz every endpoint of the dev service node, in process, with real decoding.

Each test: ``AATC_FUZZ_CASES`` cases (default 10,000) on one endpoint; every
query answered exactly once with a reply or a clear error (never ``internal``),
no exception out of a handler; afterwards the node still serves a new drone
(register + telemetry -> a command) and every per-drone structure is bounded.
"""

from __future__ import annotations

from fuzzkit import FakeQuery, check_answered, fuzz_each, uid_of
from nodes import (
    MAX_TRACKED,
    WPS,
    ask,
    assert_service_bounded,
    assert_service_serves,
    service_node,
    tel,
    tel_key,
    valid_env,
    valid_register,
    valid_telemetry,
)

from aatc.wire import keys
from aatc.wire.messages import ErrorReply, LockstepIngest, LockstepTick, RegisterRequest

#: Keys a peer could use that do not name the payload's drone (or any).
ODD_KEYS = ("aatc/drone/%ZZ/{k}", "aatc/drone/someone-else/{k}", "aatc/drone/%C3%28/{k}")
#: The same for telemetry, whose key carries the cell.
ODD_TELEMETRY_KEYS = (
    "aatc/t/%ZZ/g/c/p/v/j/0",
    "aatc/t/someone-else/g/c/p/v/j/0",
    "aatc/t/%C3%28/g/c/p/v/j/0",
    "aatc/t/d1/g/c/p/v/j",
    "aatc/t/d1/a/a/a/a/a/a",
)


def _key(kind: str, payload: bytes, i: int) -> str:
    """Mostly the key of the payload's own uid (so decoding goes deep), now and then an odd one."""
    if i % 10 == 9:
        odd = ODD_KEYS if kind == "register" else ODD_TELEMETRY_KEYS
        return odd[(i // 10) % len(odd)].format(k=kind)
    uid = uid_of(payload, "d1")
    return keys.drone_register(uid) if kind == "register" else tel_key(uid, payload)


def _run(endpoint: str, clock: str, valid: list[bytes], body) -> None:
    node, session = service_node(clock)
    # A drone flying while the fuzzing goes on.
    q = ask(node, "register", keys.drone_register("d1"), RegisterRequest("d1", WPS["d1"]).encode())
    assert q.replies
    n, took = fuzz_each(lambda payload, i: body(node, payload, i), valid)
    print(
        f"service {endpoint} ({clock}): {n} cases in {took:.1f} s; served "
        f"{dict(node.served)}, drops {dict(node.drops)}, errors {dict(node.errors)}"
    )
    assert_service_bounded(node)
    assert_service_serves(node, session)
    assert_service_bounded(node)


def _query(kind: str, key_of=None):
    def body(node, payload: bytes, i: int) -> None:
        key = key_of(payload, i) if key_of else {
            "env": keys.ENV, "ingest": keys.LOCKSTEP_INGEST, "tick": keys.LOCKSTEP_TICK,
            "status": keys.STATUS,
        }[kind]  # fmt: skip
        # Now and then a query without any payload at all.
        q = ask(node, kind, key, None if i % 97 == 0 else payload)
        check_answered(q, ErrorReply.decode)

    return body


def _telemetry(node, payload: bytes, i: int) -> None:
    tel(node, _key("telemetry", payload, i), payload)


def test_fuzz_service_telemetry_lockstep() -> None:
    _run("telemetry", "lockstep", valid_telemetry(), _telemetry)


def test_fuzz_service_telemetry_realtime() -> None:
    _run("telemetry", "realtime", valid_telemetry(), _telemetry)


def test_fuzz_service_register() -> None:
    _run("register", "lockstep", valid_register(),
         _query("register", lambda p, i: _key("register", p, i)))  # fmt: skip


def test_fuzz_service_register_realtime_stays_bounded() -> None:
    # Many new uids (the harness derives them by mutation): the cap refuses beyond it.
    _run("register", "realtime", [*valid_register(), *valid_register("d2")],
         _query("register", lambda p, i: _key("register", p, i)))  # fmt: skip


def test_fuzz_service_env() -> None:
    _run("env", "lockstep", valid_env(), _query("env"))


def test_fuzz_service_lockstep_ingest() -> None:
    valid = [LockstepIngest(1, 1.0, (("d1", 1),)).encode(), LockstepIngest(1, 2.0, ()).encode()]
    _run("lockstep ingest", "lockstep", valid, _query("ingest"))


def test_fuzz_service_lockstep_tick() -> None:
    valid = [LockstepTick(1, t).encode() for t in (1.0, 2.0, 30.0)]
    _run("lockstep tick", "lockstep", valid, _query("tick"))


def test_fuzz_service_status() -> None:
    _run("status", "realtime", [b"", b"\x80"], _query("status"))


def test_cap_refuses_registrations_clearly() -> None:
    node, _ = service_node("realtime")
    codes = []
    for i in range(MAX_TRACKED + 5):
        uid = f"u{i}"
        q = ask(node, "register", keys.drone_register(uid),
                RegisterRequest(uid, WPS["d1"]).encode())  # fmt: skip
        codes.append(ErrorReply.decode(q.errors[0]).code if q.errors else "ok")
    assert codes[:MAX_TRACKED] == ["ok"] * MAX_TRACKED
    assert set(codes[MAX_TRACKED:]) == {"full"}
    assert len(node._gate) == MAX_TRACKED


def test_query_object_without_payload_is_answered() -> None:
    node, _ = service_node("lockstep")
    for kind, key in (("register", keys.drone_register("d1")), ("env", keys.ENV),
                      ("ingest", keys.LOCKSTEP_INGEST), ("tick", keys.LOCKSTEP_TICK)):  # fmt: skip
        q = FakeQuery(key, None)
        node._handle(("q", kind, q))
        check_answered(q, ErrorReply.decode)
