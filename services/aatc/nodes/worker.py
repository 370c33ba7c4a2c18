"""The worker structure every AATC node shares: an inbox, one worker thread, error replies.

Zenoh calls a node's callbacks on its own threads, and they must never block nor
call back into Zenoh.  So the dev node's service, each frontend and each area member
have one shape, ``NodeWorker``:

* the callbacks put what came (a query, a message) into ``_inbox``; one worker
  thread owns all the node's state (no locks) and takes the inbox in turn;
* a query is answered with the node's reply, or an error reply naming what is wrong
  (``aatc.wire.messages.ErrorReply``, with its retry-after if any), counted by its
  code (``_answer``, ``_reply_error``);
* a message that cannot be accepted is dropped, counted by code and logged, at most
  one line per reason every few seconds so that a flood cannot flood the log
  (``_drop``, ``_log_bad``);
* no exception stops the worker: a bug is counted as ``internal``, logged with its
  traceback, and the node goes on serving (``_internal``).

The nodes only adapt their core to this: which inbox items they take and how they
answer each query.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from aatc.wire.guard import DropLog
from aatc.wire.messages import ErrorReply, WireError

__all__ = ["NodeWorker"]


class NodeWorker:
    """Base of a node: its inbox, stop flag, counters and error handling.

    ``label`` names the node in every log line (``service node svc-1``, ``frontend
    fe-1``, ``area a1``).  ``drops`` counts the messages dropped, ``served`` what was
    done; refused queries are counted in ``refusals`` (default ``drops``).
    """

    def __init__(
        self, label: str, logger: logging.Logger, refusals: Counter[str] | None = None
    ) -> None:
        self.label = label
        self._log = logger
        self.drops: Counter[str] = Counter()
        self.served: Counter[str] = Counter()
        self._refusals = self.drops if refusals is None else refusals
        self._inbox: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._drop_log = DropLog()

    def _internal(self, what: str = "") -> None:
        """In an ``except`` block: a bug, counted and logged with its traceback."""
        self._refusals["internal"] += 1
        self._log.exception("%s: internal error%s (still serving)", self.label,
                            f" {what}" if what else "")  # fmt: skip

    @staticmethod
    def _payload(query: Any) -> bytes:
        return query.payload.to_bytes() if query.payload is not None else b""

    def _answer(self, query: Any, kind: str, answer: Callable[[bytes], bytes]) -> None:
        """Reply to ``query`` with ``answer(payload)``, or with the error it raised; the
        reply is final when the query is dropped, right after (``with query``)."""
        with query:
            try:
                query.reply(query.key_expr, answer(self._payload(query)))
            except Exception as exc:
                self._reply_error(query, kind, exc)

    def _reply_error(self, query: Any, kind: str, exc: Exception) -> None:
        if isinstance(exc, WireError):
            self._refusals[exc.code] += 1
            self._log_bad(f"refused a {kind} query", exc, self._refusals[exc.code])
            query.reply_err(ErrorReply.of(exc).encode())
        else:
            self._internal(f"on a {kind} query")
            query.reply_err(ErrorReply("internal", f"internal error: {exc}").encode())

    def _drop(self, exc: WireError, what: str = "telemetry dropped") -> None:
        self.drops[exc.code] += 1
        self._log_bad(what, exc, self.drops[exc.code])

    def _log_bad(self, what: str, exc: WireError, count: int) -> None:
        # Per reason: the first one, then at most one line every few seconds.
        n = self._drop_log.note(f"{what}/{exc.code}", time.monotonic())
        if n is not None:
            self._log.warning("%s: %s (%s #%d, %d since the last line): %s", self.label, what,
                              exc.code, count, n, exc.message)  # fmt: skip
