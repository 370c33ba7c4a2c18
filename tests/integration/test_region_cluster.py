"""A region cluster over real Zenoh: long journeys flown through areas of their own airspace.

A cluster in one process (``cluster.harness.InProcessCluster``: a router, a frontend, one
member per area, each node its own Zenoh session) serves a small region of central London
(7 km x 4.4 km) in 6 areas of contiguous precision-6 cells (``block_areas``), each planning
by its own share of one airspace file (``aatc.service.airspace``), in its own frame, over
its own box (its cells plus 1.4 km).  Two planner replicas serve a store precomputed from
the same file.  The scenario, flown lockstep by the bench, has three journeys of 5-6 km
that leave the box of the area they start in (so their routes come from the replicas and are
handed from area to area with the drone) and a short hop that stays local; two zones of the
airspace lie on the long journeys' lines.  Every drone lands, no separation is lost, no zone
is entered, the drones change areas, and each replica route keeps the margin and is within
2 % of the exact planner's over the whole region.  The scale is a test's: the region
cluster of ``deploy/cluster.region.json5`` flies London -> Oxford the same way
(``docs/cluster.md``, "A region"; figures in ``docs/benchmarks.md``).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import shapely
import zenoh
from cluster.harness import InProcessCluster

from aatc.client import connect
from aatc.config import zenoh_config
from aatc.geo import LocalFrame
from aatc.geo.areas import block_areas
from aatc.harness.lockstep import fly_zenoh
from aatc.nodes.planner import PlannerNode
from aatc.planning.exact import ExactPlanner
from aatc.planning.nfzset import load_nfz_file
from aatc.planning.patches import PatchParams
from aatc.planning.precompute import precompute
from aatc.scenario.io import parse_scenario

BBOX = (-0.20, 51.48, -0.10, 51.52)
PRECISION = 6
PARAMS = PatchParams(5, 500.0, 30.0)
FRAME = LocalFrame.around(0.5 * (BBOX[0] + BBOX[2]), 0.5 * (BBOX[1] + BBOX[3]))


def _square(lng: float, lat: float, half_m: float, name: str) -> dict:
    """A square zone of side ``2 half_m`` round (lng, lat), from the ground to 500 m."""
    c = FRAME.xy(np.array(lng), np.array(lat))
    steps = ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))
    lla = FRAME.to_lnglatalt(
        np.array([(c[0] + dx * half_m, c[1] + dy * half_m) for dx, dy in steps])
    )
    return {
        "type": "Feature",
        "properties": {"name": name, "lowerM": 0.0, "upperM": 500.0},
        "geometry": {"type": "Polygon", "coordinates": [[[float(p[0]), float(p[1])] for p in lla]]},
    }


ZONES = [_square(-0.150, 51.500, 250.0, "west lake"), _square(-0.135, 51.510, 200.0, "north park")]


def _wp(lng: float, lat: float, alt: float = 60.0) -> dict:
    return {"lng": lng, "lat": lat, "alt": alt}


SCENARIO = {
    "name": "region journeys",
    "timeLimit": 1800,
    "drones": [
        # West to east through 'west lake' (5.6 km), and back 40 m higher, later.
        {"uid": "east-bound", "startTime": 1,
         "waypoints": [_wp(-0.190, 51.5002), _wp(-0.110, 51.4998)]},
        {"uid": "west-bound", "startTime": 30,
         "waypoints": [_wp(-0.112, 51.5010, 100.0), _wp(-0.188, 51.4992, 100.0)]},
        # South-west to north-east past 'north park' (6 km).
        {"uid": "diagonal", "startTime": 10,
         "waypoints": [_wp(-0.180, 51.487), _wp(-0.125, 51.514)]},
        # A hop inside one area: planned there.
        {"uid": "hop", "startTime": 5, "waypoints": [_wp(-0.185, 51.515), _wp(-0.178, 51.515)]},
    ],
    "noFlyZones": ZONES,
}  # fmt: skip
REMOTE = {"east-bound", "west-bound", "diagonal"}


@pytest.fixture(scope="module")
def region(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[InProcessCluster, Path]]:
    tmp = tmp_path_factory.mktemp("region")
    airspace = tmp / "airspace.geojson"
    airspace.write_text(
        json.dumps({"type": "FeatureCollection", "coverage": list(BBOX), "features": ZONES})
    )
    store = tmp / "store"
    precompute(str(store), BBOX, load_nfz_file(airspace), PARAMS, progress=None)
    doc = {
        "precision": PRECISION,
        "bbox": list(BBOX),
        "halo_m": 400,
        "areas": block_areas(BBOX, PRECISION, 3500.0),
        "airspace": str(airspace),
    }
    with InProcessCluster(pairs=False, doc=doc) as cluster:
        sessions = [zenoh.open(zenoh_config("client", connect=cluster.endpoints)) for _ in "ab"]
        planners = [
            PlannerNode(s, str(store), f"planner-{i}") for i, s in enumerate(sessions, start=1)
        ]
        try:
            yield cluster, store
        finally:
            for p in planners:
                p.close()
            for s in sessions:
                s.close()


def test_long_journeys_fly_through_the_region_s_areas_on_the_replicas_routes(
    region: tuple[InProcessCluster, Path],
) -> None:
    cluster, _store = region
    assert len(cluster.config.table.areas) == 6
    shares = {m.area: m.airspace for m in cluster.members.values()}
    # Each area holds its own share: not every area holds both zones.
    assert all(s is not None for s in shares.values())
    assert sorted(len(s.zones) for s in shares.values() if s is not None)[0] < len(ZONES)
    run = fly_zenoh(parse_scenario(SCENARIO), cluster.endpoints)
    rep = run.report
    assert (rep["losses_of_separation"], rep["nfz_intrusions"]) == (0, 0)
    assert rep["drones_landed"] == len(SCENARIO["drones"]), [
        (d["uid"], d["state"]) for d in rep["drones"]
    ]
    kinds = Counter((e["type"], e["uid"]) for e in run.events)
    # The long journeys waited for the replicas; the hop did not.
    assert {u for (t, u) in kinds if t == "route_pending"} == REMOTE
    # The drones changed areas on the way, taking their routes with them.
    assert sum(n for (t, _u), n in kinds.items() if t == "handover_in") >= 3
    assert {u for (t, u) in kinds if t == "handover_in"} >= {"east-bound", "west-bound"}
    # Each replica route keeps the margin and is the exact planner's over the whole region.
    routes = {d["uid"]: np.asarray(d["route"]) for d in run.log["drones"]}
    polys = [
        shapely.Polygon(FRAME.xy(*np.asarray(z["geometry"]["coordinates"][0]).T).reshape(-1, 2))
        for z in ZONES
    ]
    corners = FRAME.xy(np.array([BBOX[0], BBOX[2]]), np.array([BBOX[1], BBOX[3]]))
    exact = ExactPlanner.build(polys, PARAMS.margin_m, (*corners.min(axis=0), *corners.max(axis=0)))
    bent = 0
    for uid in REMOTE:
        xy = FRAME.xy(routes[uid][:, 0], routes[uid][:, 1]).reshape(-1, 2)
        line = shapely.LineString(xy)
        assert min(line.distance(p) for p in polys) >= PARAMS.margin_m - 0.05, uid
        ref = exact.plan(xy[0], xy[-1])
        assert ref.ok, ref.message
        assert line.length <= 1.02 * ref.length_m, (uid, line.length, ref.length_m)
        bent += line.length > 1.001 * np.linalg.norm(xy[-1] - xy[0])
    assert bent >= 2  # the zones were in the way


def test_a_live_zone_reaches_the_areas_and_the_replicas_and_long_routes_go_round_it(
    region: tuple[InProcessCluster, Path],
) -> None:
    """A zone added through the frontend is taken by the areas it concerns and by both
    replicas, which recompute the patches it touches: a long journey registered across it
    then gets a replica route round it (which the area, holding the zone, accepts)."""
    cluster, _store = region
    start, goal = (-0.190, 51.514, 60.0), (-0.110, 51.514, 60.0)  # leaves the area's box
    notam = _square(-0.160, 51.514, 300.0, "notam")
    ring = notam["geometry"]["coordinates"][0]
    hop = [_wp(-0.185, 51.486), _wp(-0.180, 51.486)]
    with connect(cluster.endpoints) as client:
        scn = {"name": "live zone", "timeLimit": 600, "noFlyZones": ZONES,
               "drones": [{"uid": "hop", "startTime": 1, "waypoints": hop}]}  # fmt: skip
        sess = client.load_environment(scn).session
        reply = client.add_zone("notam", ring, session=sess)
        assert reply.planners == ("planner-1", "planner-2")
        assert reply.areas and not reply.failed
        drone = client.drone("across")
        res = drone.register([start, goal], t=0.0)
        assert res.accepted and res.status == "route_pending", res.message
        route = None
        for t in range(1, 40):
            seq = drone.send_telemetry(start, (0.0, 0.0, 0.0), float(t))
            client.lockstep_ingest(sess, float(t), [("across", seq)])
            rep = client.lockstep_tick(sess, float(t))
            got = [
                e for e in rep.events if e["uid"] == "across" and e["type"] in ("route", "no_route")
            ]
            if got:
                route = got[0]
                break
            time.sleep(0.05)
        assert route is not None and route["type"] == "route", route
        xy = FRAME.xy(*np.asarray(route["route"])[:, :2].T).reshape(-1, 2)
        zone = shapely.Polygon(FRAME.xy(*np.asarray(ring).T).reshape(-1, 2))
        assert shapely.LineString(xy).distance(zone) >= PARAMS.margin_m * (1 - 1e-3)
        # Removed: from the replicas too.
        gone = client.remove_zone("notam", session=sess)
        assert gone.planners == ("planner-1", "planner-2")
