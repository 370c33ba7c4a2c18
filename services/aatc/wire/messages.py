"""The AATC wire messages: msgpack maps with short keys and a schema version.

This is the one home of every message schema (``docs/protocol.md`` is its
prose twin).  Each message is a frozen dataclass with ``encode() -> bytes``
and a ``decode(bytes)`` class method that validates *everything* a peer could
get wrong (size, msgpack syntax, schema version, unknown or missing fields,
types, ranges, NaN/inf) and raises :class:`WireError` naming the field
(``telemetry.pos[1]: must be a number in -90..90, got nan``).  Nothing that
passes ``decode`` can corrupt a node's state; nothing else escapes it.

Conventions (all messages): key ``v`` is the schema version
(``SCHEMA_VERSION``); positions are ``[lng, lat, alt]`` in degrees, degrees,
metres (WGS84, altitude above the scenario's datum); velocities ``[east,
north, up]`` in m/s; times are seconds on the service clock; uids are
strings of 1..64 characters with no control characters.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import msgpack
import numpy as np

from aatc.reactive.constants import DRONE_CLASS_RULE, drone_class_problem

__all__ = [
    "CLOCKS",
    "MAX_BYTES",
    "MAX_RETRY_S",
    "SCHEMA_VERSION",
    "TELEMETRY_STATUSES",
    "ClockTick",
    "Command",
    "EnvReply",
    "EnvRequest",
    "ErrorReply",
    "IngestReply",
    "LockstepIngest",
    "LockstepTick",
    "RegisterReply",
    "RegisterRequest",
    "StatusReply",
    "Telemetry",
    "TickReply",
    "WireError",
    "command_bytes",
    "pack",
    "telemetry_bytes",
    "unpack",
]

#: 2: error replies may carry ``retry`` (seconds to wait: a service shedding load).
SCHEMA_VERSION = 2
#: The longest retry-after an error reply may ask for (s).
MAX_RETRY_S = 3600.0
_M = TypeVar("_M")

#: Largest accepted payload per message kind (bytes).  Telemetry and commands
#: are ~150 bytes; registrations carry at most ``MAX_WAYPOINTS`` waypoints;
#: the environment carries a whole scenario document.
MAX_BYTES: dict[str, int] = {
    "telemetry": 1024,
    "command": 2048,
    "register": 64 * 1024,
    "register_reply": 1024 * 1024,
    "env": 16 * 1024 * 1024,
    "env_reply": 4096,
    "lockstep_ingest": 4 * 1024 * 1024,
    "ingest_reply": 4 * 1024 * 1024,
    "lockstep_tick": 1024,
    "tick_reply": 16 * 1024 * 1024,
    "clock_tick": 1024,
    "status": 64 * 1024,
    "error": 64 * 1024,
}
MAX_UID_CHARS = 64
MAX_WAYPOINTS = 1000
MAX_ROUTE_POINTS = 100_000
MAX_TEXT_CHARS = 4096
#: Upper bound of times, seq numbers and terms: exact in a float64 and in JS.
MAX_INT = 2**53
MAX_TIME_S = 1e9
MAX_ALT_M = 100_000.0
MAX_VEL_MPS = 1000.0
#: What a drone may say about itself in telemetry (informational in v1).
TELEMETRY_STATUSES = ("flying", "hovering", "landed", "manual", "emergency")
#: The service's two clocks (``docs/protocol.md``, "Clocks").
CLOCKS = ("lockstep", "realtime")


class WireError(ValueError):
    """A message that cannot be accepted; ``code`` is the machine-readable reason."""

    def __init__(self, code: str, message: str, retry_s: float | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        #: Seconds after which the same request may succeed (an error reply's ``retry``).
        self.retry_s = retry_s


# --- msgpack ------------------------------------------------------------------


def _default(obj: Any) -> Any:
    # numpy scalars and arrays turn up in event fields; send them as plain values.
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot send a {type(obj).__name__} over the wire")


def pack(obj: Mapping[str, Any]) -> bytes:
    return msgpack.packb(obj, use_bin_type=True, default=_default)


def unpack(data: bytes | bytearray | memoryview, kind: str) -> dict[str, Any]:
    """Bytes -> the message map, checking size, syntax, map-ness and version."""
    limit = MAX_BYTES[kind]
    if len(data) > limit:
        raise WireError("too_large", f"{kind}: {len(data)} bytes is over the {limit}-byte limit")
    if not len(data):
        raise WireError("malformed", f"{kind}: empty payload (expected a msgpack map)")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several types; all mean "not msgpack"
        raise WireError("malformed", f"{kind}: malformed msgpack ({exc})") from None
    if not isinstance(obj, dict):
        raise WireError("malformed", f"{kind}: expected a msgpack map, got {_describe(obj)}")
    v = obj.get("v")
    if v != SCHEMA_VERSION or isinstance(v, bool):
        raise WireError(
            "version", f"{kind}.v: schema version must be {SCHEMA_VERSION}, got {_describe(v)}"
        )
    return obj


# --- field readers ---------------------------------------------------------------


def _describe(value: object) -> str:
    if value is None:
        return "nil"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {text!r}"
    if isinstance(value, bytes | bytearray):
        return f"{len(value)} raw bytes"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a map"
    return f"a {type(value).__name__}"


class _Fields:
    """Typed access to one message map; every error names ``kind.field``."""

    def __init__(
        self, obj: dict[str, Any], kind: str, required: Sequence[str], optional: Sequence[str] = ()
    ) -> None:
        self.obj = obj
        self.kind = kind
        allowed = {"v", *required, *optional}
        unknown = sorted(str(k) for k in obj if k not in allowed)
        if unknown:
            raise WireError(
                "invalid",
                f"{kind}: unknown field(s) {', '.join(unknown)} "
                f"(allowed: {', '.join(sorted(allowed))})",
            )
        missing = [k for k in required if k not in obj]
        if missing:
            raise WireError("invalid", f"{kind}: missing field(s) {', '.join(missing)}")

    def bad(self, path: str, what: str, value: object) -> WireError:
        return WireError("invalid", f"{self.kind}.{path}: must be {what}, got {_describe(value)}")

    def has(self, key: str) -> bool:
        return key in self.obj and self.obj[key] is not None

    def number(self, key: str, lo: float, hi: float, value: object = None, path: str = "") -> float:
        x = self.obj.get(key) if not path else value
        p = path or key
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise self.bad(p, f"a number in {lo:g}..{hi:g}", x)
        xf = float(x)
        if not math.isfinite(xf) or not lo <= xf <= hi:
            raise self.bad(p, f"a finite number in {lo:g}..{hi:g}", x)
        return xf

    def integer(self, key: str, lo: int, hi: int, value: object = None, path: str = "") -> int:
        x = self.obj.get(key) if not path else value
        p = path or key
        if isinstance(x, float) and x.is_integer():
            x = int(x)
        if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
            raise self.bad(p, f"a whole number in {lo}..{hi}", x)
        return x

    def boolean(self, key: str) -> bool:
        x = self.obj.get(key)
        if not isinstance(x, bool):
            raise self.bad(key, "true or false", x)
        return x

    def text(
        self,
        key: str,
        max_chars: int = MAX_TEXT_CHARS,
        choices: Sequence[str] = (),
        value: object = None,
        path: str = "",
    ) -> str:
        x = self.obj.get(key) if not path else value
        p = path or key
        if not isinstance(x, str) or len(x) > max_chars:
            raise self.bad(p, f"a string of at most {max_chars} characters", x)
        if choices and x not in choices:
            raise self.bad(p, f"one of {', '.join(choices)}", x)
        return x

    def uid(self, key: str = "uid", value: object = None, path: str = "") -> str:
        x = self.obj.get(key) if not path else value
        p = path or key
        if (
            not isinstance(x, str)
            or not 1 <= len(x) <= MAX_UID_CHARS
            or any(ord(c) < 32 or ord(c) == 127 for c in x)
        ):
            raise self.bad(
                p, f"a uid: a string of 1..{MAX_UID_CHARS} characters, no control characters", x
            )
        return x

    def array(
        self, key: str, min_len: int, max_len: int, value: object = None, path: str = ""
    ) -> list[Any]:
        x = self.obj.get(key) if not path else value
        p = path or key
        if not isinstance(x, list) or not min_len <= len(x) <= max_len:
            raise self.bad(p, f"an array of {min_len}..{max_len} items", x)
        return x

    def vec3(
        self, key: str, ranges: Sequence[tuple[float, float]], value: object = None, path: str = ""
    ) -> tuple[float, float, float]:
        p = path or key
        items = self.array(key, 3, 3, value, path)
        a, b, c = (
            self.number("", lo, hi, items[i], f"{p}[{i}]") for i, (lo, hi) in enumerate(ranges)
        )
        return (a, b, c)

    def points(
        self, key: str, min_len: int, max_len: int, ranges: Sequence[tuple[float, float]]
    ) -> np.ndarray:
        items = self.array(key, min_len, max_len)
        # Fast path for the common well-formed case, checked exactly as the slow one.
        try:
            arr = np.array(items, dtype=np.float64)
            ok = (
                arr.shape == (len(items), 3)
                and all(
                    type(x) in (int, float) for row in items for x in row
                )  # no bools, strings or nested arrays
                and np.isfinite(arr).all()
                and all(
                    ((arr[:, i] >= lo) & (arr[:, i] <= hi)).all()
                    for i, (lo, hi) in enumerate(ranges)
                )
            )
        except (TypeError, ValueError):
            ok = False
        if ok:
            return arr
        for i, row in enumerate(items):  # find and name the first bad value
            self.vec3("", ranges, row, f"{key}[{i}]")
        raise self.bad(key, "an array of [lng, lat, alt] points", items)  # pragma: no cover

    def mapping(self, key: str) -> dict[str, Any]:
        x = self.obj.get(key)
        if not isinstance(x, dict):
            raise self.bad(key, "a map", x)
        return x


LNG = (-180.0, 180.0)
LAT = (-90.0, 90.0)
ALT = (-MAX_ALT_M, MAX_ALT_M)
POS_RANGES = (LNG, LAT, ALT)
VEL = (-MAX_VEL_MPS, MAX_VEL_MPS)
VEL_RANGES = (VEL, VEL, VEL)


# --- fast paths of the two messages of every second -------------------------------------
#
# Telemetry and commands are what a node decodes thousands of times a second.
# Each fast path accepts only values the field readers above accept, with the
# same result; anything else (an error to name, or an odd but valid form such
# as a whole-number float seq) falls through to the readers, which decide.
# They are written out flat: a call per field costs more than the checks.

_NUMBER = frozenset((float, int))  # not bool: ``type(True)`` is ``bool``
_LNG_LO, _LNG_HI = LNG
_LAT_LO, _LAT_HI = LAT
_ALT_LO, _ALT_HI = ALT
_VEL_LO, _VEL_HI = VEL


def _uid_ok(x: object) -> bool:
    # Printable text has no control characters; other uids go to ``_Fields.uid``.
    return type(x) is str and 0 < len(x) <= MAX_UID_CHARS and x.isprintable()  # type: ignore[arg-type]


def _telemetry_fast(obj: dict[str, Any]) -> tuple[Any, ...] | None:
    """``Telemetry``'s fields if ``obj`` is plainly valid, else None."""
    try:
        uid, seq, t = obj["uid"], obj["seq"], obj["t"]
        p0, p1, p2 = obj["pos"]
        v0, v1, v2 = obj["vel"]
    except (KeyError, TypeError, ValueError):
        return None
    st = obj.get("st")
    # ``v`` and the five read above, and ``st`` if there: no other field.
    if len(obj) != 6 + ("st" in obj):
        return None
    if not (
        type(obj["pos"]) is list
        and type(obj["vel"]) is list
        and type(seq) is int
        and 1 <= seq <= MAX_INT
        and type(t) in _NUMBER
        and 0.0 <= t <= MAX_TIME_S
        and type(p0) in _NUMBER
        and type(p1) in _NUMBER
        and type(p2) in _NUMBER
        and type(v0) in _NUMBER
        and type(v1) in _NUMBER
        and type(v2) in _NUMBER
        # NaN fails every comparison and the ranges are finite: both fall through.
        and _LNG_LO <= p0 <= _LNG_HI
        and _LAT_LO <= p1 <= _LAT_HI
        and _ALT_LO <= p2 <= _ALT_HI
        and _VEL_LO <= v0 <= _VEL_HI
        and _VEL_LO <= v1 <= _VEL_HI
        and _VEL_LO <= v2 <= _VEL_HI
        and _uid_ok(uid)
    ):
        return None
    if st is None:
        st = "flying"
    elif type(st) is not str or st not in TELEMETRY_STATUSES:
        return None
    pos = (float(p0), float(p1), float(p2))
    return (uid, seq, float(t), pos, (float(v0), float(v1), float(v2)), st)


