"""Subscribers whose samples wait in a ring, taken in bulk by the thread that uses them.

A Python callback per sample makes Zenoh's receiving thread take the GIL for
every message; a node's worker busy with Python then loses the GIL to it
thousands of times a second (at 6,000 drones in dev mode, the difference
between 54 % and 98 % of commands within a second: ``docs/benchmarks.md``).
A ring is filled by Zenoh without Python, and the oldest samples go first
when it is full, which is what a stream of telemetry or commands wants: a
newer one replaces them.
"""

from __future__ import annotations

from typing import Any

import zenoh

__all__ = ["declare_ring", "take_waiting"]


def declare_ring(session: zenoh.Session, key_expr: str, capacity: int) -> Any:
    """A subscriber on ``key_expr`` keeping at most ``capacity`` samples for ``take_waiting``."""
    return session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))


def take_waiting(subscriber: Any, limit: int) -> list[zenoh.Sample]:
    """Every sample waiting in ``subscriber``'s ring (at most ``limit``), oldest first."""
    take = subscriber.try_recv
    samples = []
    while len(samples) < limit:
        sample = take()
        if sample is None:
            break
        samples.append(sample)
    return samples
