"""Long routes at registration, over real Zenoh: the dev node asks the planner replicas.

A dev node (router + service) flies a region scenario whose one drone sets a small planning
box; a drone registering a 10 km journey leaves it, so its route is asked of two planner
replicas on one small store (``tests/integration/test_planner_replicas.py``'s).  The replica
it asks first is hung (its worker never runs: a replica that is slow or frozen) and is
closed while it is being asked; the route still comes, from the other replica, and
meanwhile every command is HOLD with the reason ``route_pending``.  The route the drone is
then steered on keeps the NFZ margin everywhere and is as long as the exact planner's over
the whole region.  A fetcher with no replica alive gives up, bounded, with the reason.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import shapely
import zenoh
from cluster.harness import InProcessCluster
from test_planner_replicas import BBOX, GOAL, PARAMS, START, store  # noqa: F401 (fixture)

from aatc.client import connect
from aatc.config import zenoh_config
from aatc.geo import LocalFrame
from aatc.nodes.devnode import DevNode
from aatc.nodes.planner import PlannerNode
from aatc.nodes.router import open_router
from aatc.nodes.routes import PLANNER_UNAVAILABLE, RouteFetcher, RouteNews, replica_order
from aatc.planning.exact import ExactPlanner
from aatc.planning.patches import PatchId
from aatc.planning.store import PatchStore
from aatc.service.area import DroneStatus
from aatc.service.types import RouteAsk

HOLD, VELOCITY = 2, 0


def _scenario(zones: list[shapely.Geometry]) -> dict:
    """A region scenario: the store's zones, one short hop that sets the planning box."""
    hop = [{"lng": START[0], "lat": START[1], "alt": 60.0},
           {"lng": START[0] + 0.005, "lat": START[1], "alt": 60.0}]  # fmt: skip
    return {
        "name": "long routes",
        "timeLimit": 3000,
        "settings": {"region": True},
        "drones": [{"uid": "hop", "startTime": 1, "waypoints": hop}],
        "noFlyZones": [
            {"type": "Feature", "properties": {}, "geometry": shapely.geometry.mapping(z)}
            for z in zones
        ],
    }