def _checked(cls: type[_M], values: tuple[Any, ...]) -> _M:
    """A message from a fast path's checked values, in field order.

    A frozen dataclass's ``__init__`` sets each field through
    ``object.__setattr__``, which costs as much as decoding an 11-field
    command; these values need no more checks, so they are stored at once.
    """
    obj = object.__new__(cls)
    obj.__dict__.update(zip(_field_names(cls), values, strict=True))
    return obj


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


#: A command's optional fields: read as their defaults when absent or nil.
_CMD_OPTIONAL = ("wp", "wi", "why", "ses")


def _command_fast(obj: dict[str, Any]) -> tuple[Any, ...] | None:
    """``Command``'s fields if ``obj`` is plainly valid, else None."""
    try:
        uid, seq, tick, k = obj["uid"], obj["seq"], obj["tick"], obj["k"]
        node, term = obj["node"], obj["term"]
        v0, v1, v2 = obj["vel"]
    except (KeyError, TypeError, ValueError):
        return None
    get = obj.get
    wp, wi, why, ses = get("wp"), get("wi"), get("why"), get("ses")
    # ``v`` and the seven read above, and the optional ones that are there: nothing else.
    if len(obj) != 8 + sum(1 for key in _CMD_OPTIONAL if key in obj):
        return None
    if not (
        type(obj["vel"]) is list
        and type(seq) is int
        and 1 <= seq <= MAX_INT
        and type(k) is int
        and 0 <= k <= 2
        and type(term) is int
        and 0 <= term <= MAX_INT
        and type(tick) in _NUMBER
        and 0.0 <= tick <= MAX_TIME_S
        and type(v0) in _NUMBER
        and type(v1) in _NUMBER
        and type(v2) in _NUMBER
        and _VEL_LO <= v0 <= _VEL_HI
        and _VEL_LO <= v1 <= _VEL_HI
        and _VEL_LO <= v2 <= _VEL_HI
        and _uid_ok(uid)
        and _uid_ok(node)
    ):
        return None
    if wp is not None:
        try:
            w0, w1, w2 = wp
        except (TypeError, ValueError):
            return None
        if not (
            type(wp) is list
            and type(w0) in _NUMBER
            and type(w1) in _NUMBER
            and type(w2) in _NUMBER
            and _LNG_LO <= w0 <= _LNG_HI
            and _LAT_LO <= w1 <= _LAT_HI
            and _ALT_LO <= w2 <= _ALT_HI
        ):
            return None
        wp = (float(w0), float(w1), float(w2))
    if wi is None:
        wi = 0
    elif type(wi) is not int or not 0 <= wi <= MAX_ROUTE_POINTS:
        return None
    if why is None:
        why = ""
    elif type(why) is not str or len(why) > MAX_TEXT_CHARS:
        return None
    if ses is None:
        ses = 0
    elif type(ses) is not int or not 0 <= ses <= MAX_INT:
        return None
    vel = (float(v0), float(v1), float(v2))
    return (uid, seq, float(tick), k, vel, wp, wi, why, node, term, ses)


