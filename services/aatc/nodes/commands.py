"""A tick's commands out to their drones: each encoded and put on its drone's own key.

The dev node and an area's active member (real time) both command drones directly,
one message per drone by the nature of the link (``docs/protocol.md``, ``command``).
What differs is only how each numbers its commands (the dev node per drone, a member
by the tick, alike on both members of a pair); the encoding and the puts are here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import zenoh

from aatc.service.types import CommandBatch
from aatc.wire import keys
from aatc.wire.messages import command_bytes

__all__ = ["put_commands"]


def put_commands(
    session: zenoh.Session,
    key_cache: dict[str, zenoh.KeyExpr],
    cmds: CommandBatch,
    seqs: Sequence[int],
    ticks: Sequence[float],
    node: str,
    term: int,
    epoch: int,
) -> None:
    """Put command ``i`` of ``cmds`` with seq ``seqs[i]`` and tick ``ticks[i]`` on its
    drone's key, from ``node`` in ``term`` of session ``epoch``.

    A plain put on a cached key (``key_cache``, the node's): declaring a publisher per
    drone costs about a millisecond each (10 s of stall for 10,000 new drones), and
    thousands of declared publishers slow every other put of the session."""
    vel = cmds.vel_enu_mps.tolist()
    wp = cmds.next_waypoint.tolist()
    has_wp = np.isfinite(cmds.next_waypoint).all(axis=1).tolist()
    kind = cmds.kind.tolist()
    wi = cmds.waypoint_index.tolist()
    reason = cmds.reason
    put, block = session.put, zenoh.CongestionControl.BLOCK
    for i, uid in enumerate(cmds.uids):
        key = key_cache.get(uid)
        if key is None:
            key = key_cache[uid] = zenoh.KeyExpr(keys.drone_command(uid))
        payload = command_bytes(
            uid, seqs[i], ticks[i], kind[i], vel[i], wp[i] if has_wp[i] else None, wi[i],
            reason[i], node, term, epoch,
        )  # fmt: skip
        put(key, payload, congestion_control=block)
