"""A 40 km x 40 km area at 10 m cells fits and works, end to end through the service."""

from __future__ import annotations

import numpy as np
import shapely

from aatc.constants import MAX_AREA_SIDE_M
from aatc.geo import LocalFrame
from aatc.scenario.io import parse_scenario
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.types import Registration, TelemetryBatch

REF = (-0.1276, 51.5072)


def test_forty_km_area_routes_across_and_commands() -> None:
    frame = LocalFrame.around(*REF)
    half = MAX_AREA_SIDE_M / 2 - 100.0
    rng = np.random.default_rng(4)
    zones, polys = [], []
    for k in range(25):
        cx, cy = rng.uniform(-half * 0.8, half * 0.8, 2)
        r = rng.uniform(300, 1500)
        poly = shapely.Point(cx, cy).buffer(r, quad_segs=4)
        polys.append(poly)
        ring = frame.to_lnglatalt(np.array([[x, y, 0.0] for x, y in poly.exterior.coords]))
        zones.append(
            {
                "type": "Feature",
                "properties": {"name": f"z{k}"},
                "geometry": {"type": "Polygon", "coordinates": [ring[:, :2].tolist()]},
            }
        )
    union = shapely.union_all(polys)
    corners = np.array([[-half, -half, 80.0], [half, half, 80.0]])
    assert not union.contains(shapely.points(corners[:, :2])).any()
    lla = frame.to_lnglatalt(corners)
    wps = [{"lng": float(p[0]), "lat": float(p[1]), "alt": 80.0} for p in lla]
    sc = parse_scenario(
        {
            "name": "40 km",
            "timeLimit": 20000,
            "drones": [{"uid": "far", "startTime": 0, "waypoints": wps}],
            "noFlyZones": zones,
        }
    )
    env = Environment.from_scenario(sc)
    rows, cols = env.grid.shape
    assert rows * env.grid.cell_size_m >= MAX_AREA_SIDE_M - 200
    assert cols * env.grid.cell_size_m >= MAX_AREA_SIDE_M - 200
    area = Area(env)
    res = area.register(Registration("far", np.array([[w["lng"], w["lat"], 80.0] for w in wps])))
    assert res.routed, res.message
    route = area.route_of("far")
    straight = float(np.linalg.norm(route.points_m[-1] - route.points_m[0]))
    assert straight <= route.length_m < straight * 1.15
    # The whole route keeps the margin from the real zone polygons (in the area's frame).
    union = shapely.union_all(list(env.local.nfz_polygons))
    pts = np.concatenate(
        [
            a + np.linspace(0, 1, 400)[:, None] * (b - a)
            for a, b in zip(route.points_m[:-1], route.points_m[1:], strict=True)
        ]
    )
    assert (
        shapely.distance(union, shapely.points(pts[:, :2])).min() >= sc.settings.nfz_margin_m - 1e-6
    )
    area.ingest(TelemetryBatch.single("far", 1.0, tuple(lla[0]), (0.0, 0.0, 0.0)))
    cmds = area.tick(1.0)
    assert cmds.uids == ("far",) and np.linalg.norm(cmds.vel_enu_mps[0]) > 4.0
