"""Per-drone sequence numbers: drop replayed and out-of-order telemetry.

Telemetry carries ``seq``, strictly increasing per drone from its
registration on.  A report whose seq is not above the last one *accepted*
is a replay (equal) or out of order (lower) and is dropped before it reaches
the service core.  Only accepted reports advance the counter, so a malformed
or refused message can never make a drone's next genuine report look old.
Gaps (lost messages) are fine.
"""

from __future__ import annotations

__all__ = ["SeqFilter"]


class SeqFilter:
    def __init__(self) -> None:
        self._last: dict[str, int] = {}

    def check(self, uid: str, seq: int) -> str | None:
        """None if ``seq`` is new for ``uid``, else the drop reason code."""
        last = self._last.get(uid)
        if last is None or seq > last:
            return None
        return "replayed_seq" if seq == last else "out_of_order_seq"

    def accept(self, uid: str, seq: int) -> None:
        self._last[uid] = max(seq, self._last.get(uid, 0))

    def last(self, uid: str) -> int:
        """The last accepted seq of ``uid`` (0 if none)."""
        return self._last.get(uid, 0)

    def reset(self, uid: str) -> None:
        """A new registration starts the drone's numbering afresh."""
        self._last.pop(uid, None)

    def clear(self) -> None:
        self._last.clear()

    def __len__(self) -> int:
        """Drones with a counter: nodes bound it by forgetting gone drones (``reset``)."""
        return len(self._last)
