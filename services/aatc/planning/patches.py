"""Patches for global-scale navigation: geohash cells, their edge points and cost matrices.

The world is split into **patches**, one per geohash cell at a fixed precision.  Along every
edge of a patch, points are placed at a fixed spacing (1 km by default); a point on an edge
is *shared* with the neighbour across that edge (both patches compute it from the same
integer cell indices, so the floats are identical), and a patch corner is shared by four.
A patch's **cost matrix** holds, for every pair of its edge points, the length of the
shortest route between them that stays inside the patch and keeps the NFZ margin (infinite
when there is none or when a point lies inside the margin band).  The matrix is symmetric,
so only its upper triangle is kept (``condensed`` order, as ``scipy.spatial.distance``).

Everything here is pure: lng/lat in, numpy arrays out.  Each patch is planned in its own
local UTM frame (``LocalFrame.around`` its centre), with the exact planner
(``aatc.planning.exact``) over the patch's box: the shortest route among the
margin-inflated zones, not a raster approximation.  A lng/lat cell is not an axis-aligned
rectangle in UTM (meridian convergence turns it by up to a couple of degrees), so the
planning box is the cell's bounding box in the frame: a route may graze a sliver of the
neighbour, which is why the zones given to a patch are those within that box plus the
margin (``zone_query_box``).  Every cost is the length of a real, clear route.

All pairs at once: the exact planner's visibility graph plus every edge point (linked to
the obstacle corners it sees along a tangent, and to every other edge point it sees) is one
sparse graph; one multi-source Dijkstra (scipy) over it gives the whole matrix.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from aatc.geo.frame import LocalFrame
from aatc.planning.exact import DEFAULT_ARC_SEGMENTS, VisibilityGraph, _point_links

__all__ = [
    "BASE32",
    "DEFAULT_PRECISION",
    "DEFAULT_SPACING_M",
    "EARTH_RADIUS_M",
    "PatchId",
    "PatchMatrix",
    "PatchParams",
    "cells_covering",
    "compute_matrix",
    "condensed_index",
    "content_hash",
    "patch_graph",
    "sphere_distance_m",
    "square_from_condensed",
]

#: The geohash alphabet.
BASE32 = "0123456789bcdefghjkmnpqrstuvwxyz"
_DECODE = {c: i for i, c in enumerate(BASE32)}
#: Default patch precision: a precision-4 cell is 0.352 deg x 0.176 deg (about 24 km x 20 km
#: at London's latitude): large against the 1 km point spacing, so that the detour forced by
#: crossing a border at an edge point is small (about 0.1 % for a route through the middle
#: of a cell, docs/global-nav.md), and small enough to plan with the exact planner in well
#: under a second; 100 km x 100 km is about 25 patches.
DEFAULT_PRECISION = 4
#: Default spacing of the edge points.
DEFAULT_SPACING_M = 1000.0
#: Mean Earth radius for spacings and the A* heuristic (the costs themselves are UTM metres).
EARTH_RADIUS_M = 6_371_008.8


def sphere_distance_m(lng1, lat1, lng2, lat2) -> np.ndarray:
    """Great-circle distance (haversine, mean radius), vectorised."""
    p1, p2 = np.radians(lat1), np.radians(lat2)
    dl = np.radians(np.asarray(lng2) - np.asarray(lng1))
    a = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2.0 * EARTH_RADIUS_M * np.arcsin(np.minimum(1.0, np.sqrt(a)))


@dataclass(frozen=True)
class PatchParams:
    """What fixes the patches and their matrices; a store holds one set of these."""

    precision: int = DEFAULT_PRECISION
    spacing_m: float = DEFAULT_SPACING_M
    margin_m: float = 30.0
    arc_segments: int = DEFAULT_ARC_SEGMENTS

    def __post_init__(self) -> None:
        if not (isinstance(self.precision, int) and 1 <= self.precision <= 8):
            raise ValueError(f"patch precision must be a whole number 1..8, got {self.precision}")
        if not (math.isfinite(self.spacing_m) and 10.0 <= self.spacing_m <= 100_000.0):
            raise ValueError(f"edge point spacing must be 10..100000 m, got {self.spacing_m}")
        if not (math.isfinite(self.margin_m) and 0.0 <= self.margin_m <= 10_000.0):
            raise ValueError(f"NFZ margin must be 0..10000 m, got {self.margin_m}")
        if not (isinstance(self.arc_segments, int) and self.arc_segments >= 1):
            raise ValueError(f"arc_segments must be a whole number >= 1, got {self.arc_segments}")

    @property
    def lng_bits(self) -> int:
        return (5 * self.precision + 1) // 2

    @property
    def lat_bits(self) -> int:
        return (5 * self.precision) // 2

    @property
    def dlng(self) -> float:
        return 360.0 / (1 << self.lng_bits)

    @property
    def dlat(self) -> float:
        return 180.0 / (1 << self.lat_bits)

    def as_dict(self) -> dict[str, float | int]:
        return {
            "precision": self.precision,
            "spacing_m": self.spacing_m,
            "margin_m": self.margin_m,
            "arc_segments": self.arc_segments,
        }


@dataclass(frozen=True, order=True)
class PatchId:
    """One geohash cell by its integer column (``i``, eastwards) and row (``j``, northwards)."""

    i: int
    j: int
    precision: int

    @classmethod
    def from_geohash(cls, gh: str) -> PatchId:
        if not gh or any(c not in _DECODE for c in gh):
            raise ValueError(f"not a geohash: {gh!r}")
        i = j = 0
        bit = 0
        for c in gh:
            v = _DECODE[c]
            for k in range(4, -1, -1):
                b = (v >> k) & 1
                if bit % 2 == 0:
                    i = (i << 1) | b
                else:
                    j = (j << 1) | b
                bit += 1
        return cls(i, j, len(gh))

    @classmethod
    def containing(cls, lng: float, lat: float, params: PatchParams) -> PatchId:
        """The cell holding (lng, lat); cells are half-open [west, east) x [south, north)."""
        if not (-180.0 <= lng <= 180.0 and -90.0 <= lat <= 90.0):
            raise ValueError(f"position outside lng -180..180 / lat -90..90: ({lng}, {lat})")
        i = min(math.floor((lng + 180.0) / params.dlng), (1 << params.lng_bits) - 1)
        j = min(math.floor((lat + 90.0) / params.dlat), (1 << params.lat_bits) - 1)
        return cls(i, j, params.precision)

    @cached_property
    def geohash(self) -> str:
        # Cached in the instance (looked up for every point the search relaxes); a frozen
        # dataclass's fields, equality and hash are unaffected.
        p = PatchParams(self.precision)
        nb, mb = p.lng_bits, p.lat_bits
        out = []
        v = 0
        il = jl = 0
        for bit in range(5 * self.precision):
            if bit % 2 == 0:
                b = (self.i >> (nb - 1 - il)) & 1
                il += 1
            else:
                b = (self.j >> (mb - 1 - jl)) & 1
                jl += 1
            v = (v << 1) | b
            if bit % 5 == 4:
                out.append(BASE32[v])
                v = 0
        return "".join(out)

    def bounds(self, params: PatchParams) -> tuple[float, float, float, float]:
        """(west, south, east, north) in degrees."""
        return (
            -180.0 + self.i * params.dlng,
            -90.0 + self.j * params.dlat,
            -180.0 + (self.i + 1) * params.dlng,
            -90.0 + (self.j + 1) * params.dlat,
        )

    def neighbour(self, di: int, dj: int, params: PatchParams) -> PatchId | None:
        """The cell (di, dj) cells away (wrapping in longitude), None beyond a pole."""
        j = self.j + dj
        if not 0 <= j < (1 << params.lat_bits):
            return None
        return PatchId((self.i + di) % (1 << params.lng_bits), j, self.precision)

    def __str__(self) -> str:
        return self.geohash


def cells_covering(bbox: tuple[float, float, float, float], params: PatchParams) -> list[PatchId]:
    """Every cell that intersects the (west, south, east, north) box, row by row."""
    w, s, e, n = bbox
    if not (w < e and s < n):
        raise ValueError(f"bbox must have west < east and south < north, got {bbox}")
    a = PatchId.containing(w, s, params)
    b = PatchId.containing(e, n, params)
    # A box edge exactly on a cell border does not pull in the next cell.
    i1 = b.i if -180.0 + b.i * params.dlng < e else b.i - 1
    j1 = b.j if -90.0 + b.j * params.dlat < n else b.j - 1
    return [PatchId(i, j, params.precision) for j in range(a.j, j1 + 1) for i in range(a.i, i1 + 1)]


def _subdivisions(length_m: float, spacing_m: float) -> int:
    return max(1, math.ceil(length_m / spacing_m - 1e-9))


@dataclass(frozen=True, eq=False)
class PatchGeometry:
    """A patch's edge points (lng/lat) and, per point, the other cells sharing it."""

    pid: PatchId
    #: (n, 2) lng/lat: corners and edge points, counter-clockwise from the south-west corner.
    points: np.ndarray
    #: (n, 2) int rounded lng/lat (1e-9 deg) identifying a point across patches.
    keys: np.ndarray
    #: Per point: (di, dj) offsets of the other cells it lies on the border of.
    shared: tuple[tuple[tuple[int, int], ...], ...]


