"""Wire messages between the cluster's own nodes (frontends and area members).

The drone-facing schemas are in ``aatc.wire.messages``; these are the
internal ones of cluster mode (``docs/cluster.md``, "Messages"), built with
the same field readers, so a malformed message between nodes is a clear
``WireError`` too, never corrupted state.  Keys are in ``aatc.wire.keys``.

* ``AreaEnv``: load an environment in a pair (with the cluster session).
* ``AreaRows``: one frontend's telemetry rows for one area at one tick, with
  the owner flag and the halo areas of each row.
* ``AreaTick``: run tick ``t``; ``MemberReply`` is every member's answer to
  any area query, wrapping the drone-facing reply it would give.
* ``CommandBatchMsg``: an active member's commands of one tick, fanned out
  to the drones by the frontends.
* ``HandoverMsg``: route records of drones entering a neighbour's halo.
* ``SnapshotReply``: a member's whole state for one catching up.
* ``AreaLoad``: an active member's measured load, once a second, for the frontends'
  admission of new drones (``aatc.service.admission``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from aatc.wire.messages import (
    MAX_BYTES,
    MAX_INT,
    MAX_RETRY_S,
    MAX_TIME_S,
    POS_RANGES,
    SCHEMA_VERSION,
    VEL_RANGES,
    EnvRequest,
    WireError,
    _Fields,
    pack,
    unpack,
)

__all__ = [
    "AreaEnv",
    "AreaLoad",
    "AreaRows",
    "AreaTick",
    "CommandBatchMsg",
    "HandoverMsg",
    "MemberReply",
    "SnapshotReply",
]

_MAX_ROWS = 1_000_000
_MIB = 1024 * 1024
# Size limits of the internal messages, beside the drone-facing ones.
MAX_BYTES.update(
    {
        "area_env": 16 * _MIB,
        "area_rows": 64 * _MIB,
        "area_tick": 1024,
        "area_load": 4096,
        "member_reply": 64 * _MIB,
        "command_batch": 64 * _MIB,
        "handover": 64 * _MIB,
        "snapshot": 256 * _MIB,
    }
)


def _uids(f: _Fields, key: str, n: int | None = None) -> list[str]:
    items = f.array(key, 0 if n is None else n, _MAX_ROWS if n is None else n)
    return [f.uid("", u, f"{key}[{i}]") for i, u in enumerate(items)]


def _floats(f: _Fields, key: str, n: int, lo: float, hi: float) -> np.ndarray:
    items = f.array(key, n, n)
    try:
        arr = np.array(items, dtype=np.float64).reshape(n)
        ok = all(type(x) in (int, float) for x in items) and bool(
            (np.isfinite(arr) & (arr >= lo) & (arr <= hi)).all()
        )
    except (TypeError, ValueError):
        ok = False
    if not ok:
        for i, x in enumerate(items):
            f.number("", lo, hi, x, f"{key}[{i}]")
    return arr


def _vectors(f: _Fields, key: str, n: int, ranges: Any) -> np.ndarray:
    if n == 0:
        f.array(key, 0, 0)
        return np.zeros((0, 3))
    return f.points(key, n, n, ranges)


@dataclass(frozen=True)
class AreaEnv:
    """Frontend -> pair: load this environment; ``epoch`` names the cluster session."""

    env: EnvRequest
    epoch: int

    KIND: ClassVar[str] = "area_env"

    def encode(self) -> bytes:
        return pack({"v": SCHEMA_VERSION, "env": self.env.encode(), "ep": self.epoch})

    @classmethod
    def decode(cls, data: bytes) -> AreaEnv:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("env", "ep"))
        raw = f.obj["env"]
        if not isinstance(raw, bytes):
            raise f.bad("env", "an encoded env message (bytes)", raw)
        return cls(EnvRequest.decode(raw), f.integer("ep", 1, MAX_INT))


@dataclass(frozen=True)
class AreaRows:
    """Frontend -> pair: telemetry rows of one tick (lockstep) or batch (real time)."""

    epoch: int
    t: float
    uids: tuple[str, ...]
    seq: np.ndarray  # (n,) int
    time_s: np.ndarray  # (n,)
    pos: np.ndarray  # (n, 3) lng, lat, alt
    vel: np.ndarray  # (n, 3)
    owned: np.ndarray  # (n,) bool: this area owns the drone (else it is halo)
    halo: tuple[tuple[str, ...], ...]  # per row: the other areas whose halo it is in

    KIND: ClassVar[str] = "area_rows"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "ep": self.epoch,
                "t": self.t,
                "uid": list(self.uids),
                "seq": np.asarray(self.seq, np.int64).tolist(),
                "tt": np.asarray(self.time_s, float).tolist(),
                "pos": np.asarray(self.pos, float).tolist(),
                "vel": np.asarray(self.vel, float).tolist(),
                "own": np.asarray(self.owned, bool).tolist(),
                "halo": [list(h) for h in self.halo],
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> AreaRows:
        keys = ("ep", "t", "uid", "seq", "tt", "pos", "vel", "own", "halo")
        f = _Fields(unpack(data, cls.KIND), cls.KIND, keys)
        uids = _uids(f, "uid")
        n = len(uids)
        seq = [
            f.integer("", 1, MAX_INT, x, f"seq[{i}]") for i, x in enumerate(f.array("seq", n, n))
        ]
        own = f.array("own", n, n)
        if not all(isinstance(x, bool) for x in own):
            raise f.bad("own", "an array of booleans", own)
        halo = []
        for i, h in enumerate(f.array("halo", n, n)):
            items = f.array("", 0, 64, h, f"halo[{i}]")
            halo.append(tuple(f.uid("", a, f"halo[{i}][{j}]") for j, a in enumerate(items)))
        return cls(
            f.integer("ep", 1, MAX_INT),
            f.number("t", 0.0, MAX_TIME_S),
            tuple(uids),
            np.array(seq, np.int64),
            _floats(f, "tt", n, 0.0, MAX_TIME_S),
            _vectors(f, "pos", n, POS_RANGES),
            _vectors(f, "vel", n, VEL_RANGES),
            np.array(own, bool),
            tuple(halo),
        )


@dataclass(frozen=True)
class AreaTick:
    """Frontend -> every member: run tick ``t`` of session ``epoch``."""

    epoch: int
    t: float

    KIND: ClassVar[str] = "area_tick"

    def encode(self) -> bytes:
        return pack({"v": SCHEMA_VERSION, "ep": self.epoch, "t": self.t})

    @classmethod
    def decode(cls, data: bytes) -> AreaTick:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("ep", "t"))
        return cls(f.integer("ep", 1, MAX_INT), f.number("t", 0.0, MAX_TIME_S))


@dataclass(frozen=True)
class AreaLoad:
    """An active member -> the frontends, once a second: its load and whether it takes new
    drones; a frontend refuses a registration into the area with ``busy`` while the
    latest one it heard (within a few seconds) says ``refuse``."""

    area: str
    node: str
    term: int
    #: The share of the member's wall time its real-time work took (smoothed).
    share: float
    #: Drones it holds for overload (``OVERLOAD_REASON``).
    held: int
    #: How many more drones it can take (shared out among the live frontends); -1: no
    #: limit known yet (too few drones to measure a cost by).
    room: int = -1
    #: None: new drones welcome; else why not, and the retry-after it asks for.
    refuse: str | None = None
    retry_s: float = 0.0

    KIND: ClassVar[str] = "area_load"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION, "area": self.area, "node": self.node, "term": self.term,
                "share": self.share, "held": self.held, "room": self.room, "refuse": self.refuse,
                "retry": self.retry_s,
            }
        )  # fmt: skip

    @classmethod
    def decode(cls, data: bytes) -> AreaLoad:
        f = _Fields(
            unpack(data, cls.KIND), cls.KIND,
            ("area", "node", "term", "share", "held", "room", "retry"),
            ("refuse",),
        )  # fmt: skip
        return cls(
            f.uid("area"),
            f.uid("node"),
            f.integer("term", 0, MAX_INT),
            f.number("share", 0.0, 1.0),
            f.integer("held", 0, _MAX_ROWS),
            f.integer("room", -1, _MAX_ROWS),
            f.text("refuse", 1024) if f.has("refuse") else None,
            f.number("retry", 0.0, MAX_RETRY_S),
        )


@dataclass(frozen=True)
class MemberReply:
    """A member's answer to an area query: who answers, in which role, and the body.

    ``body`` is the drone-facing reply (``register_reply``, ``ingest_reply``,
    ``tick_reply``...) or empty; ``published`` says whether this member sent
    the tick's commands (only an active one does).
    """

    area: str
    node: str
    role: str
    term: int
    body: bytes = b""
    published: bool = False

    KIND: ClassVar[str] = "member_reply"

    def encode(self) -> bytes:
        return pack(
            {
                "v": SCHEMA_VERSION,
                "area": self.area,
                "node": self.node,
                "role": self.role,
                "term": self.term,
                "body": self.body,
                "pub": self.published,
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> MemberReply:
        f = _Fields(
            unpack(data, cls.KIND), cls.KIND, ("area", "node", "role", "term", "body", "pub")
        )
        body = f.obj["body"]
        if not isinstance(body, bytes):
            raise f.bad("body", "bytes", body)
        return cls(
            f.uid("area"),
            f.uid("node"),
            f.text("role", 16, ("active", "backup")),
            f.integer("term", 0, MAX_INT),
            body,
            f.boolean("pub"),
        )


@dataclass(frozen=True)
class CommandBatchMsg:
    """Active member -> frontends: one tick's commands of an area."""

    area: str
    node: str
    term: int
    epoch: int
    t: float
    uids: tuple[str, ...]
    seq: np.ndarray
    kind: np.ndarray
    vel: np.ndarray  # (n, 3)
    next_waypoint: np.ndarray  # (n, 3), NaN rows where none
    waypoint_index: np.ndarray
    reason: tuple[str, ...]

    KIND: ClassVar[str] = "command_batch"

    def encode(self) -> bytes:
        wp = np.asarray(self.next_waypoint, float)
        return pack(
            {
                "v": SCHEMA_VERSION,
                "area": self.area,
                "node": self.node,
                "term": self.term,
                "ep": self.epoch,
                "t": self.t,
                "uid": list(self.uids),
                "seq": np.asarray(self.seq, np.int64).tolist(),
                "k": np.asarray(self.kind, np.int64).tolist(),
                "vel": np.asarray(self.vel, float).tolist(),
                "wp": [None if not np.isfinite(r).all() else r.tolist() for r in wp],
                "wi": np.asarray(self.waypoint_index, np.int64).tolist(),
                "why": list(self.reason),
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> CommandBatchMsg:
        keys = ("area", "node", "term", "ep", "t", "uid", "seq", "k", "vel", "wp", "wi", "why")
        f = _Fields(unpack(data, cls.KIND), cls.KIND, keys)
        uids = _uids(f, "uid")
        n = len(uids)
        ints = {
            key: np.array(
                [f.integer("", lo, hi, x, f"{key}[{i}]") for i, x in enumerate(f.array(key, n, n))],
                np.int64,
            )
            for key, lo, hi in (("seq", 1, MAX_INT), ("k", 0, 2), ("wi", 0, 100_000))
        }
        wp = np.full((n, 3), np.nan)
        for i, row in enumerate(f.array("wp", n, n)):
            if row is not None:
                wp[i] = f.vec3("", POS_RANGES, row, f"wp[{i}]")
        why = tuple(
            f.text("", value=x, path=f"why[{i}]") for i, x in enumerate(f.array("why", n, n))
        )
        return cls(
            f.uid("area"),
            f.uid("node"),
            f.integer("term", 0, MAX_INT),
            f.integer("ep", 1, MAX_INT),
            f.number("t", 0.0, MAX_TIME_S),
            tuple(uids),
            ints["seq"],
            ints["k"],
            _vectors(f, "vel", n, VEL_RANGES),
            wp,
            ints["wi"],
            why,
        )


@dataclass(frozen=True)
class HandoverMsg:
    """Area active -> neighbour pair: hand-over records (``Area.handover_record``)."""

    source: str
    epoch: int
    records: tuple[dict[str, Any], ...]

    KIND: ClassVar[str] = "handover"

    def encode(self) -> bytes:
        return pack(
            {"v": SCHEMA_VERSION, "from": self.source, "ep": self.epoch, "rec": list(self.records)}
        )

    @classmethod
    def decode(cls, data: bytes) -> HandoverMsg:
        f = _Fields(unpack(data, cls.KIND), cls.KIND, ("from", "ep", "rec"))
        records = []
        for i, rec in enumerate(f.array("rec", 0, _MAX_ROWS)):
            records.append(_record(rec, f"rec[{i}]"))
        return cls(f.uid("from"), f.integer("ep", 1, MAX_INT), tuple(records))


def _record(rec: Any, path: str) -> dict[str, Any]:
    kind = f"handover.{path}"
    if not isinstance(rec, dict):
        raise WireError("invalid", f"{kind}: must be a map")
    f = _Fields(
        rec,
        kind,
        ("uid", "status", "route", "goal", "wp", "ver", "last_replan", "reason"),
        ("cls", "ask"),
    )
    f.uid()
    # ``aatc.service.area.DroneStatus``: 0..5, and 6 for a drone whose route the planner
    # replicas are planning (``route_pending``).
    f.integer("status", 0, 6)
    f.integer("wp", 0, 100_000)
    ver = f.array("ver", 2, 2)
    for i, x in enumerate(ver):
        f.integer("", 0, MAX_INT, x, f"ver[{i}]")
    if rec["route"] is not None:
        pts = f.points("route", 2, 100_000, POS_RANGES)
        goal = f.array("goal", len(pts), len(pts))
        if not all(isinstance(g, bool) for g in goal):
            raise f.bad("goal", "an array of booleans", goal)
    lr = rec["last_replan"]
    if not (isinstance(lr, float) and (lr == float("-inf") or abs(lr) <= MAX_TIME_S)):
        f.number("last_replan", -MAX_TIME_S, MAX_TIME_S)
    f.text("reason")
    if rec.get("cls") is not None:
        f.text("cls", 32)
    if rec.get("ask") is not None:
        # A drone whose route the planner replicas are still planning: its start and goals.
        f.points("ask", 2, 1000, POS_RANGES)
    return rec


@dataclass(frozen=True)
class SnapshotReply:
    """Active -> member catching up: environment, session, term and the area state."""

    area: str
    node: str
    term: int
    epoch: int
    env: EnvRequest
    state: dict[str, Any]
    last_tick: float

    KIND: ClassVar[str] = "snapshot"

    def encode(self) -> bytes:
        arrays = {
            k: {"d": str(a.dtype), "s": list(a.shape), "b": a.tobytes()}
            for k, a in self.state["arrays"].items()
        }
        state = {**self.state, "arrays": arrays}
        return pack(
            {
                "v": SCHEMA_VERSION,
                "area": self.area,
                "node": self.node,
                "term": self.term,
                "ep": self.epoch,
                "env": self.env.encode(),
                "state": state,
                "lt": self.last_tick,
            }
        )

    @classmethod
    def decode(cls, data: bytes) -> SnapshotReply:
        f = _Fields(
            unpack(data, cls.KIND), cls.KIND, ("area", "node", "term", "ep", "env", "state", "lt")
        )
        state = f.mapping("state")
        try:
            arrays = {
                k: np.frombuffer(a["b"], dtype=np.dtype(a["d"])).reshape(a["s"]).copy()
                for k, a in state["arrays"].items()
            }
            n = len(state["uids"])
            if any(len(a) != n for a in arrays.values()) or len(state["routes"]) != n:
                raise ValueError("arrays and uids differ in length")
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise WireError("invalid", f"snapshot.state: malformed ({exc})") from None
        lt = f.obj["lt"]
        if not isinstance(lt, float | int) or isinstance(lt, bool):
            raise f.bad("lt", "a number", lt)
        return cls(
            f.uid("area"),
            f.uid("node"),
            f.integer("term", 0, MAX_INT),
            f.integer("ep", 1, MAX_INT),
            EnvRequest.decode(f.obj["env"]),
            {**state, "arrays": arrays},
            float(lt),
        )