def _events(f: _Fields, key: str = "ev") -> list[dict[str, Any]]:
    if not f.has(key):
        return []
    items = f.array(key, 0, 1_000_000)
    if not all(isinstance(e, dict) and all(isinstance(k, str) for k in e) for e in items):
        raise f.bad(key, "an array of maps with string keys", items)
    return items


# --- messages ----------------------------------------------------------------------


@dataclass(frozen=True)
class Telemetry:
    """Drone -> service (put on ``aatc/t/<uid>/<cell>``: ``keys.drone_telemetry``)."""

    uid: str
    #: Strictly increasing per drone from its registration on; replays are dropped.
    seq: int
    t: float
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    status: str = "flying"

    KIND: ClassVar[str] = "telemetry"

    def encode(self) -> bytes:
        return telemetry_bytes(self.uid, self.seq, self.t, self.pos, self.vel, self.status)

    @classmethod
    def decode(cls, data: bytes) -> Telemetry:
        obj = unpack(data, cls.KIND)
        fast = _telemetry_fast(obj)
        if fast is not None:
            return _checked(cls, fast)
        f = _Fields(obj, cls.KIND, ("uid", "seq", "t", "pos", "vel"), ("st",))
        return cls(
            f.uid(),
            f.integer("seq", 1, MAX_INT),
            f.number("t", 0.0, MAX_TIME_S),
            f.vec3("pos", POS_RANGES),
            f.vec3("vel", VEL_RANGES),
            f.text("st", 16, TELEMETRY_STATUSES) if f.has("st") else "flying",
        )