def patch_geometry(pid: PatchId, params: PatchParams) -> PatchGeometry:
    """The edge points of ``pid`` (see the module docstring); deterministic per cell."""
    dl, dp = params.dlng, params.dlat
    lat0 = -90.0 + pid.j * dp
    lat1 = -90.0 + (pid.j + 1) * dp
    # Horizontal sides: their length depends on the latitude; vertical ones do not.
    ns = _subdivisions(
        EARTH_RADIUS_M * math.radians(dl) * math.cos(math.radians(lat0)), params.spacing_m
    )
    nn = _subdivisions(
        EARTH_RADIUS_M * math.radians(dl) * math.cos(math.radians(lat1)), params.spacing_m
    )
    nv = _subdivisions(EARTH_RADIUS_M * math.radians(dp), params.spacing_m)
    pts: list[tuple[float, float]] = []
    shared: list[tuple[tuple[int, int], ...]] = []

    def lng_at(k: int, n: int) -> float:
        return -180.0 + (pid.i + k / n) * dl

    def lat_at(k: int) -> float:
        return -90.0 + (pid.j + k / nv) * dp

    # South side west -> east (with the SW corner), east side south -> north (with SE),
    # north side east -> west (with NE), west side north -> south (with NW).
    for k in range(ns):
        pts.append((lng_at(k, ns), lat0))
        shared.append(((0, -1), (-1, 0), (-1, -1)) if k == 0 else ((0, -1),))
    for k in range(nv):
        pts.append((lng_at(1, 1), lat_at(k)))
        shared.append(((0, -1), (1, 0), (1, -1)) if k == 0 else ((1, 0),))
    for k in range(nn, 0, -1):
        pts.append((lng_at(k, nn), lat1))
        shared.append(((1, 0), (0, 1), (1, 1)) if k == nn else ((0, 1),))
    for k in range(nv, 0, -1):
        pts.append((lng_at(0, 1), lat_at(k)))
        shared.append(((0, 1), (-1, 0), (-1, 1)) if k == nv else ((-1, 0),))
    arr = np.array(pts, dtype=np.float64)
    keys = np.round(arr * 1e9).astype(np.int64)
    return PatchGeometry(pid, arr, keys, tuple(shared))


