"""The bulk telemetry decoder accepts exactly what the message's own decoder accepts.

``aatc.nodes.reports.decode_reports`` parses a batch with msgspec and checks ranges with
arrays, handing anything that fails to ``Telemetry.decode``.  Fuzzed batches (valid
reports, reports changed once, random values and bytes) must come out the same as one
``Telemetry.decode`` per report followed by the uid and cell checks: the same reports
kept, in their order, with the same fields, and the same error codes for the others.
"""

from __future__ import annotations

import random

from fuzzkit import derive
from nodes import START

from aatc.geo import geohash
from aatc.nodes.reports import decode_reports
from aatc.wire.keys import TELEMETRY_CELL_PRECISION
from aatc.wire.messages import Telemetry, WireError

BATCHES = 150
CELL = str(geohash.encode([START[0]], [START[1]], TELEMETRY_CELL_PRECISION)[0])


def _valid(uid: str) -> list[bytes]:
    p = tuple(float(x) for x in START)
    return [
        Telemetry(uid, 5, 3.0, p, (1.0, 0.5, 0.0)).encode(),
        Telemetry(uid, 2**53, 1e9, p, (-1000.0, 0.0, 1000.0), "emergency").encode(),
        Telemetry(uid, 1, 0.0, (p[0] + 0.5, p[1], -5.0), (0.0, 0.0, 0.0), "landed").encode(),
    ]


def _one_by_one(items: list[tuple[str, str, bytes]]) -> tuple[list[tuple], list[str]]:
    kept, codes = [], []
    for uid, cell, payload in items:
        try:
            m = Telemetry.decode(payload)
        except WireError as exc:
            codes.append(exc.code)
            continue
        if m.uid != uid:
            codes.append("uid_mismatch")
            continue
        got = str(geohash.encode([m.pos[0]], [m.pos[1]], TELEMETRY_CELL_PRECISION)[0])
        if got != cell:
            codes.append("cell_mismatch")
            continue
        kept.append((m.uid, m.seq, m.t, tuple(m.pos), tuple(m.vel), m.status))
    return kept, codes


def test_bulk_decoding_keeps_and_refuses_what_decoding_one_by_one_does() -> None:
    rng = random.Random(11)
    uids = ["d1", "drone 7/b", "\u00e9t\u00e9"]
    pool = [p for u in uids for p in _valid(u)]
    fast_share = 0
    for _ in range(BATCHES):
        items = []
        for _ in range(rng.randint(1, 40)):
            uid = rng.choice(uids)
            payload = rng.choice(_valid(uid)) if rng.random() < 0.5 else derive(rng, pool, pool)
            items.append((uid, CELL if rng.random() < 0.9 else "gcpvj0", payload))
        msgs, bad = decode_reports(items)
        want_kept, want_codes = _one_by_one(items)
        got = [(m.uid, m.seq, m.t, tuple(m.pos), tuple(m.vel), m.status) for m in msgs]
        assert got == want_kept
        assert sorted(e.code for e in bad) == sorted(want_codes)
        assert all(e.message for e in bad)
        fast_share += sum(not isinstance(m, Telemetry) for m in msgs)
    assert fast_share > 0, "the fast path never took a report"
