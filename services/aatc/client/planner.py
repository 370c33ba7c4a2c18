"""Ask a global planner replica for a route (``aatc/planner/route``; docs/protocol.md).

::

    from aatc.client import connect
    from aatc.client.planner import request_route

    with connect(["tcp/127.0.0.1:7447"]) as client:
        reply = request_route(client, [(-0.13, 51.51, 60.0), (-1.25, 51.72, 60.0)])
        print(reply.status, reply.length_m, reply.patches, reply.node)

Whichever replica is alive answers; a refused request raises ``ServiceError`` (its code and
message name the field), no replica at all ``ServiceUnavailableError``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from aatc.client.core import Client
from aatc.wire import keys
from aatc.wire.messages import RouteReply, RouteRequest

__all__ = ["ROUTE_TIMEOUT_S", "request_route"]

#: A long route with a cold cache takes up to about a second; leave room for a busy replica.
ROUTE_TIMEOUT_S = 30.0


def request_route(
    client: Client,
    waypoints: Sequence[Sequence[float]] | np.ndarray,
    mode: str = "auto",
    uid: str | None = None,
    timeout_s: float = ROUTE_TIMEOUT_S,
) -> RouteReply:
    """The route through ``waypoints`` ([lng, lat, alt], start first) from one replica."""
    payload = RouteRequest(np.asarray(waypoints, dtype=np.float64), mode, uid).encode()
    return RouteReply.decode(client.query(keys.PLANNER_ROUTE, payload, timeout_s))