def patch_frame(pid: PatchId, params: PatchParams) -> LocalFrame:
    w, s, e, n = pid.bounds(params)
    return LocalFrame.around(0.5 * (w + e), 0.5 * (s + n))


def planning_box(
    pid: PatchId, params: PatchParams, frame: LocalFrame
) -> tuple[float, float, float, float]:
    """The patch's bounding box in its frame (metres), 1 m larger so that edge points are
    strictly inside it."""
    w, s, e, n = pid.bounds(params)
    t = np.linspace(0.0, 1.0, 17)
    lng = np.concatenate([w + (e - w) * t, np.full(17, e), e - (e - w) * t, np.full(17, w)])
    lat = np.concatenate([np.full(17, s), s + (n - s) * t, np.full(17, n), n - (n - s) * t])
    xy = frame.xy(lng, lat)
    return (
        float(xy[:, 0].min()) - 1.0,
        float(xy[:, 1].min()) - 1.0,
        float(xy[:, 0].max()) + 1.0,
        float(xy[:, 1].max()) + 1.0,
    )


def zone_query_box(pid: PatchId, params: PatchParams) -> shapely.Polygon:
    """A lng/lat box holding every zone that can matter to the patch's routes: the
    planning box grown by the margin, mapped back to lng/lat (densely), plus a little."""
    frame = patch_frame(pid, params)
    x0, y0, x1, y1 = planning_box(pid, params, frame)
    g = params.margin_m + 10.0
    t = np.linspace(0.0, 1.0, 33)
    xs = np.concatenate([x0 - g + (x1 - x0 + 2 * g) * t, np.full(33, x1 + g)])
    ys = np.concatenate([np.full(33, y0 - g), y0 - g + (y1 - y0 + 2 * g) * t])
    xs = np.concatenate([xs, x1 + g - (x1 - x0 + 2 * g) * t, np.full(33, x0 - g)])
    ys = np.concatenate([ys, np.full(33, y1 + g), y1 + g - (y1 - y0 + 2 * g) * t])
    ll = frame.to_lnglatalt(np.stack([xs, ys], axis=1))
    pad = 1e-4
    return shapely.box(
        ll[:, 0].min() - pad, ll[:, 1].min() - pad, ll[:, 0].max() + pad, ll[:, 1].max() + pad
    )