def telemetry_bytes(
    uid: str,
    seq: int,
    t: float,
    pos: Sequence[float],
    vel: Sequence[float],
    status: str = "flying",
) -> bytes:
    """``Telemetry(...).encode()`` without building the message object (senders of many)."""
    return pack(
        {
            "v": SCHEMA_VERSION,
            "uid": uid,
            "seq": seq,
            "t": t,
            "pos": list(pos),
            "vel": list(vel),
            "st": status,
        }
    )


@dataclass(frozen=True)
class RegisterRequest:
    """Drone -> service (query on ``aatc/drone/<uid>/register``)."""

    uid: str
    #: (K, 3) lng/lat/alt, K >= 2: the start position, then the goals in order.
    waypoints: np.ndarray
    #: The drone's time of registration (lockstep clock); the real-time clock ignores it.
    t: float = 0.0
    #: Declared capabilities (m/s, m/s^2); the service needs at least its model's.
    max_speed_mps: float | None = None
    max_accel_mps2: float | None = None
    #: The drone's class (``cls``): the service flies it with that class's APF constants.
    drone_class: str | None = None

    KIND: ClassVar[str] = "register"

    def encode(self) -> bytes:
        msg: dict[str, Any] = {
            "v": SCHEMA_VERSION,
            "uid": self.uid,
            "wps": np.asarray(self.waypoints, float).tolist(),
            "t": self.t,
        }
        lim = {}
        if self.max_speed_mps is not None:
            lim["vmax"] = self.max_speed_mps
        if self.max_accel_mps2 is not None:
            lim["amax"] = self.max_accel_mps2
        if lim:
            msg["lim"] = lim
        if self.drone_class is not None:
            msg["cls"] = self.drone_class
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> RegisterRequest:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("uid", "wps"), ("t", "lim", "cls"))
        uid = f.uid()
        wps = f.points("wps", 2, MAX_WAYPOINTS, POS_RANGES)
        t = f.number("t", 0.0, MAX_TIME_S) if f.has("t") else 0.0
        vmax = amax = None
        if f.has("lim"):
            lim = _Fields(f.mapping("lim"), f"{cls.KIND}.lim", (), ("vmax", "amax"))
            vmax = lim.number("vmax", 0.0, MAX_VEL_MPS) if lim.has("vmax") else None
            amax = lim.number("amax", 0.0, 1000.0) if lim.has("amax") else None
        drone_class = None
        if f.has("cls"):
            x = f.obj["cls"]
            if drone_class_problem(x):
                raise f.bad("cls", f"a drone class name ({DRONE_CLASS_RULE})", x)
            drone_class = x
        return cls(uid, wps, t, vmax, amax, drone_class)


@dataclass(frozen=True)
class RegisterReply:
    """Service -> drone: the answer to a registration (an ``ok`` reply)."""

    uid: str
    #: False: the registration was refused and nothing was stored (see ``message``).
    accepted: bool
    #: "ok", or why there is no route (``unreachable``, ``start_blocked``, ...).
    status: str
    message: str = ""
    route: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    route_length_m: float = 0.0
    #: Service events the registration caused (for the bench's event log).
    events: list[dict[str, Any]] = field(default_factory=list)

    KIND: ClassVar[str] = "register_reply"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "uid": self.uid,
                "ok": self.accepted,
                "st": self.status,
                "msg": self.message,
                "route": np.asarray(self.route, float).reshape(-1, 3).tolist(),
                "len": float(self.route_length_m),
                "ev": self.events,
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> RegisterReply:
        f = _Fields(
            unpack(data, cls.KIND), cls.KIND, ("uid", "ok", "st"), ("msg", "route", "len", "ev")
        )
        route = (
            f.points("route", 0, MAX_ROUTE_POINTS, POS_RANGES)
            if f.has("route") and f.obj["route"]
            else np.zeros((0, 3))
        )
        return cls(
            f.uid(),
            f.boolean("ok"),
            f.text("st", 64),
            f.text("msg") if f.has("msg") else "",
            route,
            f.number("len", 0.0, 1e9) if f.has("len") else 0.0,
            _events(f),
        )


