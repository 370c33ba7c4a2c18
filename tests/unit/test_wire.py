"""The wire protocol: key expressions, message round trips, validation, seq filter."""

from __future__ import annotations

import contextlib
import math

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from aatc.wire import keys
from aatc.wire.messages import (
    MAX_BYTES,
    SCHEMA_VERSION,
    AirspaceReply,
    AirspaceRequest,
    ClockTick,
    Command,
    EnvReply,
    EnvRequest,
    ErrorReply,
    IngestReply,
    LockstepIngest,
    LockstepTick,
    RegisterReply,
    RegisterRequest,
    StatusReply,
    Telemetry,
    TickReply,
    WireError,
)
from aatc.wire.seq import SeqFilter

ALL = (Telemetry, RegisterRequest, RegisterReply, Command, EnvRequest, EnvReply, LockstepIngest,
       IngestReply, LockstepTick, TickReply, ClockTick, StatusReply, ErrorReply,
       AirspaceRequest, AirspaceReply)  # fmt: skip


def _p(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _tel(**over: object) -> bytes:
    base = {"v": 2, "uid": "d1", "seq": 3, "t": 2.5, "pos": [-0.13, 51.5, 60.0],
            "vel": [1.0, -2.0, 0.5], "st": "flying"}  # fmt: skip
    return _p({**base, **over})


# --- keys -----------------------------------------------------------------------


def test_keys_are_under_one_prefix_and_name_the_drone() -> None:
    assert keys.drone_telemetry("d1", "gcpvj0") == "aatc/t/d1/g/c/p/v/j/0"
    assert keys.drone_command("d1") == "aatc/drone/d1/command"
    assert keys.drone_register("d1") == "aatc/drone/d1/register"
    svc = (keys.ENV, keys.LOCKSTEP_INGEST, keys.LOCKSTEP_TICK, keys.STATUS, keys.CLOCK_TICK)
    for k in (*svc, keys.AIRSPACE):
        assert k.startswith(keys.PREFIX + "/svc/")
    assert keys.uid_from_key("aatc/t/d1/g/c/p/v/j/0") == "d1"
    assert keys.parse_telemetry_key("aatc/t/d1/g/c/p/v/j/0") == ("d1", "gcpvj0")
    assert keys.uid_from_key("aatc/svc/env") is None
    with pytest.raises(ValueError):
        keys.uid_chunk("")


@settings(database=None)  # no example database left in the work tree
@given(st.text(min_size=1, max_size=64))
def test_any_uid_makes_a_legal_key_chunk_and_comes_back(uid: str) -> None:
    chunk = keys.uid_chunk(uid)
    assert chunk and not set(chunk) & set("/*$?#")
    assert keys.uid_from_key(keys.drone_telemetry(uid, "u10hb7")) == uid


def test_a_telemetry_key_carries_the_cell_of_its_position_and_odd_ones_name_nobody() -> None:
    # Big Ben: the cell chars are one chunk each, after the uid.
    key = keys.drone_telemetry_at("d 1", -0.1246, 51.5007)
    assert key == "aatc/t/d%201/g/c/p/u/v/p"
    assert keys.parse_telemetry_key(key) == ("d 1", "gcpuvp")
    # Subscriptions: a cell of any precision up to the key's covers every drone in it.
    assert keys.telemetry_in_cell("gcpuv") == "aatc/t/*/g/c/p/u/v/*"
    assert keys.telemetry_in_cell("gcpuvp") == "aatc/t/*/g/c/p/u/v/p"
    z = zenoh.KeyExpr
    assert z(keys.telemetry_in_cell("gcpu")).includes(z(key))
    assert not z(keys.telemetry_in_cell("gcpv")).includes(z(key))
    assert z(keys.DRONE_TELEMETRY_ALL).includes(z(key))
    assert z(keys.drone_telemetry_of("d%201")).includes(z(key))
    assert not z(keys.drone_telemetry_of("d1")).includes(z(key))
    for odd in (
        "aatc/t/d1/g/c/p/u/v",
        "aatc/t/d1/g/c/p/u/v/a",
        "aatc/t/d1/gc/p/u/v/p/q",
        "aatc/t//g/c/p/u/v/p",
        "aatc/t/%C3%28/g/c/p/u/v/p",
        "aatc/drone/d1/telemetry",
    ):
        assert keys.parse_telemetry_key(odd) is None, odd
    with pytest.raises(ValueError):
        keys.drone_telemetry("d1", "gcpu")
    with pytest.raises(ValueError):
        keys.telemetry_in_cell("gcpuvpq")


# --- round trips ------------------------------------------------------------------


def test_every_message_round_trips_exactly() -> None:
    wps = np.array([[-0.13, 51.5, 60.0], [-0.12, 51.51, 70.0]])
    cases = [
        Telemetry("d 1/x", 7, 12.0, (-0.13, 51.5, 60.0), (1.0, 2.0, 0.1), "manual"),
        RegisterRequest("d1", wps, 3.0, 6.0, 3.0),
        RegisterReply("d1", True, "ok", "", wps, 123.4, [{"t": 1.0, "type": "route"}]),
        Command("d1", 2, 5.0, 0, (1.0, 0.5, 0.0), (-0.12, 51.51, 70.0), 1, "", "svc-1", 4),
        Command("d1", 3, 6.0, 2, (0.0, 0.0, 0.0), None, 0, "no route: leg 0", "svc-1", 4),
        EnvRequest({"name": "x", "timeLimit": 10, "drones": []}, "realtime", {"repulsion": 2.0}),
        EnvReply(3, "Demo", "lockstep", "svc-1", 1),
        LockstepIngest(3, 5.0, (("d1", 4), ("d2", 9))),
        IngestReply(5.0, 1, (("d2", "out-of-order telemetry"),)),
        LockstepTick(3, 5.0),
        TickReply(5.0, (("d1", 5),), [{"t": 5.0, "type": "land", "uid": "d1"}]),
        ClockTick(17.0, "svc-1", 2),
        StatusReply(
            "svc-1",
            1,
            "lockstep",
            "Demo",
            3,
            5.0,
            {"active": 2},
            {"malformed": 1},
            {"session": 2},
            {"ticks": 5},
        ),
        ErrorReply("invalid", "telemetry.pos[1]: must be ..."),
        AirspaceRequest("add", "z 1", RING, 10.0, 120.0, 5.0, 60.0, 3),
        AirspaceRequest("add", "z1", RING),
        AirspaceRequest("remove", "z1"),
        AirspaceReply("add", "z1", ("z0", "z1"), ("z1",), 12.0),
        # A cluster's: the areas that took it, and those that did not with why.
        AirspaceReply("add", "z1", ("z1",), ("z1",), 3.0, ("a1", "a2"), (("a3", "not_ready"),)),
    ]
    for msg in cases:
        back = type(msg).decode(msg.encode())
        for name in msg.__dataclass_fields__:
            a, b = getattr(msg, name), getattr(back, name)
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            else:
                assert a == b, (type(msg).__name__, name)
    assert {type(m) for m in cases} == set(ALL)


RING = np.array([[-0.13, 51.5], [-0.12, 51.5], [-0.12, 51.51], [-0.13, 51.5]])


@pytest.mark.parametrize(
    ("obj", "code", "names"),
    [
        ({"op": "add", "id": "z1"}, "invalid", "missing field(s) poly"),
        ({"op": "move", "id": "z1", "poly": RING.tolist()}, "invalid", "airspace.op"),
        ({"op": "add", "id": "", "poly": RING.tolist()}, "invalid", "airspace.id"),
        ({"op": "add", "id": "z1", "poly": RING[:3].tolist()}, "invalid", "airspace.poly"),
        ({"op": "add", "id": "z1", "poly": [*RING[:2].tolist(), [-0.1, 95.0], RING[0].tolist()]},
         "invalid", "airspace.poly[2][1]"),
        ({"op": "add", "id": "z1", "poly": [[1.0, 2.0, 3.0], *RING[1:].tolist()]},
         "invalid", "airspace.poly[0]"),
        ({"op": "add", "id": "z1", "poly": RING.tolist(), "hi": math.nan}, "invalid",
         "airspace.hi"),
        ({"op": "add", "id": "z1", "poly": RING.tolist(), "t0": -1.0}, "invalid", "airspace.t0"),
        ({"op": "add", "id": "z1", "poly": RING.tolist(), "color": "red"}, "invalid", "color"),
        ({"op": "remove", "id": "z1", "poly": RING.tolist()}, "invalid", "only the id"),
    ],
)  # fmt: skip
def test_bad_airspace_requests_are_refused_naming_the_field(
    obj: dict, code: str, names: str
) -> None:
    with pytest.raises(WireError) as exc:
        AirspaceRequest.decode(_p({"v": 2, **obj}))
    assert exc.value.code == code and names in exc.value.message


def test_numpy_values_in_events_are_sent_as_plain_numbers() -> None:
    rep = TickReply(1.0, (), [{"t": np.float64(1.0), "n": np.int64(3), "xs": np.arange(2)}])
    assert TickReply.decode(rep.encode()).events == [{"t": 1.0, "n": 3, "xs": [0, 1]}]


# --- validation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("payload", "code", "names"),
    [
        (b"", "malformed", "empty"),
        (b"\xc1", "malformed", "malformed msgpack"),
        (_tel() + b"\x00", "malformed", "malformed msgpack"),
        (_p([1, 2]), "malformed", "expected a msgpack map"),
        (_p({1: 2}), "malformed", "malformed msgpack"),
        (_tel(v=1), "version", "telemetry.v"),
        (_tel(v=True), "version", "telemetry.v"),
        (_tel(extra=1), "invalid", "unknown field(s) extra"),
        (_p({"v": 2, "uid": "d1"}), "invalid", "missing field(s) seq, t, pos, vel"),
        (_tel(uid=""), "invalid", "telemetry.uid"),
        (_tel(uid="a\nb"), "invalid", "telemetry.uid"),
        (_tel(uid="x" * 65), "invalid", "telemetry.uid"),
        (_tel(uid=7), "invalid", "telemetry.uid"),
        (_tel(seq=0), "invalid", "telemetry.seq"),
        (_tel(seq=1.5), "invalid", "telemetry.seq"),
        (_tel(seq=True), "invalid", "telemetry.seq"),
        (_tel(t=math.nan), "invalid", "telemetry.t"),
        (_tel(t=-1.0), "invalid", "telemetry.t"),
        (_tel(pos=[0.0, math.nan, 1.0]), "invalid", "telemetry.pos[1]"),
        (_tel(pos=[math.inf, 0.0, 1.0]), "invalid", "telemetry.pos[0]"),
        (_tel(pos=[181.0, 0.0, 1.0]), "invalid", "telemetry.pos[0]"),
        (_tel(pos=[0.0, 0.0]), "invalid", "telemetry.pos"),
        (_tel(pos="here"), "invalid", "telemetry.pos"),
        (_tel(pos=[0.0, 0.0, "up"]), "invalid", "telemetry.pos[2]"),
        (_tel(vel=[0.0, -math.inf, 0.0]), "invalid", "telemetry.vel[1]"),
        (_tel(vel=[0.0, 0.0, 5000.0]), "invalid", "telemetry.vel[2]"),
        (_tel(st="dancing"), "invalid", "telemetry.st"),
        (_tel(pad="x" * MAX_BYTES["telemetry"]), "too_large", "1024-byte limit"),
    ],
)
def test_bad_telemetry_is_refused_naming_the_field(payload: bytes, code: str, names: str) -> None:
    with pytest.raises(WireError) as err:
        Telemetry.decode(payload)
    assert err.value.code == code
    assert names in err.value.message


