"""In-process fuzzing of the nodes' own handlers, with real decoding.

A node is built on a ``FakeSession`` (every Zenoh call it makes, recorded, no
network) with its worker threads off, and the tests call its handler
functions directly with what a peer could send: random bytes, random msgpack
values and *mutated* valid messages (one field changed, removed, added or
retyped; truncated; one bit flipped).

Case counts: ``AATC_FUZZ_CASES`` per endpoint (default 10,000).  Drawing
every payload through Hypothesis costs about a millisecond each, too slow
for 10,000 cases on each of some 25 endpoints in a few minutes: so each
Hypothesis example is a batch of ``BATCH`` cases, ``DRAWN`` of them drawn by
Hypothesis itself and the rest derived from them and from the valid messages
by a seeded mutator (``derive``; the seed is drawn too, so the whole run is
reproducible with ``derandomize``).  An endpoint runs ``cases / BATCH``
examples.
"""

from __future__ import annotations

import math
import os
import random
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import msgpack
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

#: Cases per endpoint (``AATC_FUZZ_CASES``); the CI target is 10,000.
CASES = int(os.environ.get("AATC_FUZZ_CASES", "10000"))
#: Payloads per hypothesis example, and how many of them Hypothesis draws itself.
BATCH = 20
DRAWN = 4
EXAMPLES = max(1, math.ceil(CASES / BATCH))


def fuzz_settings(cases: int = CASES) -> settings:
    """Fixed seed (``derandomize``), no deadline, no example database: reproducible in CI."""
    return settings(
        max_examples=max(1, math.ceil(cases / BATCH)),
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )


def fuzz_each(
    handle: Callable[[Any, int], None],
    valid: Sequence[bytes] = (),
    strategy: st.SearchStrategy[Any] | None = None,
) -> tuple[int, float]:
    """Call ``handle(case, i)`` on each case of fuzzed batches (``batches(valid)``, or
    ``strategy``'s) until ``CASES`` are reached; returns (cases, seconds).  Asserts the count."""
    n = [0]
    started = time.perf_counter()

    @fuzz_settings()
    @given(strategy if strategy is not None else batches(valid))
    def run(batch: list[Any]) -> None:
        for case in batch:
            handle(case, n[0])
            n[0] += 1

    run()
    assert n[0] >= CASES, n[0]
    return n[0], time.perf_counter() - started


# --- a Zenoh session that records ---------------------------------------------------


class FakePayload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class FakeQuery:
    """A query as a queryable callback gets it; remembers its answers."""

    def __init__(self, key: str, payload: bytes | None) -> None:
        self.key_expr = key
        self.payload = None if payload is None else FakePayload(payload)
        self.replies: list[bytes] = []
        self.errors: list[bytes] = []
        self.closed = False

    def reply(self, key: Any, data: bytes) -> None:
        assert not self.closed, "reply after the query was finalised"
        self.replies.append(bytes(data))

    def reply_err(self, data: bytes) -> None:
        assert not self.closed, "reply after the query was finalised"
        self.errors.append(bytes(data))

    def __enter__(self) -> FakeQuery:
        return self

    def __exit__(self, *_: object) -> None:
        self.closed = True

    @property
    def answered(self) -> int:
        return len(self.replies) + len(self.errors)


class FakeSample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.payload = FakePayload(payload)
        self.kind = zenoh.SampleKind.PUT


class _Entity:
    def __init__(self, session: FakeSession, key: str) -> None:
        self.session, self.key = session, str(key)
        self.undeclared = False

    def undeclare(self) -> None:
        self.undeclared = True

    def put(self, payload: bytes, **_: Any) -> None:
        self.session.put(self.key, payload)

    def try_recv(self) -> Any:
        return None  # a subscriber's ring: the fuzzers hand samples to the node themselves


class _Replies:
    """A ``get`` nobody answers: the frontends' member queries end at once."""

    def recv(self) -> Any:
        raise zenoh.ZError("no replies")

    def try_recv(self) -> Any:
        raise zenoh.ZError("no replies")

    def __iter__(self) -> Iterator[Any]:
        return iter(())


