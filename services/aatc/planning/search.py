"""Grid searches for the global layer: A*, Basic Theta* and Lazy Theta* (numba-compiled).

They run over a bool ``traversable`` array (rows, cols); nodes are cell centres, 8-connected.
A diagonal move needs both orthogonal neighbours traversable (no corner cutting), which is
exactly the rule ``line_of_sight`` applies to a one-cell diagonal, so every edge of every path
has line of sight.

* ``astar``: octile heuristic, optimal over the 8-connected graph.
* ``theta_star``: Basic Theta* (Nash, Daniel, Koenig, Felner 2007): on relaxing a neighbour,
  try the expanding node's parent directly when it has line of sight.
* ``lazy_theta_star``: Lazy Theta* (Nash, Koenig, Tovey 2010): assume line of sight when
  relaxing, verify once when the node is expanded, and repair from the closed neighbours if not.

All three share one compiled kernel (``_search``, selected by ``mode``) and the segment
traversal below, to keep numba's compile time and signature count small.
A search needs g (float64), parent (int32 flat index) and closed (uint8) per cell
(``SearchWorkspace``: kept by a planner between searches and reset cell by cell, since
allocating them sweeps the whole grid), for the any-angle searches a uint8 clearance map (see
``_clearance``; also made once per grid), plus a binary heap with lazy deletion (stale entries
are skipped when popped).  Heap ties on f are broken
toward larger g, which keeps A* from flooding the many equal-f nodes of open terrain.

The exact segment/grid traversal (``_walk_one``) also lives here, though ``aatc.planning.grid``
uses it too (NFZ edge rasterisation, ``Grid.segments_clear``): numba's on-disk cache does not
notice edits to jitted functions in other modules, so all of them stay in this one file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "SEARCHES",
    "SearchResult",
    "SearchWorkspace",
    "astar",
    "clearance_map",
    "drop_collinear",
    "lazy_theta_star",
    "line_of_sight",
    "path_length",
    "theta_star",
    "update_clearance",
]

_ASTAR, _THETA, _LAZY = 0, 1, 2
_SQRT2 = math.sqrt(2.0)
#: f values closer than this are a tie (broken toward larger g).  Costs are sums of 1 and sqrt2
#: (or Euclidean lengths), so rounding makes truly equal f differ by a few ulp; 1e-9 absorbs that
#: while being far below any real difference between path lengths on grids of this size.
_F_EPS = 1e-9
#: Two crossing parameters closer than this count as an exact corner crossing.  Centre-to-centre
#: segments in cell units produce exactly equal parameters at true corners, so this only
#: matters for arbitrary float endpoints, where treating a near-corner as a corner is the
#: conservative choice.
_TIE_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class SearchResult:
    found: bool
    #: (K,2) int (row, col) from start to goal inclusive; empty if not found.
    cells: np.ndarray
    #: Path length in cell units (Euclidean between consecutive cells).
    length_cells: float
    #: Nodes expanded (popped and closed).
    expanded: int
    #: Line-of-sight checks (0 for A*).
    los_checks: int


# --------------------------------------------------------------------------------------------
# Exact segment traversal (numba).  Coordinates are in cell units: y along rows, x along cols;
# cell (r, c) is [c, c+1) x [r, r+1).  One kernel serves three uses so that there is a single
# definition of "the cells a segment touches" and few compiled signatures:
#   check mode (mark=False): is every touched cell != bad (and inside the array)?
#   mark mode  (mark=True):  set every touched in-array cell to `bad` (NFZ edge rasterisation).
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _visit(mask: np.ndarray, bad: bool, r: int, c: int) -> bool:
    """Check mode: is cell (r, c) acceptable?"""
    rows, cols = mask.shape
    if 0 <= r < rows and 0 <= c < cols:
        return mask[r, c] != bad
    # Outside the array nothing is known, so a checked segment leaving it is not clear.
    return False


@njit(cache=True)
def _touch_ok(mask: np.ndarray, bad: bool, r: int, c: int) -> bool:
    """Check mode, for a cell the segment only touches on its boundary: cells outside the array
    are ignored (the array's own edge is inside the grid)."""
    rows, cols = mask.shape
    return not (0 <= r < rows and 0 <= c < cols) or mask[r, c] != bad


@njit(cache=True)
def _point_ok(mask: np.ndarray, bad: bool, y: float, x: float) -> bool:
    """Check mode: every cell whose closed square contains (y, x) (up to 4 on a corner)."""
    r = math.floor(y)
    c = math.floor(x)
    r_lo = r - 1 if y == r else r
    c_lo = c - 1 if x == c else c
    for rr in range(r_lo, r + 1):
        for cc in range(c_lo, c + 1):
            if not _touch_ok(mask, bad, rr, cc):
                return False
    return True


@njit(cache=True)
def _walk_one(
    mask: np.ndarray,
    bad: bool,
    mark: bool,
    clear: np.ndarray,
    y0: float,
    x0: float,
    y1: float,
    x1: float,
) -> bool:
    """Walk the cells of segment (y0, x0)-(y1, x1); see the section comment.

    Check mode uses closed cells, i.e. touching counts: at an exact corner crossing both side
    cells are checked, an endpoint on a cell boundary checks the cells on both sides, and a
    segment running exactly along a grid line checks the cells on both sides of it.  Mark
    mode uses open cells: a cell is marked only if the segment passes through its interior (the
    midpoint of the segment's piece inside the cell is strictly inside), so an NFZ edge lying on
    a grid line does not spill into the neighbouring row or column.  Crossing parameters are
    computed afresh at each step (not accumulated), so ties are exact for centre-to-centre
    segments.

    Check mode may skip ahead using `clear` when it has mask's shape: a uint8 lower bound k on
    the Chebyshev distance (in cells) from each cell to the nearest bad or outside cell.  Every
    point within L-inf distance k - 0.5 of a cell's centre is then strictly inside good cells,
    and the current point is within 0.5 of its cell's centre, so advancing by an L-inf extent
    below k - 1 cannot touch a bad cell.  The result is the same as walking cell by cell; long
    lines of sight through open airspace cost a few jumps instead of thousands of cells.
    """
    rows, cols = mask.shape
    jump = not mark and clear.shape[0] == rows and clear.shape[1] == cols
    r = math.floor(y0)
    c = math.floor(x0)
    dx = x1 - x0
    dy = y1 - y0
    sx = 1 if dx > 0.0 else (-1 if dx < 0.0 else 0)
    sy = 1 if dy > 0.0 else (-1 if dy < 0.0 else 0)
    adx = abs(dx)
    ady = abs(dy)
    amax = max(adx, ady)
    t_prev = 0.0
    # Running exactly along a grid line touches the cells on its other side too.
    along_row_line = not mark and sy == 0 and y0 == r
    along_col_line = not mark and sx == 0 and x0 == c
    if not mark and not (_point_ok(mask, bad, y0, x0) and _point_ok(mask, bad, y1, x1)):
        return False
    # Each step advances at least one of r, c towards the end cell; +4 covers boundary touches.
    max_steps = abs(math.floor(x1) - c) + abs(math.floor(y1) - r) + 4
    for _ in range(max_steps):
        if not mark:
            if not _visit(mask, bad, r, c):
                return False
            if along_row_line and not _touch_ok(mask, bad, r - 1, c):
                return False
            if along_col_line and not _touch_ok(mask, bad, r, c - 1):
                return False
            if jump and amax > 0.0 and clear[r, c] >= 4:
                # 1.5 instead of 1: a safety allowance for rounding of the jump's end point.
                t_prev += (clear[r, c] - 1.5) / amax
                if t_prev >= 1.0:
                    return True
                r = math.floor(y0 + t_prev * dy)
                c = math.floor(x0 + t_prev * dx)
                continue
        if sx > 0:
            tx = (c + 1 - x0) / adx
        elif sx < 0:
            tx = (x0 - c) / adx
        else:
            tx = np.inf
        if sy > 0:
            ty = (r + 1 - y0) / ady
        elif sy < 0:
            ty = (y0 - r) / ady
        else:
            ty = np.inf
        if mark:
            tm = 0.5 * (t_prev + min(tx, ty, 1.0))
            xm = x0 + tm * dx
            ym = y0 + tm * dy
            if c < xm < c + 1 and r < ym < r + 1 and 0 <= r < rows and 0 <= c < cols:
                mask[r, c] = bad
        if tx > 1.0 and ty > 1.0:
            return True
        if abs(tx - ty) <= _TIE_EPS:
            # Exact corner: the segment touches both side cells at a point.  Checking them is
            # what stops an any-angle path from squeezing diagonally between two blocked cells.
            if not mark and not (_visit(mask, bad, r, c + sx) and _visit(mask, bad, r + sy, c)):
                return False
            r += sy
            c += sx
            t_prev = tx
        elif tx < ty:
            c += sx
            t_prev = tx
        else:
            r += sy
            t_prev = ty
    return True


@njit(cache=True)
def _walk_segments(mask: np.ndarray, bad: bool, mark: bool, seg: np.ndarray, out: np.ndarray):
    """Batch of `_walk_one` over seg rows (y0, x0, y1, x1); writes the check results to out."""
    rows, cols = mask.shape
    no_clearance = np.zeros((0, 0), dtype=np.uint8)
    for i in range(seg.shape[0]):
        y0 = seg[i, 0]
        x0 = seg[i, 1]
        y1 = seg[i, 2]
        x1 = seg[i, 3]
        if mark:
            # Clip to the array (plus one cell) first: an NFZ edge may run far outside the grid
            # and walking those cells would be wasted time (Liang-Barsky).
            t0 = 0.0
            t1 = 1.0
            dx = x1 - x0
            dy = y1 - y0
            ps = (-dx, dx, -dy, dy)
            qs = (x0 + 1.0, cols + 1.0 - x0, y0 + 1.0, rows + 1.0 - y0)
            keep = True
            for k in range(4):
                p = ps[k]
                q = qs[k]
                if p == 0.0:
                    if q < 0.0:
                        keep = False
                elif p < 0.0:
                    t0 = max(t0, q / p)
                else:
                    t1 = min(t1, q / p)
            if not keep or t0 > t1:
                out[i] = True
                continue
            x0, y0, x1, y1 = x0 + t0 * dx, y0 + t0 * dy, x0 + t1 * dx, y0 + t1 * dy
        out[i] = _walk_one(mask, bad, mark, no_clearance, y0, x0, y1, x1)


def _bool_c(a: np.ndarray) -> np.ndarray:
    """A C-contiguous, writable bool array: the one layout the kernels are compiled for."""
    a = np.ascontiguousarray(a, dtype=np.bool_)
    return a if a.flags.writeable else a.copy()


# --------------------------------------------------------------------------------------------
# Heap: parallel arrays (f, g, node); the root is the smallest f, ties to the largest g.
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _before(fa: float, ga: float, fb: float, gb: float) -> bool:
    if fa < fb - _F_EPS:
        return True
    if fb < fa - _F_EPS:
        return False
    return ga > gb


@njit(cache=True)
def _sift_up(hf: np.ndarray, hg: np.ndarray, hn: np.ndarray, i: int) -> None:
    f, g, n = hf[i], hg[i], hn[i]
    while i > 0:
        p = (i - 1) >> 1
        if not _before(f, g, hf[p], hg[p]):
            break
        hf[i], hg[i], hn[i] = hf[p], hg[p], hn[p]
        i = p
    hf[i], hg[i], hn[i] = f, g, n


@njit(cache=True)
def _sift_down(hf: np.ndarray, hg: np.ndarray, hn: np.ndarray, size: int) -> None:
    f, g, n = hf[0], hg[0], hn[0]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        right = child + 1
        if right < size and _before(hf[right], hg[right], hf[child], hg[child]):
            child = right
        if not _before(hf[child], hg[child], f, g):
            break
        hf[i], hg[i], hn[i] = hf[child], hg[child], hn[child]
        i = child
    hf[i], hg[i], hn[i] = f, g, n


@njit(cache=True)
def _los(trav: np.ndarray, clear: np.ndarray, ra: int, ca: int, rb: int, cb: int) -> bool:
    # Centre to centre in cell units; a cell is bad when trav is False.
    return _walk_one(trav, False, False, clear, ra + 0.5, ca + 0.5, rb + 0.5, cb + 0.5)


@njit(cache=True)
def _clearance(trav: np.ndarray) -> np.ndarray:
    """Chebyshev distance (cells, capped at 255) from each cell to the nearest non-traversable
    or outside cell; 0 on non-traversable cells.  Two-pass chamfer, exact for this metric.

    It lets line-of-sight checks jump across open airspace (see _walk_one); one byte per
    cell, and 255-cell jumps are plenty.
    """
    rows, cols = trav.shape
    d = np.zeros((rows, cols), dtype=np.uint8)
    for r in range(rows):
        for c in range(cols):
            if not trav[r, c]:
                continue
            m = 255
            if r == 0 or c == 0 or c == cols - 1:
                m = 0
            else:
                m = min(m, d[r - 1, c - 1], d[r - 1, c], d[r - 1, c + 1], d[r, c - 1])
            d[r, c] = min(m + 1, 255)
    for r in range(rows - 1, -1, -1):
        for c in range(cols - 1, -1, -1):
            if d[r, c] == 0:
                continue
            m = 255
            if r == rows - 1 or c == 0 or c == cols - 1:
                m = 0
            else:
                m = min(m, d[r + 1, c - 1], d[r + 1, c], d[r + 1, c + 1], d[r, c + 1])
            d[r, c] = min(d[r, c], m + 1)
    return d


@njit(cache=True)
def _search(
    trav: np.ndarray,
    clear: np.ndarray,
    g: np.ndarray,
    parent: np.ndarray,
    closed: np.ndarray,
    sr: int,
    sc: int,
    gr: int,
    gc: int,
    mode: int,
):
    """Returns (found, cells (K,2) int64, length, expanded, los_checks).

    ``clear`` is the clearance map of trav (``_clearance``) for the any-angle modes; a (0, 0)
    array makes them compute it.  g, parent, closed are a SearchWorkspace's arrays, in their
    reset state (inf, -1, 0); the search resets every cell it touched before returning.
    """
    rows, cols = trav.shape
    cap = 1024
    # Every cell whose g this search sets, to undo them at the end.
    touched = np.empty(cap, dtype=np.int32)
    n_touched = 0
    hf = np.empty(cap)
    hg = np.empty(cap)
    hn = np.empty(cap, dtype=np.int32)
    if mode != _ASTAR and clear.shape != trav.shape:
        clear = _clearance(trav)

    start = sr * cols + sc
    goal = gr * cols + gc
    g[start] = 0.0
    parent[start] = start
    touched[0] = start
    n_touched = 1
    dr0 = abs(gr - sr)
    dc0 = abs(gc - sc)
    if mode == _ASTAR:
        h0 = max(dr0, dc0) + (_SQRT2 - 1.0) * min(dr0, dc0)
    else:
        h0 = math.sqrt(dr0 * dr0 + dc0 * dc0)
    hf[0], hg[0], hn[0] = h0, 0.0, start
    size = 1
    expanded = 0
    los_checks = 0
    found = False

    while size > 0:
        gs, s = hg[0], hn[0]
        size -= 1
        if size > 0:
            hf[0], hg[0], hn[0] = hf[size], hg[size], hn[size]
            _sift_down(hf, hg, hn, size)
        if closed[s] or gs > g[s]:
            continue  # stale entry (lazy deletion)
        r = s // cols
        c = s - r * cols

        if mode == _LAZY:
            # Lazy Theta* SetVertex: the parent was assumed visible; verify now.
            p = parent[s]
            if p != s:
                los_checks += 1
                pr = p // cols
                if not _los(trav, clear, pr, p - pr * cols, r, c):
                    best = np.inf
                    best_p = -1
                    for dr in range(-1, 2):
                        for dc in range(-1, 2):
                            if dr == 0 and dc == 0:
                                continue
                            nr = r + dr
                            nc = c + dc
                            if nr < 0 or nr >= rows or nc < 0 or nc >= cols:
                                continue
                            if not trav[nr, nc]:
                                continue
                            if dr != 0 and dc != 0 and not (trav[r, nc] and trav[nr, c]):
                                continue
                            nb = nr * cols + nc
                            if not closed[nb]:
                                continue
                            cand = g[nb] + (_SQRT2 if dr != 0 and dc != 0 else 1.0)
                            if cand < best:
                                best = cand
                                best_p = nb
                    # s was reached from a closed neighbour, so best_p always exists.
                    if best_p >= 0:
                        g[s] = best
                        parent[s] = best_p

        closed[s] = 1
        expanded += 1
        if s == goal:
            found = True
            break

        gcur = g[s]
        p = parent[s]
        pr = p // cols
        pc = p - pr * cols
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                nr = r + dr
                nc = c + dc
                if nr < 0 or nr >= rows or nc < 0 or nc >= cols:
                    continue
                if not trav[nr, nc]:
                    continue
                diagonal = dr != 0 and dc != 0
                if diagonal and not (trav[r, nc] and trav[nr, c]):
                    continue  # no corner cutting
                nb = nr * cols + nc
                if closed[nb]:
                    continue
                step = _SQRT2 if diagonal else 1.0
                if mode == _ASTAR or p == s:
                    ng = gcur + step
                    np_ = s
                else:
                    er = nr - pr
                    ec = nc - pc
                    via_parent = g[p] + math.sqrt(er * er + ec * ec)
                    if mode == _THETA:
                        los_checks += 1
                        if _los(trav, clear, pr, pc, nr, nc):
                            ng = via_parent
                            np_ = p
                        else:
                            ng = gcur + step
                            np_ = s
                    else:
                        ng = via_parent
                        np_ = p
                if ng < g[nb]:
                    if g[nb] == np.inf:
                        if n_touched == touched.shape[0]:
                            grown = np.empty(2 * n_touched, dtype=np.int32)
                            grown[:n_touched] = touched[:n_touched]
                            touched = grown
                        touched[n_touched] = nb
                        n_touched += 1
                    g[nb] = ng
                    parent[nb] = np_
                    hr = abs(gr - nr)
                    hc = abs(gc - nc)
                    if mode == _ASTAR:
                        h = max(hr, hc) + (_SQRT2 - 1.0) * min(hr, hc)
                    else:
                        h = math.sqrt(hr * hr + hc * hc)
                    if size == cap:
                        cap *= 2
                        nf = np.empty(cap)
                        ngv = np.empty(cap)
                        nn = np.empty(cap, dtype=np.int32)
                        nf[:size] = hf[:size]
                        ngv[:size] = hg[:size]
                        nn[:size] = hn[:size]
                        hf, hg, hn = nf, ngv, nn
                    hf[size], hg[size], hn[size] = ng + h, ng, nb
                    _sift_up(hf, hg, hn, size)
                    size += 1

    cells = np.empty((0, 2), dtype=np.int64)
    length = 0.0
    if found:
        k = 1
        v = goal
        while v != start:
            v = parent[v]
            k += 1
        cells = np.empty((k, 2), dtype=np.int64)
        v = goal
        for i in range(k - 1, -1, -1):
            vr = v // cols
            cells[i, 0] = vr
            cells[i, 1] = v - vr * cols
            v = parent[v]
        for i in range(1, k):
            er = cells[i, 0] - cells[i - 1, 0]
            ec = cells[i, 1] - cells[i - 1, 1]
            length += math.sqrt(er * er + ec * ec)
    for i in range(n_touched):
        t = touched[i]
        g[t] = np.inf
        parent[t] = -1
        closed[t] = 0
    return found, cells, length, expanded, los_checks


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------


def _rc(rc: object, shape: tuple[int, int], what: str) -> tuple[int, int]:
    r, c = (int(v) for v in np.asarray(rc).reshape(2))
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        raise ValueError(f"{what} cell ({r}, {c}) is outside the grid of shape {shape}")
    return r, c


def clearance_map(traversable: np.ndarray) -> np.ndarray:
    """The uint8 clearance map the any-angle searches use (see ``_clearance``).

    Computing it costs a pass over the grid; a caller searching one grid many times computes
    it once and passes it to ``theta_star`` / ``lazy_theta_star``.
    """
    return _clearance(_bool_c(traversable))


def update_clearance(
    clearance: np.ndarray,
    old_traversable: np.ndarray,
    traversable: np.ndarray,
    within_rc: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """The clearance map of ``traversable`` from ``clearance``, that of ``old_traversable``
    (a grid that has since only lost traversable cells: a zone added), recomputed only
    round the cells that changed; ``within_rc`` (row0, row1, col0, col1): where they may
    have changed (default: anywhere).

    A value is capped at 255 cells, so only cells within 255 of a change can change;
    they are recomputed over a window 256 cells wider on each side, whose edges (taken
    for the grid's) are then too far to matter.  Exact: equal to ``clearance_map``.
    """
    trav, old = _bool_c(traversable), _bool_c(old_traversable)
    if trav.shape != old.shape:
        return clearance_map(trav)
    rows, cols = trav.shape
    w0, w1, v0, v1 = within_rc if within_rc is not None else (0, rows, 0, cols)
    t, o = trav[w0:w1, v0:v1], old[w0:w1, v0:v1]
    if (t & ~o).any():  # not only lost cells: redo it all
        return clearance_map(trav)
    changed = np.nonzero(o & ~t)
    if not len(changed[0]):
        return clearance
    cap = 255
    r0, r1 = w0 + int(changed[0].min()) - cap, w0 + int(changed[0].max()) + cap + 1
    c0, c1 = v0 + int(changed[1].min()) - cap, v0 + int(changed[1].max()) + cap + 1
    wr0, wr1 = max(0, r0 - cap - 1), min(rows, r1 + cap + 1)
    wc0, wc1 = max(0, c0 - cap - 1), min(cols, c1 + cap + 1)
    win = _clearance(np.ascontiguousarray(trav[wr0:wr1, wc0:wc1]))
    r0, r1, c0, c1 = max(0, r0), min(rows, r1), max(0, c0), min(cols, c1)
    out = clearance.copy()
    out[r0:r1, c0:c1] = win[r0 - wr0 : r1 - wr0, c0 - wc0 : c1 - wc0]
    return out


class SearchWorkspace:
    """The per-cell arrays of a search (g, parent, closed), kept between searches of one grid.

    Allocating and filling them costs a sweep of the whole grid (about 200 MB at 4000 x 4000);
    a search leaves them reset by undoing only the cells it touched, so a planner that keeps
    one pays for its searches' expansions, not for the grid's size.  Not thread-safe: one per
    planner (or thread).
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        rows, cols = (int(v) for v in shape)
        self.shape = (rows, cols)
        n = rows * cols
        self.g = np.full(n, np.inf)
        self.parent = np.full(n, -1, dtype=np.int32)
        self.closed = np.zeros(n, dtype=np.uint8)


def _run(
    traversable: np.ndarray,
    start_rc: object,
    goal_rc: object,
    mode: int,
    clearance: np.ndarray | None = None,
    workspace: SearchWorkspace | None = None,
) -> SearchResult:
    trav = _bool_c(traversable)
    if trav.ndim != 2:
        raise ValueError(f"traversable must be 2-D, got shape {trav.shape}")
    if trav.size >= 2**31:
        raise ValueError("grid too large for int32 node indices")
    sr, sc = _rc(start_rc, trav.shape, "start")
    gr, gc = _rc(goal_rc, trav.shape, "goal")
    if not (trav[sr, sc] and trav[gr, gc]):
        return SearchResult(False, np.empty((0, 2), dtype=np.int64), 0.0, 0, 0)
    clear = _NO_CLEARANCE
    if clearance is not None and mode != _ASTAR:
        if clearance.shape != trav.shape or clearance.dtype != np.uint8:
            raise ValueError(
                f"clearance must be a uint8 array of the grid's shape {trav.shape}, "
                f"got {clearance.dtype} {clearance.shape}"
            )
        clear = np.ascontiguousarray(clearance)
    ws = workspace or SearchWorkspace(trav.shape)
    if ws.shape != trav.shape:
        raise ValueError(f"workspace is for shape {ws.shape}, the grid is {trav.shape}")
    found, cells, length, expanded, los_checks = _search(
        trav, clear, ws.g, ws.parent, ws.closed, sr, sc, gr, gc, mode
    )
    return SearchResult(bool(found), cells, float(length), int(expanded), int(los_checks))


_NO_CLEARANCE = np.zeros((0, 0), dtype=np.uint8)


def astar(
    traversable: np.ndarray,
    start_rc: object,
    goal_rc: object,
    clearance: np.ndarray | None = None,
    workspace: SearchWorkspace | None = None,
) -> SearchResult:
    """Optimal 8-connected path (octile heuristic, no corner cutting); clearance is unused."""
    return _run(traversable, start_rc, goal_rc, _ASTAR, None, workspace)


def theta_star(
    traversable: np.ndarray,
    start_rc: object,
    goal_rc: object,
    clearance: np.ndarray | None = None,
    workspace: SearchWorkspace | None = None,
) -> SearchResult:
    """Basic Theta* any-angle path (Euclidean heuristic); clearance: see clearance_map."""
    return _run(traversable, start_rc, goal_rc, _THETA, clearance, workspace)


def lazy_theta_star(
    traversable: np.ndarray,
    start_rc: object,
    goal_rc: object,
    clearance: np.ndarray | None = None,
    workspace: SearchWorkspace | None = None,
) -> SearchResult:
    """Lazy Theta* any-angle path (one line-of-sight check per expansion)."""
    return _run(traversable, start_rc, goal_rc, _LAZY, clearance, workspace)


def line_of_sight(traversable: np.ndarray, a_rc: object, b_rc: object) -> bool:
    """Centre-to-centre visibility: False if the segment touches any non-traversable cell.

    Touching includes both side cells at an exact corner crossing, so a line of sight never
    slips diagonally between two blocked cells.  Cells outside the array are not traversable.
    """
    trav = _bool_c(traversable)
    a = np.asarray(a_rc, dtype=np.float64).reshape(2) + 0.5
    b = np.asarray(b_rc, dtype=np.float64).reshape(2) + 0.5
    seg = np.array([[a[0], a[1], b[0], b[1]]])
    out = np.zeros(1, dtype=np.bool_)
    _walk_segments(trav, False, False, seg, out)
    return bool(out[0])


def drop_collinear(cells: np.ndarray) -> np.ndarray:
    """Keep only the first, last and turning points of a path (for waypoint lists).

    A point is dropped when the incoming and outgoing steps point the same way (zero cross
    product, positive dot product); on an A* path that leaves one point per straight run.
    """
    cells = np.asarray(cells)
    if len(cells) <= 2:
        return cells.copy()
    d = np.diff(cells.astype(np.int64), axis=0)
    d_in, d_out = d[:-1], d[1:]
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    dot = (d_in * d_out).sum(axis=1)
    keep = np.ones(len(cells), dtype=np.bool_)
    keep[1:-1] = ~((cross == 0) & (dot > 0))
    return cells[keep]


def path_length(cells: np.ndarray) -> float:
    """Sum of Euclidean lengths between consecutive points (any units)."""
    cells = np.asarray(cells, dtype=np.float64)
    if len(cells) < 2:
        return 0.0
    return float(np.hypot(*np.diff(cells, axis=0).T).sum())


#: The grid searches by their ``aatc.scenario.model.PLANNER_ALGORITHMS`` names (the other name
#: there, ``exact``, is the polygon planner of ``aatc.planning.exact``).
SEARCHES: dict[str, Callable[..., SearchResult]] = {
    "astar": astar,
    "theta": theta_star,
    "lazy-theta": lazy_theta_star,
}
