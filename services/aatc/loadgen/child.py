"""A helper process of the load test, spawned with a queue it reports on.

The flooding drone and the registrar each run in a process of their own so
that their work does not share the flying loop's GIL.  Both are started the
same way (spawn, wait for the first word on their result queue) and stopped
the same way (join, then kill what did not end); this is that shape, once.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from collections.abc import Callable
from typing import Any

__all__ = ["Child"]


class Child:
    """``target(*args, out)`` in a spawned daemon process that reports on ``out``."""

    def __init__(self, target: Callable[..., None], args: tuple[Any, ...], name: str) -> None:
        self.out: Any = mp.get_context("spawn").Queue()
        self._target, self._args, self._name = target, args, name
        self._proc: Any = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self, timeout_s: float) -> tuple[str, Any] | None:
        """Start it and return its first report, or None if none came in ``timeout_s``."""
        self._proc = mp.get_context("spawn").Process(
            target=self._target, args=(*self._args, self.out), name=self._name, daemon=True
        )
        self._proc.start()
        try:
            return self.out.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def join(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for it to end; kill it if it has not."""
        if self._proc is None:
            return
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)