class _Liveliness:
    def __init__(self, session: FakeSession) -> None:
        self.session = session

    def declare_token(self, key: str) -> _Entity:
        return _Entity(self.session, key)

    def declare_subscriber(self, key: str, *_: Any, **__: Any) -> _Entity:
        return _Entity(self.session, key)

    def get(self, *_: Any, **__: Any) -> _Replies:
        return _Replies()


class FakeSession:
    """The Zenoh calls the nodes make; puts are kept (the latest ``keep`` of them)."""

    def __init__(self, keep: int = 10_000) -> None:
        self.puts: deque[tuple[str, bytes]] = deque(maxlen=keep)
        self.gets: int = 0
        self.publishers: list[_Entity] = []

    def declare_publisher(self, key: str, **_: Any) -> _Entity:
        pub = _Entity(self, key)
        self.publishers.append(pub)
        return pub

    def declare_subscriber(self, key: str, *_: Any, **__: Any) -> _Entity:
        return _Entity(self, key)

    def declare_queryable(self, key: str, *_: Any, **__: Any) -> _Entity:
        return _Entity(self, key)

    def liveliness(self) -> _Liveliness:
        return _Liveliness(self)

    def put(self, key: Any, payload: bytes, **_: Any) -> None:
        self.puts.append((str(key), bytes(payload)))

    def get(self, *_: Any, handler: Any = None, **__: Any) -> _Replies:
        """No one answers: a query with a callback handler is over at once (its drop)."""
        self.gets += 1
        if handler is not None and getattr(handler, "drop", None) is not None:
            handler.drop()
        return _Replies()

    def puts_on(self, key: str) -> list[bytes]:
        return [p for k, p in self.puts if k == key]


# --- strategies -----------------------------------------------------------------------

_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
    | st.binary(max_size=12)
)
#: Any msgpack value: scalars, arrays and maps, nested a few levels.
values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.text(max_size=6) | st.integers(-5, 5), inner, max_size=4)
    ),
    max_leaves=8,
)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _unpack(raw: bytes) -> Any:
    return msgpack.unpackb(raw, raw=False, strict_map_key=False)


MUTATIONS = ("set", "remove", "add", "retype", "nested", "truncate", "flip", "scale")


