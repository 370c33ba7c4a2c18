"""Exact any-angle route planning: shortest paths among the margin-inflated NFZ polygons.

This is the reference every grid planner is measured against, and (being both exact and fast)
the production planner.  It works on the polygons, not on a raster:

1. **Free space.**  Every NFZ is inflated by the margin (``shapely.buffer``), the inflated
   zones are unioned, and free space is the planning box minus that union.  A buffer's round
   corners are polygons whose chords lie *inside* the true circle, so the buffer distance is
   ``margin / cos(pi / (4 * arc_segments))``: the polygon then circumscribes the arcs and every
   point of its boundary is at least ``margin`` from the NFZ.  The price is length: wrapping
   round a circumscribed polygon instead of the arc is longer by at most a factor
   ``tan(a) / a`` with ``a = pi / (4 * arc_segments)`` on the wrapped arcs (1 + 8.0e-4 at
   the default 16 segments per quarter circle), and arcs are a small part of a route, so
   routes are exact to well within 0.1 %.
2. **Tangent visibility graph.**  A shortest path among polygons bends only at convex corners
   of the obstacles (reflex corners of free space), and leaves each bend along a line tangent
   to the obstacle there.  Nodes are those corners; an edge joins two of them when the segment
   is tangent at both ends and stays in free space.  The tangency test is four orientation
   signs, so it prunes almost every pair before the (costlier) visibility test.
3. **Query.**  Start and goal are joined to every corner they see (tangent at the corner end),
   then A* (Euclidean heuristic, exact) runs over the graph.  A start or goal inside the margin
   band but outside every NFZ first escapes along the shortest straight segment to free space.

Visibility of a segment: it must not properly cross any boundary edge; where it passes exactly
through boundary vertices, each piece between them must not lie inside an obstacle (this
catches a segment that enters and leaves an obstacle through two of its corners without
crossing an edge).  Everything runs in numba; building the graph for 34 zones over 40 km takes
a fraction of a second and a query about a millisecond (``docs/benchmarks.md``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

from aatc.planning.result import (
    PlanResult,
    PlanStatus,
    as_point,
    failure,
    fmt_xy,
    plan_through,
    polyline_length,
)

__all__ = ["DEFAULT_ARC_SEGMENTS", "ExactPlanner", "VisibilityGraph"]

#: Buffer vertices per quarter circle (shapely's ``quad_segs``): see the module docstring.
DEFAULT_ARC_SEGMENTS = 16
#: Distances (metres) below this count as zero in the geometric predicates.  Coordinates are up
#: to ~50 km, so float64 rounding of an orientation is ~1e-11 m: 1e-7 m is far above noise and
#: far below anything that matters for a route.
_EPS = 1e-7


# --------------------------------------------------------------------------------------------
# Geometry kernels (numba).  Boundary = all rings of free space, each oriented so that free
# space is on its left; edge k runs from vertex k to vertex nxt[k].
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _side(ax: float, ay: float, bx: float, by: float, px: float, py: float, inv: float) -> float:
    """Signed distance of p from the line a->b (positive: left); inv = 1 / |b - a|."""
    return ((bx - ax) * (py - ay) - (by - ay) * (px - ax)) * inv


@njit(cache=True)
def _strictly_in_obstacle(
    px: float, py: float, ex0: np.ndarray, ey0: np.ndarray, ex1: np.ndarray, ey1: np.ndarray
) -> bool:
    """p is outside free space by more than _EPS (even-odd over every boundary ring)."""
    inside_free = False
    for k in range(ex0.shape[0]):
        ax, ay, bx, by = ex0[k], ey0[k], ex1[k], ey1[k]
        # Distance to the edge: a point on the boundary is not strictly inside anything.
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        t = 0.0 if ll == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / ll))
        qx, qy = ax + t * dx - px, ay + t * dy - py
        if qx * qx + qy * qy <= _EPS * _EPS:
            return False
        if (ay > py) != (by > py):
            xc = ax + (py - ay) * dx / dy
            if xc > px:
                inside_free = not inside_free
    return not inside_free


@njit(cache=True)
def _visible(
    px: float,
    py: float,
    qx: float,
    qy: float,
    ex0: np.ndarray,
    ey0: np.ndarray,
    ex1: np.ndarray,
    ey1: np.ndarray,
    einv: np.ndarray,
) -> bool:
    """Segment p-q stays in (closed) free space; see the module docstring."""
    dx, dy = qx - px, qy - py
    length = math.sqrt(dx * dx + dy * dy)
    if length <= _EPS:
        return True
    inv = 1.0 / length
    xmin, xmax = min(px, qx) - _EPS, max(px, qx) + _EPS
    ymin, ymax = min(py, qy) - _EPS, max(py, qy) + _EPS
    # Parameters (along p-q) of boundary vertices lying on the segment's interior.
    ts = np.empty(8)
    nt = 0
    for k in range(ex0.shape[0]):
        ax, ay, bx, by = ex0[k], ey0[k], ex1[k], ey1[k]
        if max(ax, bx) < xmin or min(ax, bx) > xmax or max(ay, by) < ymin or min(ay, by) > ymax:
            continue
        sa = _side(px, py, qx, qy, ax, ay, inv)
        sb = _side(px, py, qx, qy, bx, by, inv)
        if abs(sa) <= _EPS:
            # Vertex a lies on the line; record it when strictly between p and q.
            t = ((ax - px) * dx + (ay - py) * dy) * inv * inv
            if t * length > _EPS and (1.0 - t) * length > _EPS:
                if nt == ts.shape[0]:
                    grown = np.empty(2 * nt)
                    grown[:nt] = ts
                    ts = grown
                ts[nt] = t
                nt += 1
            continue
        if abs(sb) <= _EPS or (sa > 0.0) == (sb > 0.0):
            continue  # b is recorded by the next edge (it is that edge's a) or no crossing
        e_inv = einv[k]
        sp = _side(ax, ay, bx, by, px, py, e_inv)
        sq = _side(ax, ay, bx, by, qx, qy, e_inv)
        if abs(sp) > _EPS and abs(sq) > _EPS and (sp > 0.0) != (sq > 0.0):
            return False  # proper crossing
    if nt == 0:
        return True
    # Passing through vertices: each piece between them must not lie inside an obstacle.
    tt = np.sort(ts[:nt])
    prev = 0.0
    for i in range(nt + 1):
        cur = tt[i] if i < nt else 1.0
        if (cur - prev) * length > _EPS:
            tm = 0.5 * (prev + cur)
            if _strictly_in_obstacle(px + tm * dx, py + tm * dy, ex0, ey0, ex1, ey1):
                return False
        prev = cur
    return True


@njit(cache=True)
def _tangent_at(
    vx: np.ndarray, vy: np.ndarray, prv: np.ndarray, nxt: np.ndarray, u: int, qx: float, qy: float
) -> bool:
    """The line from corner u towards q leaves both of u's boundary neighbours on one side.

    Only such lines can carry a shortest path that bends at u.
    """
    ux, uy = vx[u], vy[u]
    dx, dy = qx - ux, qy - uy
    length = math.sqrt(dx * dx + dy * dy)
    if length <= _EPS:
        return False
    inv = 1.0 / length
    a = prv[u]
    b = nxt[u]
    sa = _side(ux, uy, qx, qy, vx[a], vy[a], inv)
    sb = _side(ux, uy, qx, qy, vx[b], vy[b], inv)
    return not ((sa > _EPS and sb < -_EPS) or (sa < -_EPS and sb > _EPS))


@njit(cache=True)
def _build_edges(
    vx: np.ndarray,
    vy: np.ndarray,
    prv: np.ndarray,
    nxt: np.ndarray,
    corners: np.ndarray,
    ex0: np.ndarray,
    ey0: np.ndarray,
    ex1: np.ndarray,
    ey1: np.ndarray,
    einv: np.ndarray,
):
    """Visibility edges among corners, tangent at both ends: (i, j) index pairs into corners
    with their lengths, and the number of visibility tests made."""
    n = corners.shape[0]
    cap = 1024
    ei = np.empty(cap, dtype=np.int64)
    ej = np.empty(cap, dtype=np.int64)
    m = 0
    tests = 0
    for a in range(n):
        u = corners[a]
        for b in range(a + 1, n):
            v = corners[b]
            if not _tangent_at(vx, vy, prv, nxt, u, vx[v], vy[v]):
                continue
            if not _tangent_at(vx, vy, prv, nxt, v, vx[u], vy[u]):
                continue
            tests += 1
            if not _visible(vx[u], vy[u], vx[v], vy[v], ex0, ey0, ex1, ey1, einv):
                continue
            if m == cap:
                cap *= 2
                ni = np.empty(cap, dtype=np.int64)
                nj = np.empty(cap, dtype=np.int64)
                ni[:m] = ei[:m]
                nj[:m] = ej[:m]
                ei, ej = ni, nj
            ei[m] = a
            ej[m] = b
            m += 1
    return ei[:m].copy(), ej[:m].copy(), tests


@njit(cache=True)
def _point_links(
    px: float,
    py: float,
    vx: np.ndarray,
    vy: np.ndarray,
    prv: np.ndarray,
    nxt: np.ndarray,
    corners: np.ndarray,
    ex0: np.ndarray,
    ey0: np.ndarray,
    ex1: np.ndarray,
    ey1: np.ndarray,
    einv: np.ndarray,
):
    """(bool mask over corners that a free point p sees tangentially, visibility tests)."""
    n = corners.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    tests = 0
    for a in range(n):
        u = corners[a]
        if not _tangent_at(vx, vy, prv, nxt, u, px, py):
            continue
        tests += 1
        out[a] = _visible(px, py, vx[u], vy[u], ex0, ey0, ex1, ey1, einv)
    return out, tests


@njit(cache=True)
def _astar_graph(
    cx: np.ndarray,
    cy: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    weights: np.ndarray,
    s_link: np.ndarray,
    g_link: np.ndarray,
    sx: float,
    sy: float,
    gx: float,
    gy: float,
):
    """A* from start to goal over corners (CSR graph) plus the start/goal links.

    Nodes 0..n-1 are the corners, n the start, n + 1 the goal (reached from any corner with
    g_link set).
    Returns (found, corner indices of the path in order, length, expanded).
    """
    n = cx.shape[0]
    start = n
    goal = n + 1
    g = np.full(n + 2, np.inf)
    parent = np.full(n + 2, -1, dtype=np.int64)
    closed = np.zeros(n + 2, dtype=np.bool_)
    # Binary heap of (f, node) with lazy deletion; small graphs, so plain arrays grow rarely.
    cap = 64
    hf = np.empty(cap)
    hn = np.empty(cap, dtype=np.int64)
    g[start] = 0.0
    hf[0] = math.hypot(gx - sx, gy - sy)
    hn[0] = start
    size = 1
    expanded = 0
    while size > 0:
        u = hn[0]
        size -= 1
        if size > 0:
            # sift down the last element from the root
            lf, ln = hf[size], hn[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and hf[c + 1] < hf[c]:
                    c += 1
                if hf[c] >= lf:
                    break
                hf[i], hn[i] = hf[c], hn[c]
                i = c
            hf[i], hn[i] = lf, ln
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            break
        if u == start:
            ux, uy = sx, sy
        else:
            ux, uy = cx[u], cy[u]
        # Neighbours: the start links to s_link corners; a corner to its CSR row and the goal.
        count = n if u == start else indptr[u + 1] - indptr[u] + 1
        for k in range(count):
            if u == start:
                if not s_link[k]:
                    continue
                v = k
                w = math.hypot(cx[v] - ux, cy[v] - uy)
            elif k < count - 1:
                v = indices[indptr[u] + k]
                w = weights[indptr[u] + k]
            else:
                if not g_link[u]:
                    continue
                v = goal
                w = math.hypot(gx - ux, gy - uy)
            if closed[v]:
                continue
            ng = g[u] + w
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                h = 0.0 if v == goal else math.hypot(gx - cx[v], gy - cy[v])
                if size == cap:
                    cap *= 2
                    nf = np.empty(cap)
                    nn = np.empty(cap, dtype=np.int64)
                    nf[:size] = hf[:size]
                    nn[:size] = hn[:size]
                    hf, hn = nf, nn
                # sift up
                i = size
                fv = ng + h
                while i > 0:
                    p = (i - 1) >> 1
                    if hf[p] <= fv:
                        break
                    hf[i], hn[i] = hf[p], hn[p]
                    i = p
                hf[i], hn[i] = fv, v
                size += 1
    if not closed[goal]:
        return False, np.empty(0, dtype=np.int64), np.inf, expanded
    k = 0
    v = parent[goal]
    while v != start:
        k += 1
        v = parent[v]
    path = np.empty(k, dtype=np.int64)
    v = parent[goal]
    for i in range(k - 1, -1, -1):
        path[i] = v
        v = parent[v]
    return True, path, g[goal], expanded


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------


def _clean_zones(polygons: Sequence[shapely.Geometry]) -> list[shapely.Geometry]:
    """Valid areal (or, for degenerate input, linear) geometries; raises on other types."""
    out = []
    for i, geom in enumerate(polygons):
        if geom is None or geom.is_empty:
            continue
        if not isinstance(geom, shapely.Polygon | shapely.MultiPolygon):
            raise ValueError(f"no-fly zone {i} must be a polygon, got {geom.geom_type}")
        # A self-intersecting ring becomes its even-odd pieces; a zero-area one its outline
        # (a line, which buffering inflates like any other zone): the same cells the grid's
        # rasteriser blocks.
        out.append(geom if geom.is_valid else shapely.make_valid(geom))
    return out


def _rings(free: shapely.Geometry) -> list[np.ndarray]:
    """Every ring of free space as an (n, 2) open vertex array, free space on its left."""
    parts = free.geoms if hasattr(free, "geoms") else [free]
    rings = []
    for part in parts:
        if not isinstance(part, shapely.Polygon) or part.is_empty:
            continue
        # orient(sign=1): exterior counter-clockwise, holes clockwise: interior on the left.
        part = orient(part, 1.0)
        for ring in (part.exterior, *part.interiors):
            xy = np.asarray(ring.coords, dtype=np.float64)[:-1, :2]
            # Drop repeated vertices: a zero-length edge has no direction to test against.
            keep = np.any(xy != np.roll(xy, 1, axis=0), axis=1)
            xy = xy[keep]
            if len(xy) >= 3:
                rings.append(xy)
    return rings


@dataclass(frozen=True, eq=False)
class _Query:
    found: bool
    corners: np.ndarray
    length: float
    expanded: int
    tests: int


class VisibilityGraph:
    """The tangent visibility graph of free space (see the module docstring).

    ``bounds_xy_m`` is the planning box (xmin, ymin, xmax, ymax): routes stay inside it, as
    grid routes stay inside their grid.
    """

    def __init__(
        self,
        polygons: Sequence[shapely.Geometry],
        margin_m: float,
        bounds_xy_m: tuple[float, float, float, float],
        arc_segments: int = DEFAULT_ARC_SEGMENTS,
    ) -> None:
        margin_m = float(margin_m)
        if not (math.isfinite(margin_m) and margin_m >= 0.0):
            raise ValueError(f"margin must be finite and >= 0, got {margin_m}")
        if int(arc_segments) < 1:
            raise ValueError(f"arc_segments must be >= 1, got {arc_segments}")
        if len(bounds_xy_m) != 4 or not all(math.isfinite(float(b)) for b in bounds_xy_m):
            raise ValueError(f"bounds must be 4 finite numbers, got {bounds_xy_m}")
        xmin, ymin, xmax, ymax = (float(b) for b in bounds_xy_m)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds are empty: {bounds_xy_m}")
        self.margin_m = margin_m
        self.bounds_xy_m = (xmin, ymin, xmax, ymax)
        self.arc_segments = int(arc_segments)
        zones = _clean_zones(polygons)
        self.nfz = shapely.union_all(zones) if zones else shapely.Polygon()
        box = shapely.box(xmin, ymin, xmax, ymax)
        inflated = self.nfz
        if zones and margin_m > 0.0:
            # Circumscribe the arcs, so that every boundary point is >= margin from the NFZ.
            # GEOS also simplifies its offset curves a little (up to ~1 % of the distance), so
            # the clearance is measured and the distance grown until it holds.
            r = margin_m / math.cos(math.pi / (4 * self.arc_segments))
            for _ in range(8):
                inflated = shapely.buffer(self.nfz, r, quad_segs=self.arc_segments)
                got = float(shapely.distance(inflated.boundary, self.nfz))
                if got >= margin_m:
                    break
                r *= (margin_m / max(got, 1e-9 * margin_m)) * (1.0 + 1e-9)
            else:
                raise ValueError(f"cannot inflate the no-fly zones by {margin_m} m")
        self.inflate_m = r if zones and margin_m > 0.0 else 0.0
        self.inflated = inflated
        free = box.difference(inflated) if not inflated.is_empty else box
        self.free = free
        self._parts = [p for p in getattr(free, "geoms", [free]) if not p.is_empty]
        for p in self._parts:
            shapely.prepare(p)
        shapely.prepare(self.nfz)
        shapely.prepare(free)

        rings = _rings(free)
        if rings:
            xy = np.concatenate(rings)
            sizes = np.array([len(r) for r in rings])
        else:
            xy = np.empty((0, 2))
            sizes = np.zeros(0, dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        idx = np.arange(len(xy))
        ring_of = np.repeat(np.arange(len(sizes)), sizes)
        first = starts[ring_of] if len(xy) else idx
        size = sizes[ring_of] if len(xy) else idx
        nxt = first + (idx - first + 1) % np.maximum(size, 1)
        prv = first + (idx - first - 1) % np.maximum(size, 1)
        self._vx = np.ascontiguousarray(xy[:, 0])
        self._vy = np.ascontiguousarray(xy[:, 1])
        self._nxt = nxt.astype(np.int64)
        self._prv = prv.astype(np.int64)
        self._ex0, self._ey0 = self._vx, self._vy
        self._ex1 = np.ascontiguousarray(self._vx[self._nxt])
        self._ey1 = np.ascontiguousarray(self._vy[self._nxt])
        elen = np.hypot(self._ex1 - self._ex0, self._ey1 - self._ey0)
        self._einv = np.where(elen > 0, 1.0 / np.maximum(elen, 1e-300), 0.0)
        # Corners: right turns with free space on the left, i.e. convex obstacle corners.
        if len(xy):
            a = xy[self._prv]
            b = xy[self._nxt]
            cross = (xy[:, 0] - a[:, 0]) * (b[:, 1] - xy[:, 1]) - (xy[:, 1] - a[:, 1]) * (
                b[:, 0] - xy[:, 0]
            )
            corners = np.flatnonzero(cross < 0.0)
        else:
            corners = np.zeros(0, dtype=np.int64)
        self._corners = corners.astype(np.int64)
        self._cx = np.ascontiguousarray(self._vx[self._corners])
        self._cy = np.ascontiguousarray(self._vy[self._corners])
        ei, ej, tests = _build_edges(
            self._vx, self._vy, self._prv, self._nxt, self._corners, *self._edges()
        )
        self.build_tests = int(tests)
        n = len(self._corners)
        w = np.hypot(self._cx[ei] - self._cx[ej], self._cy[ei] - self._cy[ej])
        # Undirected edges -> CSR over both directions.
        src = np.concatenate([ei, ej])
        dst = np.concatenate([ej, ei])
        ww = np.concatenate([w, w])
        order = np.argsort(src, kind="stable")
        self._indices = np.ascontiguousarray(dst[order])
        self._weights = np.ascontiguousarray(ww[order])
        self._indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=n), out=self._indptr[1:])
        self.n_edges = len(ei)

    # ---------------------------------------------------------------------------------------

    def _edges(self) -> tuple[np.ndarray, ...]:
        return self._ex0, self._ey0, self._ex1, self._ey1, self._einv

    @property
    def n_corners(self) -> int:
        return len(self._corners)

    def in_free(self, xy: np.ndarray) -> bool:
        """xy is in closed free space: inside the box, at least the margin from every NFZ."""
        return bool(self.free.covers(shapely.Point(xy)))

    def in_nfz(self, xy: np.ndarray) -> bool:
        return bool(not self.nfz.is_empty and self.nfz.covers(shapely.Point(xy)))

    def part_of(self, xy: np.ndarray) -> int:
        """Index of the connected piece of free space holding xy (-1 if none)."""
        pt = shapely.Point(xy)
        for i, p in enumerate(self._parts):
            if p.covers(pt):
                return i
        return -1

    def visible(self, a_xy: np.ndarray, b_xy: np.ndarray) -> bool:
        """The segment between two points of free space stays in free space."""
        return bool(_visible(a_xy[0], a_xy[1], b_xy[0], b_xy[1], *self._edges()))

    def shortest(self, s: np.ndarray, g: np.ndarray) -> _Query:
        """Shortest free path between two free points (does not check that they are free)."""
        tests = 1
        if self.visible(s, g):
            return _Query(True, np.empty((0, 2)), float(np.hypot(*(g - s))), 0, tests)
        args = (self._vx, self._vy, self._prv, self._nxt, self._corners, *self._edges())
        s_link, ts = _point_links(float(s[0]), float(s[1]), *args)
        g_link, tg = _point_links(float(g[0]), float(g[1]), *args)
        tests += int(ts) + int(tg)
        found, path, length, expanded = _astar_graph(
            self._cx,
            self._cy,
            self._indptr,
            self._indices,
            self._weights,
            s_link,
            g_link,
            float(s[0]),
            float(s[1]),
            float(g[0]),
            float(g[1]),
        )
        if not found:
            return _Query(False, np.empty((0, 2)), math.inf, int(expanded), tests)
        pts = np.column_stack([self._cx[path], self._cy[path]])
        return _Query(True, pts, float(length), int(expanded), tests)


class ExactPlanner:
    """Route planner on a VisibilityGraph, with the grid planner's statuses and messages."""

    algorithm = "exact"

    def __init__(self, graph: VisibilityGraph) -> None:
        self.graph = graph

    @classmethod
    def build(
        cls,
        polygons: Sequence[shapely.Geometry],
        margin_m: float,
        bounds_xy_m: tuple[float, float, float, float],
        arc_segments: int = DEFAULT_ARC_SEGMENTS,
    ) -> ExactPlanner:
        return cls(VisibilityGraph(polygons, margin_m, bounds_xy_m, arc_segments))

    def _escape(self, p: np.ndarray) -> np.ndarray | None:
        """Nearest point of free space from p (inside the margin band), reached by a straight
        segment that touches no NFZ; None if that segment would cross one."""
        graph = self.graph
        if graph.free.is_empty:
            return None
        near = np.asarray(nearest_points(graph.free, shapely.Point(p))[0].coords)[0]
        d = near - p
        n = float(np.hypot(*d))
        if n > 0:
            # A hair beyond the boundary, so that the point is robustly in free space.
            near = near + d / n * 1e-6
        if not graph.in_free(near):
            return None
        if not graph.nfz.is_empty and graph.nfz.intersects(shapely.LineString([p, near])):
            return None
        return near

    def plan(self, start_xy: object, goal_xy: object) -> PlanResult:
        graph = self.graph
        s = as_point(start_xy, "start")
        g = as_point(goal_xy, "goal")
        x0, y0, x1, y1 = graph.bounds_xy_m
        extent = f"x {x0:.1f}..{x1:.1f}, y {y0:.1f}..{y1:.1f}"
        for what, p in (("start", s), ("goal", g)):
            if not (x0 <= p[0] < x1 and y0 <= p[1] < y1):
                return failure(
                    PlanStatus.OUTSIDE_GRID, f"{what} {fmt_xy(p)} is outside the grid ({extent})"
                )
        if graph.in_nfz(s):
            return failure(PlanStatus.START_BLOCKED, f"start {fmt_xy(s)} is inside a no-fly zone")
        if graph.in_nfz(g):
            return failure(PlanStatus.GOAL_BLOCKED, f"goal {fmt_xy(g)} is inside a no-fly zone")
        s_in, g_in = graph.in_free(s), graph.in_free(g)
        s_e = s if s_in else self._escape(s)
        if s_e is None:
            return failure(
                PlanStatus.UNREACHABLE,
                f"start {fmt_xy(s)} is too close to a no-fly zone and no straight escape to open "
                "airspace exists",
            )
        g_e = g if g_in else self._escape(g)
        if g_e is None:
            return failure(
                PlanStatus.UNREACHABLE,
                f"goal {fmt_xy(g)} is too close to a no-fly zone and no straight approach from "
                "open airspace exists",
            )
        unreachable = (
            f"goal {fmt_xy(g)} is not reachable from start {fmt_xy(s)}: separated by no-fly zones"
        )
        if graph.part_of(s_e) != graph.part_of(g_e):
            return failure(PlanStatus.UNREACHABLE, unreachable)
        q = graph.shortest(s_e, g_e)
        if not q.found:  # cannot happen within one piece of free space; a safety net
            return failure(PlanStatus.UNREACHABLE, unreachable, q.expanded, q.tests)
        pts = [s[None]]
        if s_e is not s:
            pts.append(s_e[None])
        pts.append(q.corners)
        if g_e is not g:
            pts.append(g_e[None])
        pts.append(g[None])
        path = np.concatenate(pts)
        return PlanResult(
            PlanStatus.OK,
            path,
            polyline_length(path),
            q.expanded,
            q.tests,
            f"exact: {len(path) - 2} corner(s)",
        )

    def plan_through(self, points_xy: np.ndarray) -> PlanResult:
        """Start, then each goal in order (see ``aatc.planning.result.plan_through``)."""
        return plan_through(self.plan, self.algorithm, points_xy)
