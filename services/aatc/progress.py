"""One progress bar for every long job (``aatc run``, precompute, tune, the load test...).

On a terminal the bar is one line, redrawn in place::

    precompute [##########....................] 40/120 patches, 3.1 patches/min, ETA 26 s

Elsewhere (a log file, a pipe, a container's log) it is quiet, or, with
``log_lines=True``, writes the same line at every tenth of the way and at
least every ``log_every_s`` seconds, so that a log stays readable.  Lines a
command prints meanwhile go through ``Progress.print``, which moves the bar out
of their way.  No project imports: every layer may use it.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]

_CLEAR = "\r\x1b[K"


class Progress:
    """A progress bar of ``total`` steps (None: a status line without a count)."""

    def __init__(
        self,
        label: str,
        total: int | None = None,
        unit: str = "",
        stream: TextIO | None = None,
        *,
        log_lines: bool = False,
        log_every_s: float = 60.0,
        eta: bool = False,
        width: int = 30,
    ) -> None:
        """``eta``: show the time spent and an estimate of the time left."""
        self.label = label
        self.total = total
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.log_lines = log_lines
        self.log_every_s = log_every_s
        self.eta = eta
        self.width = width
        self.done = 0
        self.extra = ""
        self.t0 = time.monotonic()
        self._drawn = False
        self._shown = ""
        self._last_tenth = -1
        self._last_line_at = -1.0

    # --- what the job tells it --------------------------------------------------------

    def update(self, done: int, total: int | None = None, extra: str | None = None) -> None:
        """``done`` steps of ``total`` (unchanged if None) are finished."""
        self.done = done
        if total is not None:
            self.total = total
        if extra is not None:
            self.extra = extra
        self._show()

    def advance(self, steps: int = 1, extra: str | None = None) -> None:
        self.update(self.done + steps, extra=extra)

    def note(self, extra: str) -> None:
        """What is being worked on now (shown after the count)."""
        self.update(self.done, extra=extra)

    def status(self, text: str) -> None:
        """A free status line (the load test's per-second figures), redrawn in place."""
        self.extra = text
        if self.tty:
            self._draw(text)
        elif self.log_lines:
            self._line(text)

    def __call__(self, done: int, total: int) -> None:
        """As a callback ``(done, total)`` (the tuner's evaluations)."""
        self.update(done, total)

    def print(self, text: str = "", end: str = "\n", file: TextIO | None = None) -> None:
        """Print a line of the command's output without tearing the bar."""
        out = sys.stdout if file is None else file
        if self._drawn:
            self.stream.write(_CLEAR)
            self.stream.flush()
            self._drawn = False
        out.write(text + end)
        out.flush()

    def close(self) -> None:
        """End the bar's line (a terminal keeps the final bar)."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # --- drawing ----------------------------------------------------------------------

    def elapsed_s(self) -> float:
        return time.monotonic() - self.t0

    def line(self) -> str:
        """The bar as text."""
        parts = [self.label]
        if self.total is not None:
            total = max(self.total, 0)
            filled = self.width * min(self.done, total) // total if total else self.width
            parts.append(f"[{'#' * filled}{'.' * (self.width - filled)}]")
            parts.append(f"{self.done}/{total}" + (f" {self.unit}" if self.unit else ""))
        text = " ".join(parts)
        if self.eta:
            el = self.elapsed_s()
            text += f", {el:.0f} s"
            if self.total and 0 < self.done < self.total:
                text += f", ~{el / self.done * (self.total - self.done):.0f} s left"
        return f"{text}, {self.extra}" if self.extra else text

    def _show(self) -> None:
        total = self.total or 0
        finished = total > 0 and self.done >= total
        if self.tty:
            self._draw(self.line())
            if finished:  # the finished bar stays, on a line of its own
                self.close()
            return
        if not self.log_lines:
            return
        tenth = self.done * 10 // total if total else 10
        now = self.elapsed_s()
        if tenth != self._last_tenth or finished or now - self._last_line_at >= self.log_every_s:
            self._last_tenth = tenth
            self._line(self.line())

    def _draw(self, text: str) -> None:
        if self._drawn and text == self._shown:
            return  # polled often: redraw only what changed
        self.stream.write(_CLEAR + text)
        self.stream.flush()
        self._drawn = True
        self._shown = text

    def _line(self, text: str) -> None:
        self._last_line_at = self.elapsed_s()
        self.stream.write(text + "\n")
        self.stream.flush()
