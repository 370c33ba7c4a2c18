"""Live manned positions (``aatc adsb-feed``) into a node's area: one rule for the dev
node and every cluster member."""

from __future__ import annotations

from collections import Counter

from aatc.service.area import Area
from aatc.wire.live_manned import decode_live
from aatc.wire.messages import WireError

__all__ = ["take_live_manned"]


def take_live_manned(
    area: Area | None, payload: bytes, drops: Counter[str], served: Counter[str]
) -> WireError | None:
    """Hand the message's reports to ``area``'s live traffic (kept on the real-time clock
    only); a message that does not decode is counted in ``drops`` and returned, for the
    node to log in its own way.  An area without live traffic (no environment yet, or a
    lockstep bench whose simulated time the feed's clock does not match) counts it as
    ``live_manned_unused``."""
    try:
        _src, reports = decode_live(payload)
    except WireError as exc:
        drops[f"live_manned_{exc.code}"] += 1
        return exc
    if area is None or area.live_manned is None:
        drops["live_manned_unused"] += 1
        return None
    area.live_manned.update(reports)
    served["live_manned"] += len(reports)
    return None