@st.composite
def mutated(draw: st.DrawFn, valid: Sequence[bytes]) -> bytes:
    """A valid message with one thing wrong (or, now and then, still valid)."""
    raw = draw(st.sampled_from(valid))
    how = draw(st.sampled_from(MUTATIONS))
    if not raw:
        return raw
    if how == "truncate":
        return raw[: draw(st.integers(0, max(len(raw) - 1, 0)))]
    if how == "flip":
        bit = draw(st.integers(0, len(raw) * 8 - 1))
        out = bytearray(raw)
        out[bit // 8] ^= 1 << (bit % 8)
        return bytes(out)
    try:
        doc = _unpack(raw)
    except Exception:
        return raw
    if not isinstance(doc, dict) or not doc:
        return raw
    key = draw(st.sampled_from(sorted(doc, key=str)))
    if how == "remove":
        del doc[key]
    elif how == "add":
        doc[draw(st.text(max_size=6))] = draw(values)
    elif how == "set":
        doc[key] = draw(values)
    elif how == "retype":
        v = doc[key]
        doc[key] = draw(
            st.sampled_from([str(v), [v], {"x": v}, None, True, float("nan"), -1, 2**63])
        )
    elif how == "scale":
        doc[key] = _scale(doc[key], draw(st.sampled_from([-1.0, 0.0, 1e-9, 1e9, 1e300])))
    else:  # nested: one element inside an array or map field
        v = doc[key]
        if isinstance(v, list) and v:
            i = draw(st.integers(0, len(v) - 1))
            v[i] = draw(values | st.builds(_scale, st.just(v[i]), st.floats()))
        elif isinstance(v, dict) and v:
            k = draw(st.sampled_from(sorted(v, key=str)))
            v[k] = draw(values)
        else:
            doc[key] = draw(values)
    try:
        return pack(doc)
    except (OverflowError, ValueError, TypeError):
        return raw


def _scale(v: Any, f: float) -> Any:
    if isinstance(v, bool):
        return v
    if isinstance(v, int | float):
        try:
            return v * f
        except OverflowError:
            return math.inf
    if isinstance(v, list):
        return [_scale(x, f) for x in v]
    return v


def payloads(valid: Sequence[bytes]) -> st.SearchStrategy[bytes]:
    """Random bytes, random msgpack values, mutated valid messages (half of all)."""
    return st.one_of(
        st.binary(max_size=256),
        values.map(pack),
        mutated(valid),
        mutated(valid),
        st.sampled_from(valid),
    )


@st.composite
def batches(draw: st.DrawFn, valid: Sequence[bytes]) -> list[bytes]:
    """``BATCH`` cases: ``DRAWN`` drawn by Hypothesis, the rest derived with its seed."""
    drawn = draw(st.lists(payloads(valid), min_size=DRAWN, max_size=DRAWN))
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    pool = [*valid, *drawn]
    return drawn + [derive(rng, valid, pool) for _ in range(BATCH - DRAWN)]


def _rand_value(rng: random.Random, depth: int = 0) -> Any:
    r = rng.random()
    if depth < 3 and r < 0.15:
        return [_rand_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    if depth < 3 and r < 0.25:
        return {
            rng.choice(["", "v", "uid", "t", "x", "seq", "pos", "é"]): _rand_value(rng, depth + 1)
            for _ in range(rng.randint(0, 4))
        }
    return rng.choice(
        [
            None, True, False, 0, -1, 1, 2**53, 2**63, -(2**63), 2**64 - 1, 0.5, -0.0,
            math.nan, math.inf, -math.inf, 1e308, 5e-324, "", "x", "d1", "\x00", "/*?#$",
            "é" * 70, b"", b"\xff", rng.random() * 10 ** rng.randint(-3, 12),
            rng.randint(-(10**6), 10**6),
        ]
    )  # fmt: skip


def derive(rng: random.Random, valid: Sequence[bytes], pool: Sequence[bytes]) -> bytes:
    """A fast mutation: random bytes, a random value, or a valid message changed once."""
    r = rng.random()
    if r < 0.1:
        return rng.randbytes(rng.randint(0, 200))
    if r < 0.2:
        try:
            return pack(_rand_value(rng))
        except (OverflowError, ValueError, TypeError):
            return b""
    raw = rng.choice(pool if r < 0.4 else valid)
    how = rng.choice(MUTATIONS)
    if how == "truncate" or not raw:
        return raw[: rng.randint(0, max(len(raw) - 1, 0))]
    if how == "flip":
        out = bytearray(raw)
        for _ in range(rng.randint(1, 3)):
            bit = rng.randrange(len(out) * 8)
            out[bit // 8] ^= 1 << (bit % 8)
        return bytes(out)
    try:
        doc = _unpack(raw)
    except Exception:
        return raw
    if not isinstance(doc, dict) or not doc:
        return raw
    key = rng.choice(list(doc))
    if how == "remove":
        del doc[key]
    elif how == "add":
        doc[rng.choice(["zz", "", "V", f"{key}_"])] = _rand_value(rng)
    elif how == "scale":
        doc[key] = _scale(doc[key], rng.choice([-1.0, 0.0, 1e-9, 1e9, 1e300, math.nan]))
    elif how == "nested" and isinstance(doc[key], list) and doc[key]:
        v = doc[key]
        i = rng.randrange(len(v))
        v[i] = _rand_value(rng) if rng.random() < 0.5 else _scale(v[i], rng.uniform(-2, 2))
    elif how == "retype":
        v = doc[key]
        doc[key] = rng.choice([str(v), [v], {"x": v}, None, True, math.nan, -1, 2**63])
    else:
        doc[key] = _rand_value(rng)
    try:
        return pack(doc)
    except (OverflowError, ValueError, TypeError):
        return raw


def uid_of(payload: bytes, default: str) -> str:
    """The payload's uid if it has a usable one (so the key matches it), else ``default``."""
    try:
        doc = _unpack(payload)
    except Exception:
        return default
    uid = doc.get("uid") if isinstance(doc, dict) else None
    return uid if isinstance(uid, str) and 0 < len(uid) <= 64 else default


def check_answered(query: FakeQuery, decode_error: Callable[[bytes], Any]) -> None:
    """Every query gets exactly one answer; an error one names a code and a problem."""
    assert query.answered == 1, (query.key_expr, query.replies, query.errors)
    for err in query.errors:
        e = decode_error(err)
        assert e.code != "internal", e.message
        assert e.message
