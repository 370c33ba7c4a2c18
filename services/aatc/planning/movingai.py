"""Moving AI grid benchmarks: read ``.map`` / ``.scen`` files and check the grid searches on them.

The Moving AI Lab benchmarks (N. Sturtevant, "Benchmarks for Grid-Based Pathfinding", IEEE
TCIAIG 4(2), 2012) give, for each start/goal pair, the optimal 8-connected length with
diagonal cost sqrt(2) and no corner cutting: exactly the graph ``aatc.planning.search.astar``
searches, so A* must reproduce every length.  Any-angle searches must come out at or below it.

This is the one planning module that reads files (the benchmark data); the checking itself,
``run_problems``, is pure.

Formats: a ``.map`` is ``type octile``, ``height H``, ``width W``, ``map``, then H lines of W
characters (``.`` ``G`` ``S`` passable; ``@`` ``O`` ``T`` ``W`` blocked).  A ``.scen`` is
``version 1`` then one problem a line: bucket, map name, width, height, start x, start y,
goal x, goal y, optimal length (x is the column, y the row).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aatc.planning.search import SEARCHES, SearchWorkspace, clearance_map

__all__ = ["MovingAIError", "Problems", "read_map", "read_scen", "run_problems"]

_PASSABLE = frozenset(".GS")
_BLOCKED = frozenset("@OTW")
_PASSABLE_CODES = np.array([ord(ch) for ch in sorted(_PASSABLE)], dtype=np.uint8)


class MovingAIError(ValueError):
    """A Moving AI file is malformed, or its problems do not fit its map."""


def read_map(path: str | Path) -> np.ndarray:
    """(H, W) bool traversable array of a ``.map`` file; row = the file's y."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MovingAIError(f"{path}: cannot read map: {exc}") from None
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) != 2:
            raise MovingAIError(
                f"{path}:{i + 1}: expected 'key value' header line, got {lines[i]!r}"
            )
        header[parts[0]] = parts[1]
        i += 1
    if i == len(lines):
        raise MovingAIError(f"{path}: no 'map' line")
    if header.get("type") != "octile":
        raise MovingAIError(f"{path}: type must be 'octile', got {header.get('type')!r}")
    try:
        h, w = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MovingAIError(f"{path}: header needs integer 'height' and 'width'") from None
    if h <= 0 or w <= 0:
        raise MovingAIError(f"{path}: height and width must be positive, got {h} x {w}")
    rows = lines[i + 1 : i + 1 + h]
    if len(rows) != h:
        raise MovingAIError(f"{path}: {len(rows)} map rows, header says height {h}")
    trav = np.zeros((h, w), dtype=np.bool_)
    for r, line in enumerate(rows):
        if len(line) != w:
            raise MovingAIError(f"{path}:{i + 2 + r}: row of {len(line)} characters, width is {w}")
        bad = set(line) - _PASSABLE - _BLOCKED
        if bad:
            raise MovingAIError(f"{path}:{i + 2 + r}: unknown terrain {''.join(sorted(bad))!r}")
        trav[r] = np.isin(np.frombuffer(line.encode("ascii"), dtype=np.uint8), _PASSABLE_CODES)
    return trav


@dataclass(frozen=True, eq=False)
class Problems:
    """A scenario file's problems as arrays (one row each)."""

    bucket: np.ndarray
    width: np.ndarray
    height: np.ndarray
    #: (N, 2) int (row, col) = (y, x).
    start_rc: np.ndarray
    goal_rc: np.ndarray
    optimal: np.ndarray
    #: Half a unit of the last digit the file printed for each optimal length: some files
    #: (dao/arena) print 6 significant digits, which is coarser than 1e-6 relative.
    printed_tolerance: np.ndarray

    def __len__(self) -> int:
        return len(self.optimal)


def read_scen(path: str | Path) -> Problems:
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise MovingAIError(f"{path}: cannot read scenario: {exc}") from None
    if not lines or lines[0].split() not in (["version", "1"], ["version", "1.0"]):
        raise MovingAIError(f"{path}:1: expected 'version 1'")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 9:
            raise MovingAIError(f"{path}:{n}: expected 9 fields, got {len(parts)}")
        try:
            ints = [int(parts[k]) for k in (0, 2, 3, 4, 5, 6, 7)]
            opt = float(parts[8])
        except ValueError:
            raise MovingAIError(f"{path}:{n}: non-numeric field in {line!r}") from None
        if not math.isfinite(opt) or opt < 0:
            raise MovingAIError(f"{path}:{n}: optimal length must be finite and >= 0, got {opt}")
        digits = parts[8].strip().partition(".")[2]
        rows.append((*ints, opt, 0.5 * 10.0 ** -len(digits)))
    if not rows:
        raise MovingAIError(f"{path}: no problems")
    a = np.array(rows, dtype=np.float64)
    ia = a[:, :7].astype(np.int64)
    return Problems(
        bucket=ia[:, 0],
        width=ia[:, 1],
        height=ia[:, 2],
        start_rc=ia[:, [4, 3]],
        goal_rc=ia[:, [6, 5]],
        optimal=a[:, 7],
        printed_tolerance=a[:, 8],
    )