def test_integral_floats_and_ints_are_accepted_where_they_make_sense() -> None:
    msg = Telemetry.decode(_tel(seq=4.0, pos=[0, 51, 60], t=3))
    assert msg.seq == 4 and msg.pos == (0.0, 51.0, 60.0) and msg.t == 3.0


def test_registration_waypoints_are_checked_row_by_row() -> None:
    good = [[-0.13, 51.5, 60.0], [-0.12, 51.51, 70.0]]
    assert RegisterRequest.decode(_p({"v": 2, "uid": "d1", "wps": good})).waypoints.shape == (2, 3)
    for wps, where in [
        ([good[0]], "register.wps"),
        ([good[0], [-0.12, math.nan, 1.0]], "register.wps[1][1]"),
        ([good[0], [-0.12, 51.0, True]], "register.wps[1][2]"),
        ([good[0], [-0.12, 51.0]], "register.wps[1]"),
        ([good[0]] * 1001, "register.wps"),
    ]:
        with pytest.raises(WireError) as err:
            RegisterRequest.decode(_p({"v": 2, "uid": "d1", "wps": wps}))
        assert where in err.value.message, err.value.message
    with pytest.raises(WireError, match=r"register\.lim\.vmax"):
        RegisterRequest.decode(_p({"v": 2, "uid": "d1", "wps": good, "lim": {"vmax": -1}}))
    with pytest.raises(WireError, match="unknown field"):
        RegisterRequest.decode(_p({"v": 2, "uid": "d1", "wps": good, "lim": {"jerk": 1}}))


