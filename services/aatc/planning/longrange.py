"""Long-range routes: A* over the patch-edge graph, patches through an LRU cache.

A route from ``start`` to ``goal`` (lng/lat), over a store of patch matrices
(``aatc.planning.store``):

1. **Short routes directly.**  Ends closer than ``direct_max_m``: the exact planner
   (``aatc.planning.exact``) over a box around both, in one local frame; if that box holds
   no route, the long-range search below runs.
2. **First and last patch planned directly.**  In the start's patch, the exact planner gives
   the cost from the start to every edge point of that patch (one multi-source search,
   ``PatchGraph.costs_from``); in the goal's patch, from every edge point to the goal; when
   both ends share a patch, the direct in-patch route is a candidate too.
3. **A* over the edge points.**  Nodes are the edge points (shared by neighbouring patches),
   edges the stored matrix entries of each patch.  Expanding a point relaxes the matrix row
   of every patch it belongs to (one vectorised step per patch); a patch is loaded from the
   store, through the LRU cache, the first time the search reaches it.  The heuristic is
   0.99 of the great-circle distance: the costs are UTM metres, whose scale factor
   (0.9996..1.001) and the Earth's ellipticity (the sphere overestimates meridian
   distances by up to 0.6 % at the equator) stay within that 1 %, so it is admissible and
   the search optimal on the graph.
4. **Final waypoints.**  Each patch crossing (entry point -> exit point through one patch)
   is re-planned with the exact planner in that patch (the visibility graph is built once
   per patch and cached with it), the pieces joined, and the polyline **straightened** in
   one frame around the start: from each kept point, the farthest later point it sees
   (no NFZ within the margin of the segment) is the next one.  Straightening removes the
   dog-legs that crossing borders at 1 km-spaced points forces, and never lengthens a route.

The result carries its length (metres in the start's frame), the patches it crossed, and
counters (nodes expanded, patches loaded, cache hits).  Pure apart from reading the store.

**Live zones** (``set_live_zones``: zones added at run time, ``docs/cluster.md``, "Live
geofences") are avoided beside the store's: every patch a changed zone can matter to is
recomputed in memory with it (``compute_matrix``, as the precompute does; the store is
never written) before the next route, and the direct legs and the straightening check
against them too.  A live zone is avoided at every height and at once, whatever its band
and start time: conservative, as the store's zones are.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely

from aatc.constants import MAX_AREA_SIDE_M
from aatc.geo.frame import LocalFrame
from aatc.planning.exact import ExactPlanner
from aatc.planning.patches import (
    PatchGraph,
    PatchId,
    PatchParams,
    compute_matrix,
    patch_geometry,
    patch_graph,
    sphere_distance_m,
    square_from_condensed,
    zone_query_box,
    zones_to_local,
)
from aatc.planning.result import PlanStatus, polyline_length
from aatc.planning.store import PatchRecord, PatchStore, StoreError

__all__ = ["DEFAULT_CACHE_PATCHES", "LoadedPatch", "LongRangePlanner", "LongRoute", "PatchCache"]

#: Patches kept in memory by default: about 30 KB of matrix each at the defaults (plus the
#: visibility graph once a route has crossed the patch), so 256 is a few tens of MB at most.
DEFAULT_CACHE_PATCHES = 256
#: Ends closer than this are planned directly (step 1 of the module docstring).
DEFAULT_DIRECT_MAX_M = 5_000.0
#: A direct route (exact planner over a box around both ends) is attempted only up to this:
#: the global layer's fixed area side.
MAX_DIRECT_M = MAX_AREA_SIDE_M
#: Admissible heuristic factor (see the module docstring).
_H_FACTOR = 0.99


@dataclass(eq=False)
class LoadedPatch:
    """A patch in memory: matrix (full square), edge points and, once needed, its graph."""

    pid: PatchId
    points: np.ndarray
    keys: np.ndarray
    shared: tuple[tuple[tuple[int, int], ...], ...]
    cost: np.ndarray
    zones: tuple[shapely.Geometry, ...]
    index: dict[tuple[int, int], int]
    graph: PatchGraph | None = None

    @property
    def geohash(self) -> str:
        return self.pid.geohash


class PatchCache:
    """LRU cache of ``LoadedPatch`` over a store; counts hits, misses and evictions."""

    def __init__(self, store: PatchStore, params: PatchParams, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"the patch cache must hold at least 1 patch, got {capacity}")
        self.store = store
        self.params = params
        self.capacity = int(capacity)
        self._lru: OrderedDict[str, LoadedPatch] = OrderedDict()
        self._absent: set[str] = set()
        #: Patches recomputed in memory for live zones: used instead of the store's.
        self._overrides: dict[str, PatchRecord] = {}
        self.hits = 0
        self.misses = 0
        self.evictions = 0

    def __len__(self) -> int:
        return len(self._lru)

    def __contains__(self, geohash: str) -> bool:
        return geohash in self._lru

    def get(self, pid: PatchId) -> LoadedPatch | None:
        gh = pid.geohash
        p = self._lru.get(gh)
        if p is not None:
            self._lru.move_to_end(gh)
            self.hits += 1
            return p
        if gh in self._absent:
            return None
        self.misses += 1
        rec = self._overrides.get(gh) or self.store.get(gh)
        if rec is None:
            self._absent.add(gh)
            return None
        geo = patch_geometry(pid, self.params)
        if geo.points.shape != rec.points.shape or not np.array_equal(geo.points, rec.points):
            raise StoreError(
                f"{self.store.path}: patch {gh}'s edge points differ from its parameters'"
            )
        n = len(rec.points)
        keys = geo.keys
        p = LoadedPatch(
            pid,
            rec.points,
            keys,
            geo.shared,
            square_from_condensed(n, rec.costs),
            rec.zones,
            {(int(a), int(b)): k for k, (a, b) in enumerate(keys)},
        )
        self._lru[gh] = p
        while len(self._lru) > self.capacity:
            self._lru.popitem(last=False)
            self.evictions += 1
        return p

    def override(self, rec: PatchRecord | None, geohash: str) -> None:
        """Use ``rec`` for patch ``geohash`` instead of the store's (None: the store's
        again); the patch is loaded afresh on its next use."""
        if rec is None:
            self._overrides.pop(geohash, None)
        else:
            self._overrides[geohash] = rec
        self._lru.pop(geohash, None)
        self._absent.discard(geohash)

    def graph(self, p: LoadedPatch) -> PatchGraph:
        """The patch's exact planning graph (built on first use, kept with the patch)."""
        if p.graph is None:
            p.graph = patch_graph(p.pid, self.params, p.zones)
        return p.graph

    def clear(self) -> None:
        self._lru.clear()
        self._absent.clear()


