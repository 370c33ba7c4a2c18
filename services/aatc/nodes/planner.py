"""The global planner replica: stateless routes on a Zenoh queryable, from a shared store.

A replica (``aatc node planner [--connect ENDPOINT...] [--store DIR] [--node NAME]``, the
command being ``aatc.commands.cluster``) joins the routers as a Zenoh client and answers
``aatc/planner/route`` (``docs/protocol.md``, "Global planner replicas"): a route request
lists a start and goals; each leg is planned by ``LongRangePlanner`` (directly when the
ends are close, otherwise A* over the patch matrices of the store, loaded through an LRU
cache) and the reply carries the whole route with altitudes, its length, the patches it
crossed and the replica's name.

Several replicas run at once over one store (SQLite, read-only here, many readers): each
declares the queryable ``complete``, so a query (Zenoh's default target) reaches one of them,
and another once that one dies.  A replica keeps nothing between queries but its cache, so
any replica gives the same answer.

A thin adapter: Zenoh's callback only queues the query; one worker thread owns the planner
(no locks), validates with ``aatc.wire.messages``, and replies; a bad request gets an error
reply naming the field, and the node keeps serving.

Live zones (``aatc/planner/airspace``, from a cluster frontend that has just given an
operator's zone to its areas) are queued like routes: the worker recomputes the patches the
zone touches before it answers the next route (``LongRangePlanner.set_live_zones``), so no
route it gives afterwards crosses the zone.  A replica keeps its live zones until they are
removed; one started later does not know them, and the areas then refuse its routes that
cross one (``Area.deliver_route``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

import numpy as np
import shapely
import zenoh

from aatc.planning.longrange import DEFAULT_CACHE_PATCHES, DEFAULT_DIRECT_MAX_M, LongRangePlanner
from aatc.planning.patches import sphere_distance_m
from aatc.planning.store import PatchStore, StoreError
from aatc.service.geofence import ZoneError, check_lnglat_zone, lnglat_ring
from aatc.wire import keys
from aatc.wire.messages import (
    AirspaceReply,
    AirspaceRequest,
    ErrorReply,
    RouteReply,
    RouteRequest,
    WireError,
)

__all__ = ["STORE_ENV", "PlannerNode"]

log = logging.getLogger("aatc.nodes.planner")

#: Environment variable naming the store when ``--store`` is not given.
STORE_ENV = "AATC_STORE"


def _with_altitude(route_ll: np.ndarray, alt0: float, alt1: float) -> np.ndarray:
    """(K, 2) lng/lat -> (K, 3), altitude linear in the distance flown along the leg."""
    if len(route_ll) < 2:
        return np.column_stack([route_ll, np.full(len(route_ll), alt0)])
    step = sphere_distance_m(route_ll[:-1, 0], route_ll[:-1, 1], route_ll[1:, 0], route_ll[1:, 1])
    cum = np.concatenate([[0.0], np.cumsum(step)])
    frac = cum / cum[-1] if cum[-1] > 0 else np.linspace(0.0, 1.0, len(cum))
    return np.column_stack([route_ll, alt0 + frac * (alt1 - alt0)])


class PlannerNode:
    """Declare the route queryable and a liveliness token on ``session``; serve until close."""

    def __init__(
        self,
        session: zenoh.Session,
        store_dir: str | None,
        node_id: str = "planner-1",
        cache_patches: int = DEFAULT_CACHE_PATCHES,
        direct_max_m: float = DEFAULT_DIRECT_MAX_M,
        start_worker: bool = True,
    ) -> None:
        """``store_dir`` None: a replica without a store, which refuses every route request
        with ``no_store`` (so that a cluster started before its store exists says why)."""
        self.session = session
        self.node_id = node_id
        self._cache_patches = cache_patches
        self._direct_max_m = direct_max_m
        self.store: PatchStore | None = None
        self.planner: LongRangePlanner | None = None
        self._nfz_hash: str | None = None
        if store_dir is not None:
            self.store = PatchStore.open_reader(store_dir)
            self.planner = LongRangePlanner(self.store, cache_patches, direct_max_m)
            self._nfz_hash = self.store.meta("nfz_hash")
            # Load the compiled kernels now, not on the first drone's query.
            self.planner.warm_up()
        self.served = 0
        self.errors = 0
        self._inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._queryable = session.declare_queryable(
            keys.PLANNER_ROUTE, self._inbox.put, complete=True
        )
        # Its own key too: a service retrying a drone's route asks another replica by name.
        self._own_queryable = session.declare_queryable(
            keys.planner_route_of(node_id), self._inbox.put, complete=True
        )
        #: Live zones by id (lng/lat polygons), avoided beside the store's.
        self.live_zones: dict[str, shapely.Polygon] = {}
        self._airspace_queryable = session.declare_queryable(
            keys.PLANNER_AIRSPACE, lambda q: self._inbox.put(("airspace", q))
        )
        self._token = session.liveliness().declare_token(keys.alive_planner(node_id))
        self._thread = threading.Thread(target=self._run, name=f"aatc-{node_id}", daemon=True)
        if start_worker:  # False: the caller drives ``serve`` (the in-process fuzzers do)
            self._thread.start()

    def close(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._inbox.put(None)
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        self._queryable.undeclare()
        self._own_queryable.undeclare()
        self._airspace_queryable.undeclare()
        self._token.undeclare()
        if self.store is not None:
            self.store.close()

    def __enter__(self) -> PlannerNode:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            query = self._inbox.get()
            if query is None:
                return
            try:
                if isinstance(query, tuple):
                    self.serve_airspace(query[1])
                else:
                    self.serve(query)
            except Exception:  # a reply that could not be sent: the replica keeps serving
                log.exception("planner %s: could not answer a query", self.node_id)

    def serve(self, query: Any) -> None:
        """Answer one route query: a route, or an error reply naming the problem."""
        with query:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                req = RouteRequest.decode(payload)
                query.reply(query.key_expr, self.plan(req).encode())
                self.served += 1
            except WireError as exc:
                self.errors += 1
                log.warning("planner %s: bad route request: %s", self.node_id, exc.message)
                query.reply_err(ErrorReply.of(exc).encode())
            except Exception as exc:  # never let one query stop the replica
                self.errors += 1
                log.exception("planner %s: internal error", self.node_id)
                query.reply_err(ErrorReply("internal", f"internal error: {exc}").encode())

    def serve_airspace(self, query: Any) -> None:
        """Take a live zone (add, change or remove) and reply, or say why not."""
        with query:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                reply = self.take_zone(AirspaceRequest.decode(payload))
                query.reply(query.key_expr, reply.encode())
            except WireError as exc:
                log.warning("planner %s: live zone refused: %s", self.node_id, exc.message)
                query.reply_err(ErrorReply.of(exc).encode())
            except Exception as exc:
                log.exception("planner %s: internal error on a live zone", self.node_id)
                query.reply_err(ErrorReply("internal", f"internal error: {exc}").encode())

    def take_zone(self, req: AirspaceRequest) -> AirspaceReply:
        """Add, change or remove live zone ``req.zone_id``; the patches it touches are
        recomputed before the next route."""
        live = dict(self.live_zones)
        if req.op == "add":
            try:
                check_lnglat_zone(
                    req.zone_id, req.polygon, req.lower_m, req.upper_m, req.start_s, req.end_s
                )
            except ZoneError as exc:
                raise WireError("bad_zone", str(exc)) from None
            live[req.zone_id] = shapely.Polygon(lnglat_ring(req.zone_id, req.polygon))
        elif live.pop(req.zone_id, None) is None:
            raise WireError(
                "unknown_zone", f"planner {self.node_id}: zone {req.zone_id!r}: no such live zone"
            )
        self.live_zones = live
        if self.planner is not None:
            t0 = time.perf_counter()
            redone = self.planner.set_live_zones(live)
            log.info(
                "planner %s: live zone %r %s: %d patch(es) recomputed in %.2f s",
                self.node_id, req.zone_id, req.op, len(redone), time.perf_counter() - t0,
            )  # fmt: skip
        ids = tuple(sorted(live))
        return AirspaceReply(req.op, req.zone_id, ids, ids, 0.0, planners=(self.node_id,))

    def plan(self, req: RouteRequest) -> RouteReply:
        """Every leg of the request, joined (pure apart from the store reads)."""
        t0 = time.perf_counter()
        if self.store is None or self.planner is None:
            raise WireError(
                "no_store",
                f"planner {self.node_id} has no patch store: start it with --store DIR "
                f"(or ${STORE_ENV}); aatc precompute builds one",
            )
        # A precompute with another NFZ set may have run since: then the cached patches and
        # zones are stale; start afresh (one indexed read per request).
        now = self.store.meta("nfz_hash")
        if now != self._nfz_hash:
            log.info("planner %s: the store's NFZ set changed; reloading", self.node_id)
            self.planner = LongRangePlanner(self.store, self._cache_patches, self._direct_max_m)
            self.planner.set_live_zones(self.live_zones)
            self._nfz_hash = now
        wps = np.asarray(req.waypoints, dtype=np.float64)
        parts: list[np.ndarray] = []
        patches: list[str] = []
        methods: list[str] = []
        length = 0.0
        for i in range(len(wps) - 1):
            a, b = wps[i], wps[i + 1]
            try:
                res = self.planner.route(a[:2], b[:2], req.mode)
            except StoreError as exc:
                raise WireError("store", str(exc)) from None
            if not res.ok:
                return RouteReply(
                    str(res.status),
                    f"leg {i}: {res.message}",
                    np.zeros((0, 3)),
                    0.0,
                    (),
                    res.method,
                    self.node_id,
                    1e3 * (time.perf_counter() - t0),
                )
            leg = _with_altitude(res.route, float(a[2]), float(b[2]))
            parts.append(leg if i == 0 else leg[1:])
            length += res.length_m
            for p in res.patches:
                if not patches or patches[-1] != p:
                    patches.append(p)
            if res.method not in methods:
                methods.append(res.method)
        return RouteReply(
            "ok",
            f"{len(wps) - 1} leg(s)",
            np.concatenate(parts),
            length,
            tuple(patches),
            "+".join(methods),
            self.node_id,
            1e3 * (time.perf_counter() - t0),
        )