def test_command_kind_and_environment_clock_are_closed_sets() -> None:
    cmd = Command("d1", 1, 1.0, 0, (0.0, 0.0, 0.0), None, 0, "", "svc-1", 1)
    raw = msgpack.unpackb(cmd.encode())
    with pytest.raises(WireError, match=r"command\.k"):
        Command.decode(_p({**raw, "k": 3}))
    with pytest.raises(WireError, match=r"env\.clock"):
        EnvRequest.decode(_p({"v": 2, "scn": {}, "clock": "sundial"}))
    with pytest.raises(WireError, match=r"lockstep_ingest\.exp\[0\]\[1\]"):
        LockstepIngest.decode(_p({"v": 2, "sess": 1, "t": 1.0, "exp": [["d1", -1]]}))


@settings(max_examples=300, deadline=None, database=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_escape_as_anything_but_wire_errors(data: bytes) -> None:
    for cls in ALL:
        with contextlib.suppress(WireError):
            cls.decode(data)


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=4),
    max_leaves=12,
)  # fmt: skip


@settings(max_examples=300, deadline=None, database=None)
@given(
    st.dictionaries(
        st.sampled_from(["v", "uid", "seq", "t", "pos", "vel", "st", "wps", "k", "sess", "exp"]),
        _json,
    )
)
def test_random_maps_are_refused_or_valid_never_a_crash(obj: dict) -> None:
    obj = {**obj, "v": SCHEMA_VERSION}
    data = _p(obj)
    for cls in ALL:
        try:
            msg = cls.decode(data)
        except WireError as exc:
            assert exc.message
            continue
        if isinstance(msg, Telemetry):  # whatever passes is within the documented ranges
            assert all(math.isfinite(x) for x in (*msg.pos, *msg.vel, msg.t)) and msg.seq >= 1


# --- seq --------------------------------------------------------------------------------


def test_seq_filter_drops_replays_and_out_of_order_and_advances_only_on_accept() -> None:
    f = SeqFilter()
    assert f.check("d1", 5) is None
    assert f.last("d1") == 0  # checking is not accepting
    f.accept("d1", 5)
    assert f.check("d1", 5) == "replayed_seq"
    assert f.check("d1", 4) == "out_of_order_seq"
    assert f.check("d1", 9) is None  # gaps are fine
    assert f.check("d2", 1) is None  # per drone
    f.reset("d1")
    assert f.check("d1", 1) is None