@dataclass(frozen=True, eq=False)
class LongRoute:
    status: PlanStatus
    message: str
    #: (K, 2) lng/lat: start, corners, goal; empty unless OK.
    route: np.ndarray
    #: Metres, in a local frame around the start.
    length_m: float
    #: Geohashes of the patches the final route passes through, in order.
    patches: tuple[str, ...] = ()
    #: "direct" (step 1) or "patches" (steps 2-4).
    method: str = ""
    expanded: int = 0
    loaded: int = 0
    cache_hits: int = 0
    seconds: float = 0.0
    #: Length of the patch-edge path before straightening (metres; 0 for direct routes).
    graph_length_m: float = 0.0
    counters: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK


def _fail(status: PlanStatus, message: str, t0: float, **kw: object) -> LongRoute:
    return LongRoute(status, message, np.empty((0, 2)), 0.0, seconds=time.perf_counter() - t0, **kw)  # type: ignore[arg-type]


def _ll(p: np.ndarray) -> str:
    return f"({p[0]:.6f}, {p[1]:.6f})"


class LongRangePlanner:
    """Routes over a patch store (see the module docstring).  Single-threaded."""

    def __init__(
        self,
        store: PatchStore,
        cache_patches: int = DEFAULT_CACHE_PATCHES,
        direct_max_m: float = DEFAULT_DIRECT_MAX_M,
    ) -> None:
        self.store = store
        self.params = store.params
        self.cache = PatchCache(store, self.params, cache_patches)
        self.direct_max_m = float(direct_max_m)
        self._store_zones: tuple[shapely.Geometry, ...] = store.nfz()
        self._live: dict[str, shapely.Geometry] = {}
        self.zones: tuple[shapely.Geometry, ...] = self._store_zones
        self._tree = shapely.STRtree(list(self.zones)) if self.zones else None

    # --- live zones ------------------------------------------------------------------

    @property
    def live_zones(self) -> dict[str, shapely.Geometry]:
        return dict(self._live)

    def set_live_zones(self, live: Mapping[str, shapely.Geometry]) -> tuple[str, ...]:
        """Avoid ``live`` (id -> lng/lat polygon) beside the store's zones from the next
        route on; returns the stored patches recomputed for the zones that changed."""
        old = self._live
        changed = [z for k, z in old.items() if k not in live or not live[k].equals(z)]
        changed += [z for k, z in live.items() if k not in old or not old[k].equals(z)]
        self._live = dict(live)
        self.zones = (*self._store_zones, *self._live.values())
        self._tree = shapely.STRtree(list(self.zones)) if self.zones else None
        if not changed:
            return ()
        changed_tree = shapely.STRtree(changed)
        live_ids = {id(z) for z in self._live.values()}
        redone: list[str] = []
        for gh in self.store.geohashes():
            pid = PatchId.from_geohash(gh)
            box = zone_query_box(pid, self.params)
            if not len(changed_tree.query(box, "intersects")):
                continue
            hits = self._tree.query(box, "intersects") if self._tree is not None else []
            mine = [self.zones[int(k)] for k in sorted(hits)]
            if not any(id(z) in live_ids for z in mine):
                self.cache.override(None, gh)  # no live zone left here: the store's again
            else:
                m = compute_matrix(pid, self.params, mine)
                rec = PatchRecord(gh, m.content_hash, m.points, m.costs, tuple(mine), m.seconds)
                self.cache.override(rec, gh)
            redone.append(gh)
        return tuple(redone)

    # --- helpers ---------------------------------------------------------------------

    def _zones_near(self, lnglat: np.ndarray, pad_m: float) -> list[shapely.Geometry]:
        """Zones intersecting the lng/lat box of ``lnglat`` grown by ``pad_m``."""
        if self._tree is None:
            return []
        lat = float(np.clip(np.abs(lnglat[:, 1]).max(), 0.0, 89.0))
        dlat = pad_m / 110_000.0
        dlng = pad_m / (110_000.0 * max(math.cos(math.radians(lat)), 1e-3))
        box = shapely.box(
            lnglat[:, 0].min() - dlng,
            lnglat[:, 1].min() - dlat,
            lnglat[:, 0].max() + dlng,
            lnglat[:, 1].max() + dlat,
        )
        return [self.zones[int(k)] for k in self._tree.query(box, "intersects")]

    def _direct(self, s: np.ndarray, g: np.ndarray, d_m: float) -> tuple[np.ndarray, float] | None:
        frame = LocalFrame.around(float(s[0]), float(s[1]))
        pad = max(2_000.0, 0.5 * d_m)
        ends = np.stack([s, g])
        zones = zones_to_local(frame, self._zones_near(ends, pad + self.params.margin_m))
        xy = frame.xy(ends[:, 0], ends[:, 1])
        box = (
            float(xy[:, 0].min() - pad),
            float(xy[:, 1].min() - pad),
            float(xy[:, 0].max() + pad),
            float(xy[:, 1].max() + pad),
        )
        planner = ExactPlanner.build(zones, self.params.margin_m, box, self.params.arc_segments)
        res = planner.plan(xy[0], xy[1])
        if not res.ok:
            return None
        return frame.to_lnglatalt(res.path_xy)[:, :2], res.length_m

    def _end_point(
        self, pg: PatchGraph, p_ll: np.ndarray, what: str
    ) -> tuple[np.ndarray | None, np.ndarray | None, str]:
        """(free point in the patch frame, escape prefix or None, error) for an end."""
        xy = pg.frame.xy(p_ll[0], p_ll[1])
        g = pg.graph
        if g.in_nfz(xy):
            return None, None, f"{what} {_ll(p_ll)} is inside a no-fly zone"
        if g.in_free(xy):
            return xy, None, ""
        near = ExactPlanner(g)._escape(xy)
        if near is None:
            return (
                None,
                None,
                (
                    f"{what} {_ll(p_ll)} is too close to a no-fly zone and no straight escape to "
                    "open airspace exists"
                ),
            )
        return near, xy, ""

    def _straighten(self, route: np.ndarray) -> tuple[np.ndarray, LocalFrame, np.ndarray]:
        """Greedy line-of-sight shortcuts in the start's frame: (lng/lat, frame, metres)."""
        frame = LocalFrame.around(float(route[0, 0]), float(route[0, 1]))
        xy = frame.xy(route[:, 0], route[:, 1])
        zones = zones_to_local(frame, self._zones_near(route, 2.0 * self.params.margin_m + 100))
        if len(route) <= 2:
            return route, frame, xy
        if not zones:  # nothing to avoid: every point sees every other
            return route[[0, -1]], frame, xy[[0, -1]]
        tree = shapely.STRtree(zones)
        # A hair less than the margin: the pieces planned in the patches' frames sit exactly
        # on the margin there, which another frame may read a few parts in 10^4 smaller.
        clear_m = self.params.margin_m * (1.0 - 1e-3)
        keep = [0]
        i = 0
        k = len(xy)
        while i < k - 1:
            js = np.arange(k - 1, i + 1, -1)
            if len(js):
                segs = shapely.linestrings(
                    np.stack([np.broadcast_to(xy[i], (len(js), 2)), xy[js]], axis=1)
                )
                hit = tree.query(segs, predicate="dwithin", distance=clear_m)
                blocked = np.zeros(len(js), dtype=np.bool_)
                blocked[hit[0]] = True
                free = np.flatnonzero(~blocked)
                nxt = int(js[free[0]]) if len(free) else i + 1
            else:
                nxt = i + 1
            keep.append(nxt)
            i = nxt
        return route[keep], frame, xy[keep]

    def warm_up(self) -> None:
        """Plan one route inside a stored patch, then empty the cache.

        The first route of a process also loads the compiled kernels (numba's on-disk
        cache) and scipy's graph code, several hundred ms: a service does it once at
        start-up, so that its first real query is as fast as any cold-cache one.
        """
        names = self.store.geohashes()
        if not names:
            return
        pid = PatchId.from_geohash(names[0])
        w, s, e, n = pid.bounds(self.params)
        try:
            for fx in (0.3, 0.5, 0.7):
                res = self.route(
                    (w + fx * (e - w), s + 0.3 * (n - s)),
                    (w + fx * (e - w), s + 0.7 * (n - s)),
                    mode="patches",
                )
                if res.ok:
                    break
            a = (w + 0.4 * (e - w), s + 0.5 * (n - s))
            self.route(a, (w + 0.45 * (e - w), s + 0.5 * (n - s)))
        except StoreError:
            pass  # a damaged patch: the queries that need it will say so
        self.cache.clear()
        self.cache.hits = self.cache.misses = self.cache.evictions = 0

    def patches_along(self, route: np.ndarray) -> tuple[str, ...]:
        """Geohashes of the patches a lng/lat polyline passes through, in order."""
        step = 0.25 * min(self.params.dlng, self.params.dlat)
        out: list[str] = []
        for a, b in itertools.pairwise(np.asarray(route, dtype=np.float64)):
            n = max(2, math.ceil(float(np.abs(b - a).max()) / step) + 1)
            for t in np.linspace(0.0, 1.0, n):
                p = a + t * (b - a)
                gh = PatchId.containing(float(p[0]), float(p[1]), self.params).geohash
                if not out or out[-1] != gh:
                    out.append(gh)
        return tuple(out)

    # --- the route ---------------------------------------------------------------------

    def route(self, start: Sequence[float], goal: Sequence[float], mode: str = "auto") -> LongRoute:
        """One route between two lng/lat points (see the module docstring).

        ``mode``: ``auto`` (directly when the ends are within ``direct_max_m``, else over
        the patches), ``direct`` (only directly; ends at most ``MAX_DIRECT_M`` apart) or
        ``patches`` (only over the patches).
        """
        if mode not in ("auto", "direct", "patches"):
            raise ValueError(f"mode must be auto, direct or patches, got {mode!r}")
        t0 = time.perf_counter()
        s = np.asarray(start, dtype=np.float64).reshape(-1)[:2]
        g = np.asarray(goal, dtype=np.float64).reshape(-1)[:2]
        for what, p in (("start", s), ("goal", g)):
            if p.shape != (2,) or not np.isfinite(p).all() or abs(p[0]) > 180 or abs(p[1]) > 90:
                raise ValueError(f"{what} must be a finite (lng, lat) pair, got {p!r}")
        hits0, miss0 = self.cache.hits, self.cache.misses
        d_m = float(sphere_distance_m(s[0], s[1], g[0], g[1]))
        if mode == "direct" and d_m > MAX_DIRECT_M:
            return _fail(
                PlanStatus.OUTSIDE_GRID,
                f"start {_ll(s)} and goal {_ll(g)} are {d_m / 1000:.1f} km apart: a direct "
                f"route is planned only up to {MAX_DIRECT_M / 1000:.0f} km",
                t0,
            )
        if mode == "direct" or (mode == "auto" and d_m <= self.direct_max_m):
            direct = self._direct(s, g, d_m)
            if direct is None and mode == "direct":
                return _fail(
                    PlanStatus.UNREACHABLE,
                    f"no direct route from {_ll(s)} to {_ll(g)} within a box around both "
                    "(outside a no-fly zone and its margin)",
                    t0,
                )
            if direct is not None:
                path, length = direct
                return LongRoute(
                    PlanStatus.OK,
                    "direct",
                    path,
                    length,
                    self.patches_along(path),
                    "direct",
                    seconds=time.perf_counter() - t0,
                )
        out = self._search(s, g, t0)
        if out.ok or out.counters.get("reached_search"):
            return LongRoute(
                out.status,
                out.message,
                out.route,
                out.length_m,
                out.patches,
                out.method,
                out.expanded,
                self.cache.misses - miss0,
                self.cache.hits - hits0,
                time.perf_counter() - t0,
                out.graph_length_m,
                out.counters,
            )
        return out

    def _search(self, s: np.ndarray, g: np.ndarray, t0: float) -> LongRoute:
        params = self.params
        cache = self.cache
        ps_id = PatchId.containing(s[0], s[1], params)
        pg_id = PatchId.containing(g[0], g[1], params)
        Ps = cache.get(ps_id)
        if Ps is None:
            return _fail(
                PlanStatus.OUTSIDE_GRID,
                f"start {_ll(s)} lies in patch {ps_id}, which is not in the store "
                f"{self.store.path} (precompute a box holding it)",
                t0,
            )
        Pg = cache.get(pg_id)
        if Pg is None:
            return _fail(
                PlanStatus.OUTSIDE_GRID,
                f"goal {_ll(g)} lies in patch {pg_id}, which is not in the store "
                f"{self.store.path} (precompute a box holding it)",
                t0,
            )
        gs = cache.graph(Ps)
        s_xy, s_pre, err = self._end_point(gs, s, "start")
        if s_xy is None:
            st = PlanStatus.START_BLOCKED if "inside" in err else PlanStatus.UNREACHABLE
            return _fail(st, err, t0)
        gg = cache.graph(Pg)
        g_xy, g_pre, err = self._end_point(gg, g, "goal")
        if g_xy is None:
            st = PlanStatus.GOAL_BLOCKED if "inside" in err else PlanStatus.UNREACHABLE
            return _fail(st, err, t0)
        start_costs = gs.costs_from(s_xy)[0]
        goal_costs = gg.costs_from(g_xy)[0]
        # Same patch: the direct in-patch route competes with leaving and coming back.
        direct_cost = math.inf
        if Ps is Pg:
            _, direct_cost = gs.shortest_xy(s_xy, g_xy)

        # --- A* state: node 0 start, node 1 goal, then edge points as they are met.
        node_of: dict[tuple[int, int], int] = {}
        members: list[list[tuple[LoadedPatch, int]]] = [[], []]
        node_ll: list[tuple[float, float]] = [(s[0], s[1]), (g[0], g[1])]
        touched: dict[str, tuple[LoadedPatch, np.ndarray, np.ndarray]] = {}
        cap = 1024
        gcost = np.full(cap, np.inf)
        parent = np.full(cap, -1, dtype=np.int64)
        via: list[LoadedPatch | None] = [None] * cap
        closed = np.zeros(cap, dtype=np.bool_)

        def touch(P: LoadedPatch) -> tuple[LoadedPatch, np.ndarray, np.ndarray]:
            nonlocal cap, gcost, parent, closed
            t = touched.get(P.geohash)
            if t is not None:
                return t
            lids = np.empty(len(P.points), dtype=np.int64)
            for k, key in enumerate(map(tuple, P.keys.tolist())):
                lid = node_of.get(key)  # type: ignore[arg-type]
                if lid is None:
                    lid = len(members)
                    node_of[key] = lid  # type: ignore[index]
                    members.append([])
                    node_ll.append((float(P.points[k, 0]), float(P.points[k, 1])))
                members[lid].append((P, k))
                lids[k] = lid
            if len(members) > cap:
                new = max(2 * cap, len(members))
                gcost = np.concatenate([gcost, np.full(new - cap, np.inf)])
                parent = np.concatenate([parent, np.full(new - cap, -1, dtype=np.int64)])
                closed = np.concatenate([closed, np.zeros(new - cap, dtype=np.bool_)])
                via.extend([None] * (new - cap))
                cap = new
            h = _H_FACTOR * sphere_distance_m(P.points[:, 0], P.points[:, 1], g[0], g[1])
            t = (P, lids, h)
            touched[P.geohash] = t
            return t

        heap: list[tuple[float, int]] = []

        def relax(u: int, gu: float, P: LoadedPatch, row: np.ndarray) -> None:
            _, lids, h = touch(P)
            cand = gu + row
            better = (cand < gcost[lids]) & ~closed[lids]
            for k in np.flatnonzero(better):
                v = int(lids[k])
                if cand[k] < gcost[v]:  # a point listed twice in one row cannot, but be safe
                    gcost[v] = cand[k]
                    parent[v] = u
                    via[v] = P
                    heapq.heappush(heap, (float(cand[k] + h[k]), v))

        gcost[0] = 0.0
        touch(Ps)
        touch(Pg)
        relax(0, 0.0, Ps, start_costs)
        if direct_cost < gcost[1]:
            gcost[1] = direct_cost
            parent[1] = 0
            via[1] = Ps
            heapq.heappush(heap, (direct_cost, 1))
        expanded = 0
        while heap:
            _, u = heapq.heappop(heap)
            if closed[u]:
                continue
            closed[u] = True
            expanded += 1
            if u == 1:
                break
            gu = float(gcost[u])
            # Every patch this point lies on: the ones met so far, then its neighbours.
            P0, k0 = members[u][0]
            for di, dj in P0.shared[k0]:
                q = P0.pid.neighbour(di, dj, params)
                if q is not None and q.geohash not in touched:
                    Q = cache.get(q)
                    if Q is not None:
                        touch(Q)
            for P, k in members[u]:
                relax(u, gu, P, P.cost[k].astype(np.float64))
                if P is Pg:
                    cand = gu + goal_costs[k]
                    if cand < gcost[1]:
                        gcost[1] = cand
                        parent[1] = u
                        via[1] = Pg
                        heapq.heappush(heap, (float(cand), 1))
        counters = {
            "reached_search": 1.0,
            "nodes": float(len(members)),
            "patches_touched": float(len(touched)),
        }
        if not closed[1]:
            return LongRoute(
                PlanStatus.UNREACHABLE,
                f"goal {_ll(g)} is not reachable from start {_ll(s)} over the stored patches "
                f"({len(touched)} patches searched)",
                np.empty((0, 2)),
                0.0,
                expanded=expanded,
                counters=counters,
            )
        graph_length = float(gcost[1])
        # --- final waypoints: re-plan each crossing in its patch, join, straighten.
        chain = [1]
        while chain[-1] != 0:
            chain.append(int(parent[chain[-1]]))
        chain.reverse()
        pieces: list[np.ndarray] = []
        crossed: list[str] = []
        if s_pre is not None:
            pieces.append(gs.frame.to_lnglatalt(s_pre[None])[:, :2])
        for a, b in itertools.pairwise(chain):
            P = via[b]
            assert P is not None
            pg = cache.graph(P)
            a_xy = s_xy if a == 0 else pg.points_xy[_local(members[a], P)]
            b_xy = g_xy if b == 1 else pg.points_xy[_local(members[b], P)]
            path, _ = pg.shortest_xy(a_xy, b_xy)
            if not len(path):  # cannot happen: the matrix entry came from this very graph
                path = np.stack([a_xy, b_xy])
            pieces.append(pg.frame.to_lnglatalt(path)[:, :2])
            if not crossed or crossed[-1] != P.geohash:
                crossed.append(P.geohash)
        if g_pre is not None:
            pieces.append(gg.frame.to_lnglatalt(g_pre[None])[:, :2])
        route = np.concatenate(pieces)
        # Exact ends (the joins between pieces are the shared edge points).
        route[0] = s
        route[-1] = g
        keep = np.ones(len(route), dtype=np.bool_)
        keep[1:] = np.any(np.abs(np.diff(route, axis=0)) > 1e-10, axis=1)
        keep[-1] = True
        route = route[keep]
        straight, _, xy = self._straighten(route)
        return LongRoute(
            PlanStatus.OK,
            f"patches: {len(crossed)} patch matrices used, {len(straight) - 2} corner(s)",
            straight,
            polyline_length(xy),
            self.patches_along(straight),
            "patches",
            expanded,
            graph_length_m=graph_length,
            counters=counters,
        )


def _local(members: list[tuple[LoadedPatch, int]], P: LoadedPatch) -> int:
    for Q, k in members:
        if Q is P:
            return k
    raise KeyError(P.geohash)
