"""Live zones in the long-range planner: the patches a new zone touches are recomputed in
memory, and routes go round it as they would over a store computed with it.

A small store without zones (precision-5 patches, edge points every 500 m, about a second
to compute); a 12 km route across it, straight until a zone is put on its line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from aatc.geo import LocalFrame
from aatc.planning.longrange import LongRangePlanner
from aatc.planning.patches import PatchParams
from aatc.planning.precompute import precompute
from aatc.planning.store import PatchStore

PARAMS = PatchParams(precision=5, spacing_m=500.0)
BBOX = (-0.20, 51.45, -0.05, 51.52)
START, GOAL = (-0.19, 51.48), (-0.06, 51.49)
FRAME = LocalFrame.around(-0.125, 51.485)


def _zone(lng: float, lat: float, half_m: float) -> shapely.Polygon:
    c = FRAME.xy(np.array(lng), np.array(lat))
    sq = [
        (c[0] + dx * half_m, c[1] + dy * half_m) for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
    ]
    return shapely.Polygon(FRAME.to_lnglatalt(np.array(sq))[:, :2])


#: On the straight line, half-way.
ZONE = _zone(-0.125, 51.485, 400.0)


@pytest.fixture(scope="module")
def stores(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("live")
    bare, with_zone = tmp / "bare", tmp / "with-zone"
    precompute(str(bare), BBOX, [], PARAMS, progress=None)
    precompute(str(with_zone), BBOX, [ZONE], PARAMS, progress=None)
    return bare, with_zone


def _length_and_clearance(route: np.ndarray) -> tuple[float, float]:
    xy = FRAME.xy(route[:, 0], route[:, 1]).reshape(-1, 2)
    line = shapely.LineString(xy)
    zone_xy = shapely.Polygon(FRAME.xy(*np.asarray(ZONE.exterior.coords).T).reshape(-1, 2))
    return line.length, line.distance(zone_xy)


def test_a_live_zone_is_avoided_like_a_stored_one_and_forgotten_when_removed(
    stores: tuple[Path, Path],
) -> None:
    bare, with_zone = stores
    planner = LongRangePlanner(PatchStore.open_reader(bare), direct_max_m=1000.0)
    straight = planner.route(START, GOAL)
    assert straight.ok and straight.method == "patches"
    length0, clear0 = _length_and_clearance(straight.route)
    assert clear0 == 0.0  # straight through where the zone will be

    redone = planner.set_live_zones({"notam-1": ZONE})
    assert redone  # the patches the zone touches, recomputed
    assert set(redone) <= set(PatchStore.open_reader(bare).geohashes())
    live = planner.route(START, GOAL)
    assert live.ok
    length1, clear1 = _length_and_clearance(live.route)
    assert clear1 >= PARAMS.margin_m * (1 - 1e-3)
    assert length1 > length0 + 10.0
    # As long as over a store computed with the zone.
    ref = LongRangePlanner(PatchStore.open_reader(with_zone), direct_max_m=1000.0).route(
        START, GOAL
    )
    assert ref.ok
    assert length1 == pytest.approx(_length_and_clearance(ref.route)[0], rel=1e-3)
    # The same zone again changes nothing; removing it restores the straight route.
    assert planner.set_live_zones({"notam-1": ZONE}) == ()
    assert set(planner.set_live_zones({})) == set(redone)
    again = planner.route(START, GOAL)
    assert _length_and_clearance(again.route)[0] == pytest.approx(length0, rel=1e-6)


def test_a_short_direct_leg_avoids_a_live_zone_too(stores: tuple[Path, Path]) -> None:
    bare, _ = stores
    planner = LongRangePlanner(PatchStore.open_reader(bare))  # 5 km: planned directly
    a, b = (-0.135, 51.485), (-0.115, 51.485)
    assert _length_and_clearance(planner.route(a, b).route)[1] == 0.0
    planner.set_live_zones({"z": ZONE})
    res = planner.route(a, b)
    assert res.ok and res.method == "direct"
    assert _length_and_clearance(res.route)[1] >= PARAMS.margin_m * (1 - 1e-3)