def _wait(what: str, cond, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


NAMES = {"planner-a", "planner-b"}
#: A drone whose route asks planner-a first: the hung one.
UID = next(u for u in (f"far-{i}" for i in range(50)) if replica_order(u, NAMES)[0] == "planner-a")


def _fly_long_registration(endpoints: list[str], store_dir: Path, fetchers) -> np.ndarray:
    """Two replicas on ``endpoints``, planner-a hung (and closed while it is asked); a drone
    registers a journey beyond the planning box, holds with ``route_pending`` until its
    route comes from planner-b, then is steered on it.  Returns that route (lng/lat/alt)."""
    zones = list(PatchStore.open_reader(store_dir).nfz())
    sessions = [zenoh.open(zenoh_config("client", connect=endpoints)) for _ in NAMES]
    hung = PlannerNode(sessions[0], str(store_dir), "planner-a", start_worker=False)
    live = PlannerNode(sessions[1], str(store_dir), "planner-b")
    closed = False
    try:
        with connect(endpoints) as client:
            sess = client.load_environment(_scenario(zones)).session
            for f in fetchers():
                _wait("both replicas' tokens", lambda f=f: f.replicas() == NAMES)
            drone = client.drone(UID)
            reply = drone.register([(*START, 60.0), (*GOAL, 60.0)], t=0.0)
            assert reply.accepted and reply.status == "route_pending", reply.message
            assert not len(reply.route)

            def tick(t: float):
                seq = drone.send_telemetry((*START, 60.0), (0.0, 0.0, 0.0), t)
                client.lockstep_ingest(sess, t, [(UID, seq)])
                rep = client.lockstep_tick(sess, t)
                cmd = drone.wait_command(t, 5.0)
                assert cmd is not None and cmd.tick == t
                return rep, cmd

            route, reasons, t = None, [], 0.0
            while route is None:
                t += 1.0
                assert t < 60, f"no route after {t:g} ticks: {reasons[-3:]}"
                rep, cmd = tick(t)
                route = next(
                    (e for e in rep.events if e["type"] == "route" and e["uid"] == UID), None
                )
                if route is None:
                    assert cmd.kind == HOLD, cmd
                    assert cmd.reason.startswith("route_pending"), cmd.reason
                    reasons.append(cmd.reason)
                if not closed and "planner-a" in cmd.reason:
                    hung.close()  # killed while it is being asked
                    closed = True
                time.sleep(0.1)
            assert closed
            assert any("asking planner replica planner-a" in r for r in reasons)
            assert route["source"] == "planner-b"
            # Steered on it from the next tick on, toward its first waypoint.
            _, cmd = tick(t + 1.0)
            assert cmd.kind == VELOCITY and cmd.reason == "", cmd
            lla = np.asarray(route["route"])
            assert np.allclose(cmd.next_waypoint[:2], lla[1, :2], atol=1e-6)
            return lla
    finally:
        live.close()
        if not closed:
            hung.close()
        for s in sessions:
            s.close()


def test_a_long_registration_holds_then_flies_the_route_from_the_replica_alive(
    store: Path,  # noqa: F811
) -> None:
    with DevNode.local(route_timeout_s=1.5, route_attempts=3) as dev:
        lla = _fly_long_registration(dev.endpoints, store, lambda: [dev.service._routes])
    _check_route(store, lla)


def test_a_cluster_area_asks_the_replicas_and_both_members_fly_the_route(
    store: Path,  # noqa: F811
) -> None:
    with InProcessCluster() as cluster:
        for m in cluster.members.values():
            m._route_timeout_s, m._route_attempts = 1.5, 3
        lla = _fly_long_registration(
            cluster.endpoints,
            store,
            lambda: [m._routes for m in cluster.members.values() if m._routes is not None],
        )
        # Both members of the owning pair hold the same route (each asked for it).
        owners = [
            m for m in cluster.members.values()
            if m._area_core is not None and UID in m._area_core
            and m._area_core.status_of(UID) == DroneStatus.ACTIVE
        ]  # fmt: skip
        assert len(owners) == 2 and owners[0].area == owners[1].area
        _wait("the backup's route", lambda: all(m._area_core.route_of(UID) for m in owners))
        for m in owners:
            assert np.allclose(m._area_core.route_of(UID).points_lla, lla, atol=1e-7)
    _check_route(store, lla)


def _check_route(store_dir: Path, lla: np.ndarray) -> None:
    zones = list(PatchStore.open_reader(store_dir).nfz())
    # The route keeps the margin from every zone, and is the exact planner's over the whole
    # region (one frame round the region; the store's zones and margin).
    frame = LocalFrame.around(0.5 * (BBOX[0] + BBOX[2]), 0.5 * (BBOX[1] + BBOX[3]))
    xy = frame.xy(lla[:, 0], lla[:, 1]).reshape(-1, 2)
    polys = [shapely.Polygon(frame.xy(*np.asarray(z.exterior.coords).T).reshape(-1, 2))
             for z in zones]  # fmt: skip
    line = shapely.LineString(xy)
    clearance = min(line.distance(p) for p in polys)
    assert clearance >= PARAMS.margin_m - 0.05, clearance
    # The whole region: every patch the store holds.
    reader = PatchStore.open_reader(store_dir)
    b = np.array([PatchId.from_geohash(g).bounds(reader.params) for g in reader.geohashes()])
    w, s, e, n = b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()
    corners = frame.xy(np.array([w, e, e, w]), np.array([s, s, n, n])).reshape(-1, 2)
    box = (*corners.min(axis=0), *corners.max(axis=0))
    exact = ExactPlanner.build(polys, PARAMS.margin_m, box)
    ref = exact.plan(xy[0], xy[-1])
    assert ref.ok, ref.message
    length = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    assert 0.999 * ref.length_m <= length <= 1.02 * ref.length_m  # the 2 % target
    assert length > 1.001 * np.linalg.norm(xy[-1] - xy[0])  # the zones are in the way


def test_with_no_replica_alive_the_fetcher_gives_up_and_says_why() -> None:
    from aatc.config import free_port

    router = open_router([f"tcp/127.0.0.1:{free_port()}"])
    got: list[RouteNews] = []
    try:
        with RouteFetcher(router, got.append, attempts=2, no_replica_wait_s=0.05) as fetcher:
            fetcher.submit(RouteAsk("d1", 7, np.array([[*START, 60.0], [*GOAL, 60.0]])), "tag")
            _wait("the outcome", lambda: any(n.done for n in got))
    finally:
        router.close()
    *notes, last = got
    assert [n.message for n in notes] == [
        "no planner replica is alive (attempt 1 of 2)",
        "no planner replica is alive (attempt 2 of 2)",
    ]
    assert (last.uid, last.ask, last.tag, last.status) == ("d1", 7, "tag", PLANNER_UNAVAILABLE)
    assert "no planner replica gave a route in 2 attempts" in last.message