@dataclass(frozen=True)
class Command:
    """Service -> drone (put on ``aatc/drone/<uid>/command``)."""

    uid: str
    #: Increasing per drone within one term.
    seq: int
    #: The tick (service time, s) this command is for.
    tick: float
    #: 0 VELOCITY (fly ``vel``), 1 LAND, 2 HOLD (hover; ``reason`` says why).
    kind: int
    vel: tuple[float, float, float]
    #: The route waypoint the drone is heading to, or None.
    next_waypoint: tuple[float, float, float] | None
    waypoint_index: int
    reason: str
    #: The issuing node and its term: a drone ignores a lower term than it has seen.
    node: str
    term: int
    #: The service session (ms of wall time when its environment was loaded; 0 if
    #: unknown).  A drone orders commands by (session, tick, term, seq).
    session: int = 0

    KIND: ClassVar[str] = "command"

    def encode(self) -> bytes:
        return command_bytes(
            self.uid, self.seq, self.tick, self.kind, self.vel, self.next_waypoint,
            self.waypoint_index, self.reason, self.node, self.term, self.session,
        )  # fmt: skip

    def order(self) -> tuple[int, float, int, int]:
        """Newer commands compare greater (the client keeps the greatest)."""
        return (self.session, self.tick, self.term, self.seq)

    @classmethod
    def decode(cls, data: bytes) -> Command:
        obj = unpack(data, cls.KIND)
        fast = _command_fast(obj)
        if fast is not None:
            return _checked(cls, fast)
        f = _Fields(
            obj,
            cls.KIND,
            ("uid", "seq", "tick", "k", "vel", "node", "term"),
            ("wp", "wi", "why", "ses"),
        )
        return cls(
            f.uid(),
            f.integer("seq", 1, MAX_INT),
            f.number("tick", 0.0, MAX_TIME_S),
            f.integer("k", 0, 2),
            f.vec3("vel", VEL_RANGES),
            f.vec3("wp", POS_RANGES) if f.has("wp") else None,
            f.integer("wi", 0, MAX_ROUTE_POINTS) if f.has("wi") else 0,
            f.text("why") if f.has("why") else "",
            f.uid("node"),
            f.integer("term", 0, MAX_INT),
            f.integer("ses", 0, MAX_INT) if f.has("ses") else 0,
        )


def command_bytes(
    uid: str,
    seq: int,
    tick: float,
    kind: int,
    vel: Sequence[float],
    next_waypoint: Sequence[float] | None,
    waypoint_index: int,
    reason: str,
    node: str,
    term: int,
    session: int = 0,
) -> bytes:
    """``Command(...).encode()`` without building the message object (the service's hot path)."""
    msg = {
        "v": SCHEMA_VERSION,
        "uid": uid,
        "seq": seq,
        "tick": tick,
        "k": kind,
        "vel": list(vel),
        "wp": list(next_waypoint) if next_waypoint is not None else None,
        "wi": waypoint_index,
        "why": reason,
        "node": node,
        "term": term,
    }
    if session:
        msg["ses"] = session
    return pack(msg)


@dataclass(frozen=True)
class EnvRequest:
    """Operator/bench -> service (query on ``aatc/svc/env``): load an environment.

    ``scenario`` is a scenario document (``docs/scenario-format.md``): its
    no-fly zones, manned aviation and settings are the environment; its
    drones' waypoints set the planning area and local frame (the service
    registers none of them: drones register themselves).  Loading replaces the
    previous environment and forgets every drone.
    """

    scenario: dict[str, Any]
    clock: str = "lockstep"
    #: APF constants (``aatc.reactive.constants``) or None for the built-in ones.
    constants: dict[str, Any] | None = None

    KIND: ClassVar[str] = "env"

    def encode(self) -> bytes:
        msg: dict[str, Any] = {"v": SCHEMA_VERSION, "scn": self.scenario, "clock": self.clock}
        if self.constants is not None:
            msg["apf"] = self.constants
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> EnvRequest:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("scn",), ("clock", "apf"))
        return cls(
            f.mapping("scn"),
            f.text("clock", 16, CLOCKS) if f.has("clock") else "lockstep",
            f.mapping("apf") if f.has("apf") else None,
        )


@dataclass(frozen=True)
class EnvReply:
    """Service -> operator: the environment is loaded; ``session`` names it."""

    session: int
    name: str
    clock: str
    node: str
    term: int

    KIND: ClassVar[str] = "env_reply"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "sess": self.session,
                "name": self.name,
                "clock": self.clock,
                "node": self.node,
                "term": self.term,
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> EnvReply:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("sess", "name", "clock", "node", "term"))
        return cls(
            f.integer("sess", 1, MAX_INT),
            f.text("name"),
            f.text("clock", 16, CLOCKS),
            f.uid("node"),
            f.integer("term", 0, MAX_INT),
        )