def zones_to_local(frame: LocalFrame, zones: Sequence[shapely.Geometry]) -> list[shapely.Geometry]:
    """lng/lat polygons -> the frame's metres (vectorised over every coordinate)."""
    if not zones:
        return []
    return list(
        shapely.transform(np.asarray(zones, dtype=object), lambda c: frame.xy(c[:, 0], c[:, 1]))
    )


def content_hash(params: PatchParams, pid: PatchId, zones: Sequence[shapely.Geometry]) -> str:
    """sha256 of what fixes a patch's matrix: the parameters, the cell and its zones.

    Zones are hashed by their normalised WKB in sorted order, so the order of a GeoJSON
    file's features does not matter, and a zone far from a patch does not change its hash.
    """
    h = hashlib.sha256()
    h.update(repr(sorted(params.as_dict().items())).encode())
    h.update(pid.geohash.encode())
    wkbs = sorted(shapely.to_wkb(shapely.normalize(z), hex=False) for z in zones)
    for w in wkbs:
        h.update(len(w).to_bytes(8, "little"))
        h.update(w)
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# The matrix
# --------------------------------------------------------------------------------------------


def condensed_index(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Index of the pair (a, b), a != b, in an n x n condensed upper triangle."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return n * lo - lo * (lo + 1) // 2 + (hi - lo - 1)


def square_from_condensed(n: int, condensed: np.ndarray) -> np.ndarray:
    """The full symmetric (n, n) float32 matrix, zero diagonal."""
    out = np.zeros((n, n), dtype=np.float32)
    iu = np.triu_indices(n, 1)
    out[iu] = condensed
    out.T[iu] = condensed
    return out


@dataclass(frozen=True, eq=False)
class PatchGraph:
    """A patch planned in its frame: the visibility graph and the edge points in metres."""

    pid: PatchId
    params: PatchParams
    frame: LocalFrame
    graph: VisibilityGraph
    points_xy: np.ndarray
    #: Edge points that lie in free space (outside the margin band, inside the box).
    usable: np.ndarray

    @cached_property
    def _link_args(self) -> tuple:
        g = self.graph
        return (g._vx, g._vy, g._prv, g._nxt, g._corners, *g._edges())

    def links(self, xy: np.ndarray) -> np.ndarray:
        """Bool over the graph's corners that the free point xy sees along a tangent."""
        out, _ = _point_links(float(xy[0]), float(xy[1]), *self._link_args)
        return out

    def _point_corner_edges(self, pts: np.ndarray, first: int) -> list[np.ndarray]:
        """(rows, cols, weights) joining points (node ids from ``first``) to the corners each
        sees along a tangent."""
        g = self.graph
        cx, cy = g._cx, g._cy
        rows, cols, wts = [], [], []
        for k, p in enumerate(pts):
            seen = np.flatnonzero(self.links(p))
            if len(seen):
                rows.append(np.full(len(seen), first + k))
                cols.append(seen)
                wts.append(np.hypot(cx[seen] - p[0], cy[seen] - p[1]))
        if not rows:
            return [np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)]
        return [np.concatenate(rows), np.concatenate(cols), np.concatenate(wts)]

    @cached_property
    def _base_edges(self) -> list[np.ndarray]:
        """The query-independent part of the search graph: corner <-> corner (the visibility
        graph) and usable edge point <-> corner; node ids: corners, then edge points."""
        g = self.graph
        nc = g.n_corners
        csr_rows = np.repeat(np.arange(nc), np.diff(g._indptr))
        use = np.flatnonzero(self.usable)
        pr, pc, pw = self._point_corner_edges(self.points_xy[use], 0)
        pr = nc + use[pr] if len(pr) else pr
        return [
            np.concatenate([csr_rows, pr]),
            np.concatenate([g._indices, pc]),
            np.concatenate([g._weights, pw]),
        ]

    def costs_from(self, sources_xy: np.ndarray) -> np.ndarray:
        """(S, n) shortest in-patch route lengths from each free source point to every edge
        point (inf where none, or where the edge point is not usable).

        With no sources: from every usable edge point (the patch's matrix rows).
        """
        g = self.graph
        nc = g.n_corners
        ne = len(self.points_xy)
        src = np.asarray(sources_xy, dtype=np.float64).reshape(-1, 2)
        ns = len(src)
        use = np.flatnonzero(self.usable)
        base_r, base_c, base_w = self._base_edges
        rows, cols, wts = [base_r], [base_c], [base_w]
        # Direct lines: between usable edge points (matrix), or from each source to them.
        pa: list[int] = []
        pb: list[int] = []
        if ns == 0:
            for ai, a in enumerate(use):
                for b in use[ai + 1 :]:
                    if g.visible(self.points_xy[a], self.points_xy[b]):
                        pa.append(nc + int(a))
                        pb.append(nc + int(b))
        else:
            sr, sc, sw = self._point_corner_edges(src, nc + ne)
            rows.append(sr)
            cols.append(sc)
            wts.append(sw)
            for k, p in enumerate(src):
                for b in use:
                    if g.visible(p, self.points_xy[b]):
                        pa.append(nc + ne + k)
                        pb.append(nc + int(b))
        if pa:
            a_arr, b_arr = np.array(pa), np.array(pb)
            allp = np.concatenate([self.points_xy, src])
            rows.append(a_arr)
            cols.append(b_arr)
            wts.append(np.hypot(*(allp[a_arr - nc] - allp[b_arr - nc]).T))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        # A zero-length edge would vanish from a sparse matrix: keep it as a tiny positive.
        w = np.maximum(np.concatenate(wts), 1e-9)
        size = nc + ne + ns
        m = csr_matrix((w, (r, c)), shape=(size, size))
        src_nodes = nc + (ne + np.arange(ns) if ns else use)
        d = dijkstra(m, directed=False, indices=src_nodes)
        out = np.full((len(src_nodes), ne), np.inf)
        sub = d[:, nc : nc + ne]
        out[:, self.usable] = sub[:, self.usable]
        return out

    def shortest_xy(self, a_xy: np.ndarray, b_xy: np.ndarray) -> tuple[np.ndarray, float]:
        """The route between two free points of the patch: (K, 2) metres and its length."""
        q = self.graph.shortest(np.asarray(a_xy, float), np.asarray(b_xy, float))
        if not q.found:
            return np.empty((0, 2)), math.inf
        path = np.concatenate([np.asarray(a_xy, float)[None], q.corners, np.asarray(b_xy)[None]])
        return path, float(q.length)


