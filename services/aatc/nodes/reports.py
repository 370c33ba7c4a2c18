"""Telemetry taken from its keys: decode a batch of reports and check each against its key.

Every node that takes drone telemetry (the dev node, an area member, a frontend in
lockstep) admits a report from its key first (``aatc.nodes.gate``: the uid and the
cell the key names, the drone's rate limit) and only then decodes it.  This module is
the second step, shared: decode each report, check that the uid in the payload is the
key's, and check, for the whole batch at once, that each report's position lies in
the cell its key names (``aatc.wire.keys.drone_telemetry``).  The cell check is what
lets Zenoh route telemetry by key: a drone that put its report on another cell's key
would have it delivered to an area that does not own it, so such a report is dropped
and counted (``cell_mismatch``) wherever it arrives.

Decoding is in bulk.  Each payload is parsed in C by ``msgspec`` into a typed struct
(types, field names, no unknown fields), and the ranges (seq, time, position,
velocity, NaN) are checked with array operations over the whole batch.  A payload
that fails any of it goes to the message's own decoder,
``aatc.wire.messages.Telemetry.decode``, which either accepts it (the protocol is more
lenient than the fast path: ``4.0`` for a whole number, say) or names exactly what is
wrong, so the fast path changes how fast, never what, a node accepts; and a malformed
report costs that report only.  (The per-report decode was 7-9 us of Python, taken
by both members of an area pair for every report.)

Pure: no Zenoh, no node state.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import msgspec
import numpy as np

from aatc.geo import geohash
from aatc.wire.keys import TELEMETRY_CELL_PRECISION
from aatc.wire.messages import (
    ALT,
    LAT,
    LNG,
    MAX_BYTES,
    MAX_INT,
    MAX_TIME_S,
    MAX_UID_CHARS,
    SCHEMA_VERSION,
    TELEMETRY_STATUSES,
    VEL,
    Telemetry,
    WireError,
)

__all__ = ["KeyedPayload", "Report", "decode_reports"]

#: A report as admitted from its key: (the key's uid, the key's cell, the payload).
KeyedPayload = tuple[str, str, bytes]


class Report(Protocol):
    """A decoded, checked report: a ``Telemetry`` or the fast path's struct, alike."""

    @property
    def uid(self) -> str: ...
    @property
    def seq(self) -> int: ...
    @property
    def t(self) -> float: ...
    @property
    def pos(self) -> tuple[float, float, float]: ...
    @property
    def vel(self) -> tuple[float, float, float]: ...
    @property
    def status(self) -> str: ...


class _Report(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The telemetry message's fields and types (``docs/protocol.md``), for msgspec."""

    v: int
    uid: str
    seq: int
    t: float
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    status: str = msgspec.field(default="flying", name="st")


_DECODE = msgspec.msgpack.Decoder(_Report).decode
_LIMIT = MAX_BYTES["telemetry"]
_STATUSES = frozenset(TELEMETRY_STATUSES)
_LO = np.array([0.0, LNG[0], LAT[0], ALT[0], VEL[0], VEL[0], VEL[0]])
_HI = np.array([MAX_TIME_S, LNG[1], LAT[1], ALT[1], VEL[1], VEL[1], VEL[1]])


def decode_reports(items: Sequence[KeyedPayload]) -> tuple[list[Report], list[WireError]]:
    """The valid reports of ``items`` in their order, and one error for each other one."""
    fast: list[tuple[int, _Report]] = []
    slow: list[int] = []
    for i, (key_uid, _cell, payload) in enumerate(items):
        try:
            r = _DECODE(payload) if len(payload) <= _LIMIT else None
        except (msgspec.DecodeError, msgspec.ValidationError, OverflowError, ValueError):
            r = None
        if (
            r is not None
            and r.v == SCHEMA_VERSION
            and r.uid == key_uid
            and 1 <= r.seq <= MAX_INT
            and r.status in _STATUSES
            and len(r.uid) <= MAX_UID_CHARS
            and r.uid.isprintable()  # no control characters (and a little more: slow path)
        ):
            fast.append((i, r))
        else:
            slow.append(i)
    if fast:
        # Time, position and velocity ranges over the whole batch; NaN fails them all.
        vals = np.array([(r.t, *r.pos, *r.vel) for _, r in fast], np.float64)
        ok = ((vals >= _LO) & (vals <= _HI)).all(axis=1)
        if not ok.all():
            slow += [fast[j][0] for j in np.nonzero(~ok)[0].tolist()]
            fast = [f for f, good in zip(fast, ok.tolist(), strict=True) if good]
    out: list[tuple[int, Report]] = list(fast)
    bad: list[WireError] = []
    for i in slow:
        key_uid, _cell, payload = items[i]
        try:
            msg = Telemetry.decode(payload)
        except WireError as exc:
            bad.append(exc)
            continue
        if msg.uid != key_uid:
            bad.append(
                WireError(
                    "uid_mismatch",
                    f"telemetry.uid {msg.uid!r} does not match the key's uid {key_uid!r}",
                )
            )
            continue
        out.append((i, msg))
    if slow:
        out.sort(key=lambda x: x[0])
    if not out:
        return [], bad
    lnglat = np.array([m.pos[:2] for _, m in out], np.float64)
    actual = geohash.encode(lnglat[:, 0], lnglat[:, 1], TELEMETRY_CELL_PRECISION)
    ok = actual == np.array([items[i][1] for i, _ in out])
    if ok.all():
        return [m for _, m in out], bad
    for j in np.nonzero(~ok)[0].tolist():
        i, m = out[j]
        bad.append(
            WireError(
                "cell_mismatch",
                f"telemetry from {m.uid!r}: its position ({m.pos[0]:.6f}, {m.pos[1]:.6f}) is "
                f"in cell {actual[j]}, not in its key's cell {items[i][1]}",
            )
        )
    return [m for (_, m), good in zip(out, ok.tolist(), strict=True) if good], bad