@dataclass(frozen=True)
class LockstepIngest:
    """Bench -> service (query on ``aatc/svc/lockstep/ingest``).

    "Take, as one batch, the telemetry these drones sent for tick ``t``":
    ``expect`` lists (uid, seq) of every report sent; the service waits (up to
    its deadline) until each has arrived, ingests them and answers.
    """

    session: int
    t: float
    expect: tuple[tuple[str, int], ...]

    KIND: ClassVar[str] = "lockstep_ingest"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "sess": self.session,
                "t": self.t,
                "exp": [[u, s] for u, s in self.expect],
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> LockstepIngest:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("sess", "t", "exp"))
        items = f.array("exp", 0, 1_000_000)
        expect = []
        for i, item in enumerate(items):
            pair = f.array("", 2, 2, item, f"exp[{i}]")
            expect.append(
                (
                    f.uid("", pair[0], f"exp[{i}][0]"),
                    f.integer("", 1, MAX_INT, pair[1], f"exp[{i}][1]"),
                )
            )
        return cls(f.integer("sess", 1, MAX_INT), f.number("t", 0.0, MAX_TIME_S), tuple(expect))


@dataclass(frozen=True)
class IngestReply:
    """Service -> bench: how the expected telemetry was taken."""

    t: float
    accepted: int
    #: (uid, reason) of every expected report that was refused or never arrived.
    rejected: tuple[tuple[str, str], ...] = ()

    KIND: ClassVar[str] = "ingest_reply"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "t": self.t,
                "n": self.accepted,
                "rej": [[u, w] for u, w in self.rejected],
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> IngestReply:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("t", "n", "rej"))
        rej = []
        for i, item in enumerate(f.array("rej", 0, 1_000_000)):
            pair = f.array("", 2, 2, item, f"rej[{i}]")
            rej.append(
                (f.uid("", pair[0], f"rej[{i}][0]"), f.text("", value=pair[1], path=f"rej[{i}][1]"))
            )
        return cls(f.number("t", 0.0, MAX_TIME_S), f.integer("n", 0, MAX_INT), tuple(rej))


@dataclass(frozen=True)
class LockstepTick:
    """Bench -> service (query on ``aatc/svc/lockstep/tick``): run tick ``t``."""

    session: int
    t: float

    KIND: ClassVar[str] = "lockstep_tick"

    def encode(self) -> bytes:
        return pack({"v": SCHEMA_VERSION, "sess": self.session, "t": self.t})

    @classmethod
    def decode(cls, data: bytes) -> LockstepTick:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("sess", "t"))
        return cls(f.integer("sess", 1, MAX_INT), f.number("t", 0.0, MAX_TIME_S))


@dataclass(frozen=True)
class TickReply:
    """Service -> bench: tick ``t`` ran; ``commanded`` lists (uid, command seq) published."""

    t: float
    commanded: tuple[tuple[str, int], ...]
    events: list[dict[str, Any]] = field(default_factory=list)

    KIND: ClassVar[str] = "tick_reply"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "t": self.t,
                "cmd": [[u, s] for u, s in self.commanded],
                "ev": self.events,
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> TickReply:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("t", "cmd"), ("ev",))
        cmd = []
        for i, item in enumerate(f.array("cmd", 0, 1_000_000)):
            pair = f.array("", 2, 2, item, f"cmd[{i}]")
            cmd.append(
                (
                    f.uid("", pair[0], f"cmd[{i}][0]"),
                    f.integer("", 1, MAX_INT, pair[1], f"cmd[{i}][1]"),
                )
            )
        return cls(f.number("t", 0.0, MAX_TIME_S), tuple(cmd), _events(f))


@dataclass(frozen=True)
class ClockTick:
    """Service -> anyone (put on ``aatc/svc/clock/tick``) each real-time tick."""

    t: float
    node: str
    term: int

    KIND: ClassVar[str] = "clock_tick"

    def encode(self) -> bytes:
        return pack({"v": SCHEMA_VERSION, "t": self.t, "node": self.node, "term": self.term})

    @classmethod
    def decode(cls, data: bytes) -> ClockTick:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("t", "node", "term"))
        return cls(f.number("t", 0.0, MAX_TIME_S), f.uid("node"), f.integer("term", 0, MAX_INT))


@dataclass(frozen=True)
class StatusReply:
    """Service -> anyone: the answer to a query on ``aatc/svc/status``."""

    node: str
    term: int
    clock: str | None
    env: str | None
    session: int
    t: float
    #: Drones by status name (``registered``, ``active``, ``no_route``, ...).
    drones: dict[str, int]
    #: Dropped publications by reason code (telemetry the service refused).
    drops: dict[str, int]
    #: Error replies by reason code (queries the service refused).
    errors: dict[str, int]
    #: Counts of what was served: telemetry, registrations, commands, ticks.
    served: dict[str, int]

    KIND: ClassVar[str] = "status"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "node": self.node,
                "term": self.term,
                "clock": self.clock,
                "env": self.env,
                "sess": self.session,
                "t": self.t,
                "drones": self.drones,
                "drops": self.drops,
                "errors": self.errors,
                "served": self.served,
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> StatusReply:
        f = _Fields(
            unpack(data, cls.KIND),
            cls.KIND,
            ("node", "term", "sess", "t", "drones", "drops", "errors", "served"),
            ("clock", "env"),
        )

        def counts(key: str) -> dict[str, int]:
            m = f.mapping(key)
            return {str(k): f.integer("", 0, MAX_INT, v, f"{key}.{k}") for k, v in m.items()}

        return cls(
            f.uid("node"),
            f.integer("term", 0, MAX_INT),
            f.text("clock", 16, CLOCKS) if f.has("clock") else None,
            f.text("env") if f.has("env") else None,
            f.integer("sess", 0, MAX_INT),
            f.number("t", -MAX_TIME_S, MAX_TIME_S),
            counts("drones"),
            counts("drops"),
            counts("errors"),
            counts("served"),
        )