def run_problems(
    trav: np.ndarray,
    problems: Problems,
    algorithm: str = "astar",
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Solve every problem with one grid search; compare with the optimal lengths.

    Returns ``problems``, ``solved``, ``max_abs_error`` and ``max_rel_error`` (path length vs
    the optimal octile length, meaningful for A*), ``matched`` (problems whose length equals
    the optimal to 1e-6 relative, or to the file's printed precision where that is coarser),
    ``mean_ratio`` / ``max_ratio`` (length over optimal; any-angle searches come out at or
    below 1), ``expanded`` (total), ``seconds`` (wall time of the searches alone) and
    ``setup_seconds`` (the clearance map and search arrays, made once per map).
    ``progress(done, total)`` is told about every hundredth of the way.
    """
    if algorithm not in SEARCHES:
        raise ValueError(f"unknown grid search {algorithm!r}; choose one of {', '.join(SEARCHES)}")
    h, w = trav.shape
    wrong = np.flatnonzero((problems.width != w) | (problems.height != h))
    if len(wrong):
        i = int(wrong[0])
        raise MovingAIError(
            f"problem {i}: made for a {problems.width[i]} x {problems.height[i]} map, "
            f"this map is {w} x {h}"
        )
    ends = np.concatenate([problems.start_rc, problems.goal_rc])
    outside = (ends[:, 0] < 0) | (ends[:, 0] >= h) | (ends[:, 1] < 0) | (ends[:, 1] >= w)
    if outside.any():
        i = int(np.flatnonzero(outside)[0]) % len(problems)
        raise MovingAIError(f"problem {i}: start or goal outside the {w} x {h} map")
    blocked = ~trav[ends[:, 0], ends[:, 1]]
    if blocked.any():
        i = int(np.flatnonzero(blocked)[0]) % len(problems)
        raise MovingAIError(f"problem {i}: start or goal on a blocked cell")
    search = SEARCHES[algorithm]
    trav = np.ascontiguousarray(trav, dtype=np.bool_)
    # One map, many searches: the clearance map and the search arrays are made once, as a
    # RoutePlanner does, and their set-up is not timed (it is reported apart).
    t0 = time.perf_counter()
    clearance = clearance_map(trav) if algorithm != "astar" else None
    ws = SearchWorkspace(trav.shape)
    setup = time.perf_counter() - t0
    search(trav, problems.start_rc[0], problems.start_rc[0], clearance, ws)  # compile
    n = len(problems)
    length = np.full(n, np.nan)
    expanded = 0
    every = max(1, n // 100)
    t0 = time.perf_counter()
    for i in range(n):
        res = search(trav, problems.start_rc[i], problems.goal_rc[i], clearance, ws)
        expanded += res.expanded
        if res.found:
            length[i] = res.length_cells
        if progress is not None and ((i + 1) % every == 0 or i + 1 == n):
            progress(i + 1, n)
    seconds = time.perf_counter() - t0
    solved = np.isfinite(length)
    opt = problems.optimal
    err = np.abs(length - opt)[solved]
    rel = (err / np.maximum(opt[solved], 1e-300))[opt[solved] > 0] if solved.any() else err
    ratio = (length / opt)[solved & (opt > 0)]
    tol = np.maximum(1e-6 * opt, problems.printed_tolerance * (1.0 + 1e-9))
    matched = solved & (np.abs(length - opt) <= tol)
    return {
        "map_cells": int(h * w),
        "algorithm": algorithm,
        "problems": int(n),
        "solved": int(solved.sum()),
        "max_abs_error": float(err.max()) if len(err) else 0.0,
        "max_rel_error": float(rel.max()) if len(rel) else 0.0,
        "matched": int(matched.sum()),
        "mean_ratio": float(ratio.mean()) if len(ratio) else 1.0,
        "max_ratio": float(ratio.max()) if len(ratio) else 1.0,
        "expanded": int(expanded),
        "seconds": float(seconds),
        "setup_seconds": float(setup),
    }
