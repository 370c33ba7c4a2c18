"""The fast decoders of telemetry and commands decide exactly as the field readers do.

Each case is a message map near a valid one (a field changed to an edge
value, removed, or an unknown one added); it is decoded twice, with the fast
path and with it switched off, and the two outcomes (the message, or the
error code and text) must be the same.
"""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aatc.wire import messages
from aatc.wire.messages import (
    Command,
    Telemetry,
    WireError,
    command_bytes,
    telemetry_bytes,
)

EDGE_VALUES = [
    None, True, False, 0, 1, -1, 2, 3, 2**53, 2**53 + 1, -(2**63), 2**64 - 1, 0.0, -0.0, 1.0,
    2.5, 1e9, 1e9 + 1, 180.0, 180.0001, -180.0, 90.0, 90.5, 1000.0, 1000.5, 100_000.0,
    100_001.0, math.nan, math.inf, -math.inf, "", "d1", "flying", "landed", "bogus", "a\x00b",
    "a\x7fb", "soft\u00adhyphen", "x" * 64, "x" * 65, "é" * 10, [], [1.0], [1.0, 2.0, 3.0],
    [1, 2, 3], [1.0, 2.0, 3.0, 4.0], [True, 2.0, 3.0], [math.nan, 0.0, 0.0], ["1", 2.0, 3.0],
    {"a": 1}, b"raw", "abc",
]  # fmt: skip

TELEMETRY = {"v": 2, "uid": "lt1-7", "seq": 12, "t": 3.5, "pos": [-0.12, 51.5, 80.0],
             "vel": [3.0, -4.0, 0.5], "st": "flying"}  # fmt: skip
COMMAND = {"v": 2, "uid": "lt1-7", "seq": 5, "tick": 3.0, "k": 0, "vel": [3.0, -4.0, 0.5],
           "wp": [-0.1, 51.6, 60.0], "wi": 2, "why": "", "node": "svc-1", "term": 1,
           "ses": 1_700_000_000_000}  # fmt: skip


def _outcome(cls: type, data: bytes, fast: bool, monkeypatch: pytest.MonkeyPatch) -> object:
    with monkeypatch.context() as m:
        if not fast:
            m.setattr(messages, "_telemetry_fast", lambda _obj: None)
            m.setattr(messages, "_command_fast", lambda _obj: None)
        try:
            msg = cls.decode(data)
        except WireError as exc:
            return ("error", exc.code, exc.message)
    # Exact types too: the fast path must hand out floats where the readers do.
    return ("ok", msg, tuple(type(v) for v in msg.__dict__.values()))


@st.composite
def _near(draw: st.DrawFn, base: dict) -> dict:
    obj = dict(base)
    for _ in range(draw(st.integers(0, 3))):
        action = draw(st.sampled_from(["set", "set", "set", "drop", "add", "item"]))
        key = draw(st.sampled_from(sorted(base)))
        if action == "set":
            obj[key] = draw(st.sampled_from(EDGE_VALUES))
        elif action == "drop":
            obj.pop(key, None)
        elif action == "add":
            obj[draw(st.sampled_from(["x", "pos2", "st", "wp", "ses"]))] = 1
        elif isinstance(obj.get(key), list) and obj[key]:
            items = list(obj[key])
            items[draw(st.integers(0, len(items) - 1))] = draw(st.sampled_from(EDGE_VALUES))
            obj[key] = items
    return obj


@pytest.mark.parametrize("cls, base", [(Telemetry, TELEMETRY), (Command, COMMAND)])
def test_the_fast_path_decides_as_the_field_readers(
    cls: type, base: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen = {"ok": 0, "error": 0}

    @settings(max_examples=3000, deadline=None, database=None)
    @given(_near(base))
    def check(obj: dict) -> None:
        data = msgpack.packb(obj, use_bin_type=True)
        fast = _outcome(cls, data, True, monkeypatch)
        slow = _outcome(cls, data, False, monkeypatch)
        assert fast == slow, obj
        seen[fast[0]] += 1

    check()
    # Both outcomes were exercised, not only one of them.
    assert seen["ok"] > 100 and seen["error"] > 100, seen


def test_the_fast_path_is_the_one_taken_for_plain_messages() -> None:
    assert messages._telemetry_fast(dict(TELEMETRY)) is not None
    assert messages._command_fast(dict(COMMAND)) is not None
    # Odd but valid forms are left to the readers.
    assert messages._telemetry_fast({**TELEMETRY, "seq": 12.0}) is None
    assert Telemetry.decode(msgpack.packb({**TELEMETRY, "seq": 12.0})).seq == 12


def test_the_byte_builders_encode_as_the_messages_do() -> None:
    tel = Telemetry("d1", 3, 1.5, (0.1, 51.0, 60.0), (1.0, 2.0, 0.0), "hovering")
    assert telemetry_bytes("d1", 3, 1.5, (0.1, 51.0, 60.0), (1.0, 2.0, 0.0), "hovering") == (
        tel.encode()
    )
    assert Telemetry.decode(tel.encode()) == tel
    for wp, ses in (((0.1, 51.0, 60.0), 7), (None, 0)):
        cmd = Command("d1", 9, 2.0, 2, (0.0, 0.0, 0.0), wp, 0, "hold: why", "svc-1", 3, ses)
        raw = command_bytes("d1", 9, 2.0, 2, (0.0, 0.0, 0.0), wp, 0, "hold: why", "svc-1", 3, ses)
        assert raw == cmd.encode()
        assert Command.decode(raw) == cmd