@dataclass(frozen=True)
class ErrorReply:
    """Service -> requester: the payload of an error reply (``reply_err``) to any query."""

    code: str
    message: str
    #: Seconds to wait before asking again (``busy``: a service shedding load); None:
    #: the request will not succeed as it is.
    retry_s: float | None = None

    KIND: ClassVar[str] = "error"

    def encode(self) -> bytes:
        out: dict[str, Any] = {"v": SCHEMA_VERSION, "err": self.code, "msg": self.message}
        if self.retry_s is not None:
            out["retry"] = self.retry_s
        return pack(out)

    @classmethod
    def decode(cls, data: bytes) -> ErrorReply:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("err", "msg"), ("retry",))
        retry = f.number("retry", 0.0, MAX_RETRY_S) if f.has("retry") else None
        return cls(f.text("err", 64), f.text("msg", MAX_BYTES["error"]), retry)

    @classmethod
    def of(cls, exc: WireError) -> ErrorReply:
        return cls(exc.code, exc.message, exc.retry_s)


# --- Global planner replicas (``docs/protocol.md``, "Global planner replicas") ----------

__all__ += ["ROUTE_MODES", "RouteReply", "RouteRequest"]

MAX_BYTES.update({"route": 64 * 1024, "route_reply": 4 * 1024 * 1024})
#: How a planner may answer: ``auto`` (directly when the ends are close, else over the
#: patch store), ``direct`` (only directly), ``patches`` (only over the patch store).
ROUTE_MODES = ("auto", "direct", "patches")
MAX_PATCHES = 100_000


@dataclass(frozen=True)
class RouteRequest:
    """Anyone -> a planner replica (query on ``aatc/planner/route``): plan a route."""

    #: (K, 3) lng/lat/alt, K >= 2: the start, then the goals in order.
    waypoints: np.ndarray
    mode: str = "auto"
    #: Who asks (a drone uid or a node name), for the planner's log; optional.
    uid: str | None = None

    KIND: ClassVar[str] = "route"

    def encode(self) -> bytes:
        msg: dict[str, Any] = {
            "v": SCHEMA_VERSION,
            "wps": np.asarray(self.waypoints, float).tolist(),
            "mode": self.mode,
        }
        if self.uid is not None:
            msg["uid"] = self.uid
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> RouteRequest:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("wps",), ("mode", "uid"))
        return cls(
            f.points("wps", 2, MAX_WAYPOINTS, POS_RANGES),
            f.text("mode", 16, ROUTE_MODES) if f.has("mode") else "auto",
            f.uid("uid") if f.has("uid") else None,
        )


@dataclass(frozen=True)
class RouteReply:
    """Planner replica -> requester: the route (an ``ok`` reply, also when there is none)."""

    #: "ok", or why there is no route (``unreachable``, ``start_blocked``, ``outside_grid``...).
    status: str
    message: str
    #: (K, 3) lng/lat/alt; empty unless ``status`` is "ok".
    route: np.ndarray
    length_m: float
    #: Geohashes of the patches crossed, in order (the whole route, every leg).
    patches: tuple[str, ...]
    #: "direct", "patches", or both joined by "+" for a route of several legs.
    method: str
    #: The replica that answered and how long it planned (ms).
    node: str
    planning_ms: float

    KIND: ClassVar[str] = "route_reply"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "st": self.status,
                "msg": self.message,
                "route": np.asarray(self.route, float).reshape(-1, 3).tolist(),
                "len": float(self.length_m),
                "patches": list(self.patches),
                "how": self.method,
                "node": self.node,
                "ms": float(self.planning_ms),
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> RouteReply:
        f = _Fields(
            unpack(data, cls.KIND),
            cls.KIND,
            ("st", "route", "len", "node"),
            ("msg", "patches", "how", "ms"),
        )
        route = (
            f.points("route", 0, MAX_ROUTE_POINTS, POS_RANGES)
            if f.obj["route"]
            else np.zeros((0, 3))
        )
        patches = []
        if f.has("patches"):
            for i, p in enumerate(f.array("patches", 0, MAX_PATCHES)):
                patches.append(f.text("", 12, value=p, path=f"patches[{i}]"))
        return cls(
            f.text("st", 64),
            f.text("msg") if f.has("msg") else "",
            route,
            f.number("len", 0.0, 1e9),
            tuple(patches),
            f.text("how", 64) if f.has("how") else "",
            f.uid("node"),
            f.number("ms", 0.0, 1e9) if f.has("ms") else 0.0,
        )


# --- Live geofences (``docs/protocol.md``, ``airspace``) ---------------------------------------

__all__ += ["AIRSPACE_OPS", "MAX_ZONE_POINTS", "AirspaceReply", "AirspaceRequest"]

MAX_BYTES.update({"airspace": 1024 * 1024, "airspace_reply": 64 * 1024})
#: What an ``airspace`` request does: add (or, for a known id, change) a zone, or remove one.
AIRSPACE_OPS = ("add", "remove")
#: Points of a live zone's outer ring, first repeated last.
MAX_ZONE_POINTS = 10_000
#: The fields only an ``add`` takes.
_ZONE_FIELDS = ("poly", "lo", "hi", "t0", "t1")


