"""A live zone (an operator's ``airspace`` message) into a node's area: one rule for the
dev node and every cluster member."""

from __future__ import annotations

from aatc.service.area import Area
from aatc.service.geofence import ZoneError
from aatc.wire.messages import AirspaceRequest, WireError

__all__ = ["take_zone"]


def take_zone(area: Area, req: AirspaceRequest, who: str = "") -> None:
    """Add, change or remove ``req``'s zone in ``area``; a bad zone (``bad_zone``) or the
    remove of one it does not hold (``unknown_zone``) changes nothing.  ``who`` starts the
    error message (``"area a1: "``)."""
    try:
        if req.op == "add":
            area.add_zone(
                req.zone_id, req.polygon, lower_m=req.lower_m, upper_m=req.upper_m,
                start_s=req.start_s, end_s=req.end_s,
            )  # fmt: skip
        elif req.zone_id not in area.zones:
            raise WireError("unknown_zone", f"{who}zone {req.zone_id!r}: no such live zone")
        else:
            area.remove_zone(req.zone_id)
    except ZoneError as exc:
        raise WireError("bad_zone", f"{who}{exc}") from None
