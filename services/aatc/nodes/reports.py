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

Pure: no Zenoh, no node state.  A malformed report costs that report only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from aatc.geo import geohash
from aatc.wire.keys import TELEMETRY_CELL_PRECISION
from aatc.wire.messages import Telemetry, WireError

__all__ = ["KeyedPayload", "decode_reports"]

#: A report as admitted from its key: (the key's uid, the key's cell, the payload).
KeyedPayload = tuple[str, str, bytes]


def decode_reports(items: Sequence[KeyedPayload]) -> tuple[list[Telemetry], list[WireError]]:
    """The valid reports of ``items`` in their order, and one error for each other one."""
    msgs: list[Telemetry] = []
    cells: list[str] = []
    bad: list[WireError] = []
    for key_uid, key_cell, payload in items:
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
        msgs.append(msg)
        cells.append(key_cell)
    if not msgs:
        return msgs, bad
    lnglat = np.array([m.pos[:2] for m in msgs], np.float64)
    actual = geohash.encode(lnglat[:, 0], lnglat[:, 1], TELEMETRY_CELL_PRECISION)
    ok = actual == np.array(cells)
    if ok.all():
        return msgs, bad
    for i in np.nonzero(~ok)[0].tolist():
        m = msgs[i]
        bad.append(
            WireError(
                "cell_mismatch",
                f"telemetry from {m.uid!r}: its position ({m.pos[0]:.6f}, {m.pos[1]:.6f}) is "
                f"in cell {actual[i]}, not in its key's cell {cells[i]}",
            )
        )
    return [m for m, good in zip(msgs, ok.tolist(), strict=True) if good], bad