@dataclass(frozen=True)
class AirspaceRequest:
    """Operator -> service (query on ``aatc/svc/airspace``): add, change or remove a live
    no-fly zone.

    The wire checks the form (types, ranges, point counts); what makes a zone a zone (a
    closed, simple ring with an area, ``upper_m > lower_m``, ``end_s > start_s``) is the
    core's ``live_zone``, whose ``ZoneError`` the service answers as ``bad_zone``.
    """

    op: str
    zone_id: str
    #: (K, 2) lng/lat, the outer ring, first point repeated last (``add`` only).
    polygon: np.ndarray | None = None
    #: The altitude band (m; None: from the ground / to the sky).
    lower_m: float | None = None
    upper_m: float | None = None
    #: When it is in force, on the service clock (None: at once / until removed).
    start_s: float | None = None
    end_s: float | None = None
    #: The session (``env_reply.sess``) it is meant for; None: the current one.
    session: int | None = None

    KIND: ClassVar[str] = "airspace"

    def encode(self) -> bytes:
        msg: dict[str, Any] = {"v": SCHEMA_VERSION, "op": self.op, "id": self.zone_id}
        if self.polygon is not None:
            msg["poly"] = np.asarray(self.polygon, float).tolist()
        optional = {
            "lo": self.lower_m,
            "hi": self.upper_m,
            "t0": self.start_s,
            "t1": self.end_s,
            "sess": self.session,
        }
        msg.update({k: v for k, v in optional.items() if v is not None})
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> AirspaceRequest:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("op", "id"), (*_ZONE_FIELDS, "sess"))
        op = f.text("op", 16, AIRSPACE_OPS)
        zone_id = f.uid("id")
        session = f.integer("sess", 1, MAX_INT) if f.has("sess") else None
        if op == "remove":
            extra = [k for k in _ZONE_FIELDS if f.has(k)]
            if extra:
                raise WireError(
                    "invalid", f"{cls.KIND}: a remove takes only the id, not {', '.join(extra)}"
                )
            return cls(op, zone_id, session=session)
        if not f.has("poly"):
            raise WireError("invalid", f"{cls.KIND}: missing field(s) poly (an add needs it)")
        items = f.array("poly", 4, MAX_ZONE_POINTS)
        ring = np.empty((len(items), 2))
        for i, item in enumerate(items):
            pair = f.array("", 2, 2, item, f"poly[{i}]")
            ring[i, 0] = f.number("", *LNG, pair[0], f"poly[{i}][0]")
            ring[i, 1] = f.number("", *LAT, pair[1], f"poly[{i}][1]")

        def opt(key: str, lo: float, hi: float) -> float | None:
            return f.number(key, lo, hi) if f.has(key) else None

        return cls(
            op, zone_id, ring, opt("lo", *ALT), opt("hi", *ALT),
            opt("t0", 0.0, MAX_TIME_S), opt("t1", 0.0, MAX_TIME_S), session,
        )  # fmt: skip


@dataclass(frozen=True)
class AirspaceReply:
    """Service -> operator: the zone was added, changed or removed.

    From a cluster's frontend also ``areas`` (the areas that took it: both members of each
    pair answered and did it) and ``failed`` ((area, why) of those that did not); a dev
    node leaves both empty, and they are then absent on the wire.
    """

    op: str
    zone_id: str
    #: Every live zone's id, in force or waiting for its start (a cluster: of the areas
    #: that took it).
    zones: tuple[str, ...]
    #: The ids of those in force now.
    in_force: tuple[str, ...]
    #: The service clock when it was done.
    t: float
    areas: tuple[str, ...] = ()
    failed: tuple[tuple[str, str], ...] = ()
    #: From a cluster's frontend: the planner replicas that took it (they route round it).
    planners: tuple[str, ...] = ()

    KIND: ClassVar[str] = "airspace_reply"

    def encode(self) -> bytes:
        msg: dict[str, Any] = {
            "v": SCHEMA_VERSION,
            "op": self.op,
            "id": self.zone_id,
            "zones": list(self.zones),
            "on": list(self.in_force),
            "t": self.t,
        }
        if self.areas:
            msg["areas"] = list(self.areas)
        if self.failed:
            msg["failed"] = [[a, why] for a, why in self.failed]
        if self.planners:
            msg["planners"] = list(self.planners)
        return pack(msg)

    @classmethod
    def decode(cls, data: bytes) -> AirspaceReply:
        f = _Fields(
            unpack(data, cls.KIND),
            cls.KIND,
            ("op", "id", "zones", "on", "t"),
            ("areas", "failed", "planners"),
        )

        def ids(key: str, optional: bool = False) -> tuple[str, ...]:
            if optional and not f.has(key):
                return ()
            return tuple(
                f.uid("", z, f"{key}[{i}]") for i, z in enumerate(f.array(key, 0, 100_000))
            )

        failed = []
        for i, item in enumerate(f.array("failed", 0, 100_000) if f.has("failed") else ()):
            pair = f.array("", 2, 2, item, f"failed[{i}]")
            failed.append(
                (f.uid("", pair[0], f"failed[{i}][0]"), f.text("", value=pair[1],
                 path=f"failed[{i}][1]"))
            )  # fmt: skip
        return cls(
            f.text("op", 16, AIRSPACE_OPS),
            f.uid("id"),
            ids("zones"),
            ids("on"),
            f.number("t", -MAX_TIME_S, MAX_TIME_S),
            ids("areas", optional=True),
            tuple(failed),
            ids("planners", optional=True),
        )