def patch_graph(
    pid: PatchId, params: PatchParams, zones_lnglat: Sequence[shapely.Geometry]
) -> PatchGraph:
    """Plan the patch: its frame, its visibility graph over its box, its edge points."""
    frame = patch_frame(pid, params)
    box = planning_box(pid, params, frame)
    graph = VisibilityGraph(
        zones_to_local(frame, zones_lnglat), params.margin_m, box, params.arc_segments
    )
    geo = patch_geometry(pid, params)
    xy = frame.xy(geo.points[:, 0], geo.points[:, 1])
    usable = np.array([graph.in_free(p) for p in xy], dtype=np.bool_)
    return PatchGraph(pid, params, frame, graph, xy, usable)


@dataclass(frozen=True, eq=False)
class PatchMatrix:
    """A patch's computed matrix, as stored."""

    pid: PatchId
    content_hash: str
    #: (n, 2) lng/lat edge points.
    points: np.ndarray
    #: (n*(n-1)/2,) float32 condensed costs (metres; inf: no route).
    costs: np.ndarray
    seconds: float = 0.0

    @property
    def n(self) -> int:
        return len(self.points)


def compute_matrix(
    pid: PatchId, params: PatchParams, zones_lnglat: Sequence[shapely.Geometry]
) -> PatchMatrix:
    """The cost matrix of one patch (see the module docstring)."""
    import time

    t0 = time.perf_counter()
    pg = patch_graph(pid, params, zones_lnglat)
    n = len(pg.points_xy)
    full = np.full((n, n), np.inf)
    use = np.flatnonzero(pg.usable)
    if len(use):
        d = pg.costs_from(np.empty((0, 2)))
        full[use] = d
    np.fill_diagonal(full, 0.0)
    iu = np.triu_indices(n, 1)
    # Symmetric by construction; take the smaller of the two directions against rounding.
    cond = np.minimum(full[iu], full.T[iu]).astype(np.float32)
    geo = patch_geometry(pid, params)
    return PatchMatrix(
        pid,
        content_hash(params, pid, zones_lnglat),
        geo.points,
        cond,
        time.perf_counter() - t0,
    )
