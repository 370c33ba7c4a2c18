"""The exact planner (aatc.planning.exact): hand-computed cases, a brute-force reference, bad
input, and its use through RoutePlanner."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from aatc.planning import PlanStatus, RoutePlanner, build_grid
from aatc.planning.exact import DEFAULT_ARC_SEGMENTS, ExactPlanner, VisibilityGraph
from aatc.scenario.model import PLANNER_ALGORITHMS, ScenarioSettings

BOX = (0.0, 0.0, 300.0, 300.0)
SQUARE = shapely.box(100, 100, 200, 200)


def _clearance(path: np.ndarray, zone: shapely.Geometry | list) -> float:
    """Smallest distance from dense samples of the path to the zone(s)."""
    pts = np.concatenate(
        [a + np.linspace(0, 1, 400)[:, None] * (b - a) for a, b in itertools.pairwise(path)]
    )
    zones = zone if isinstance(zone, list) else [zone]
    return min(float(shapely.distance(shapely.points(pts), z).min()) for z in zones)


def test_square_without_margin_goes_over_two_corners() -> None:
    p = ExactPlanner.build([SQUARE], 0.0, BOX)
    res = p.plan((50.0, 150.0), (250.0, 150.0))
    assert res.status is PlanStatus.OK, res.message
    # Hand computed: to a corner (50, 50 away), along the side (100), down to the goal.
    assert res.length_m == pytest.approx(2 * math.hypot(50, 50) + 100, abs=1e-9)
    corners = res.path_xy[1:-1].tolist()
    assert corners in ([[100, 100], [200, 100]], [[100, 200], [200, 200]])
    assert res.path_xy[0].tolist() == [50, 150] and res.path_xy[-1].tolist() == [250, 150]


@pytest.mark.parametrize("arc_segments", [4, DEFAULT_ARC_SEGMENTS, 64])
def test_square_with_margin_matches_the_tangent_arc_length(arc_segments: int) -> None:
    r = 10.0
    p = ExactPlanner.build([SQUARE], r, BOX, arc_segments=arc_segments)
    res = p.plan((50.0, 150.0), (250.0, 150.0))
    assert res.status is PlanStatus.OK
    # The true shortest path at clearance r: tangent from the start to the circle of radius r
    # round corner (100, 100), the arc, the side offset by r, and the mirror image.
    d = math.hypot(50, 50)
    tangent = math.sqrt(d * d - r * r)
    # Heading from -(45 deg + asin(r/d)) to 0 along the side: the arc turns through this.
    turn = math.pi / 4 + math.asin(r / d)
    true = 2 * tangent + 2 * r * turn + 100
    a = math.pi / (4 * arc_segments)
    # Never shorter than the truth (the polygon circumscribes the arcs); longer by at most
    # tan(a)/a on the arcs (plus the tangent points moving out by the circumscription).
    assert res.length_m >= true - 1e-9
    assert res.length_m - true <= 2 * r * turn * (math.tan(a) / a - 1) + 2 * r * (
        1 / math.cos(a) - 1
    )
    assert _clearance(res.path_xy, SQUARE) >= r - 1e-9


def test_direct_line_when_visible_and_empty_zone_list() -> None:
    p = ExactPlanner.build([SQUARE], 20.0, BOX)
    res = p.plan((10.0, 10.0), (290.0, 50.0))
    assert res.status is PlanStatus.OK and res.path_xy.tolist() == [[10, 10], [290, 50]]
    assert res.length_m == pytest.approx(math.hypot(280, 40))
    empty = ExactPlanner.build([], 30.0, BOX)
    res = empty.plan((10.0, 10.0), (290.0, 290.0))
    assert res.status is PlanStatus.OK and len(res.path_xy) == 2
    assert empty.graph.n_corners == 0


def test_u_shaped_zone_pocket() -> None:
    # A U open to the west; the start sits in its pocket, the goal east of its base.
    u = shapely.Polygon([(100, 100), (200, 100), (200, 200), (100, 200), (100, 180),
                         (180, 180), (180, 120), (100, 120)])  # fmt: skip
    p = ExactPlanner.build([u], 0.0, BOX)
    res = p.plan((150.0, 150.0), (250.0, 150.0))
    assert res.status is PlanStatus.OK
    # Out of the pocket round an arm tip (100, 120) or (100, 180), round the outer corner,
    # down to the goal: by symmetry both ways are equal.
    expected = math.hypot(50, 30) + math.hypot(0, 20) + 100 + math.hypot(50, 50)
    assert res.length_m == pytest.approx(expected, abs=1e-9)
    assert _clearance(res.path_xy, u) >= -1e-9
    assert not shapely.LineString(res.path_xy).crosses(u)


def _brute_force_length(polys, margin, box, s, g, arc_segments) -> float:
    """Independent reference: every vertex of free space, every pair tested with shapely."""
    vg = VisibilityGraph(polys, margin, box, arc_segments)
    free = vg.free
    shapely.prepare(free)
    verts = [np.asarray(r.coords)[:-1] for p in getattr(free, "geoms", [free])
             for r in (p.exterior, *p.interiors)]  # fmt: skip
    pts = np.concatenate([np.array([s, g]), *verts])
    n = len(pts)
    i, j = np.triu_indices(n, 1)
    lines = shapely.linestrings(np.stack([pts[i], pts[j]], axis=1))
    ok = shapely.covers(free, lines)
    w = np.hypot(*(pts[i] - pts[j]).T)
    m = csr_matrix((w[ok], (i[ok], j[ok])), shape=(n, n))
    return float(dijkstra(m, directed=False, indices=0)[1])


@pytest.mark.parametrize("seed", range(6))
def test_matches_brute_force_visibility_graph(seed: int) -> None:
    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(5):
        cx, cy = rng.uniform(200, 800, 2)
        k = int(rng.integers(4, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(40, 120) * rng.uniform(0.3, 1.0, k)
        polys.append(shapely.Polygon(np.c_[cx + rad * np.cos(ang), cy + rad * np.sin(ang)]))
    margin = [0.0, 15.0][seed % 2]
    box = (0.0, 0.0, 1000.0, 1000.0)
    p = ExactPlanner.build(polys, margin, box, arc_segments=4)
    free = p.graph.free
    for _ in range(4):
        while True:
            s, g = rng.uniform(0, 1000, (2, 2))
            if free.covers(shapely.Point(s)) and free.covers(shapely.Point(g)):
                break
        res = p.plan(s, g)
        ref = _brute_force_length(polys, margin, box, s, g, 4)
        if math.isinf(ref):
            assert res.status is PlanStatus.UNREACHABLE
            continue
        assert res.status is PlanStatus.OK, res.message
        assert res.length_m == pytest.approx(ref, rel=1e-9, abs=1e-6)
        assert free.buffer(1e-6).covers(shapely.LineString(res.path_xy))
        assert _clearance(res.path_xy, polys) >= margin - 1e-6


def test_statuses_and_bad_input() -> None:
    ring = shapely.Polygon(
        [(200, 200), (800, 200), (800, 800), (200, 800)],
        [[(300, 300), (700, 300), (700, 700), (300, 700)]],
    )
    box = (0.0, 0.0, 1000.0, 1000.0)
    p = ExactPlanner.build([ring, shapely.box(850, 50, 950, 150)], 20.0, box)
    cases = {
        PlanStatus.START_BLOCKED: ((250.0, 500.0), (50.0, 50.0)),
        PlanStatus.GOAL_BLOCKED: ((50.0, 50.0), (900.0, 100.0)),
        PlanStatus.OUTSIDE_GRID: ((50.0, 50.0), (1000.0, 50.0)),
        PlanStatus.UNREACHABLE: ((50.0, 50.0), (500.0, 500.0)),
    }
    for status, (s, g) in cases.items():
        res = p.plan(s, g)
        assert res.status is status, (status, res.message)
        assert res.path_xy.shape == (0, 2) and res.length_m == 0.0 and res.message
    assert "not reachable" in p.plan((50.0, 50.0), (500.0, 500.0)).message
    assert "outside the grid" in p.plan((-1.0, 50.0), (50.0, 50.0)).message
    assert p.plan((500.0, 450.0), (450.0, 550.0)).status is PlanStatus.OK  # inside the ring
    with pytest.raises(ValueError, match="finite"):
        p.plan((np.nan, 0.0), (50.0, 50.0))
    with pytest.raises(ValueError, match="polygon"):
        ExactPlanner.build([shapely.Point(1, 1)], 10.0, box)
    with pytest.raises(ValueError, match="margin"):
        ExactPlanner.build([], -1.0, box)
    with pytest.raises(ValueError, match="bounds"):
        ExactPlanner.build([], 1.0, (0.0, 0.0, 0.0, 10.0))
    # A goal in a margin pocket that no straight segment can leave: unreachable, not a crash.
    pocket = ExactPlanner.build([ring], 300.0, box)
    res = pocket.plan((50.0, 50.0), (500.0, 500.0))
    assert res.status is PlanStatus.UNREACHABLE


def test_margin_band_endpoints_escape_straight() -> None:
    p = ExactPlanner.build([SQUARE], 30.0, BOX)
    start, goal = np.array([85.0, 150.0]), np.array([215.0, 140.0])  # 15 m from the square
    res = p.plan(start, goal)
    assert res.status is PlanStatus.OK, res.message
    path = res.path_xy
    assert path[0].tolist() == start.tolist() and path[-1].tolist() == goal.tolist()
    # The escape leaves straight away from the zone (west), to the margin.
    assert path[1][1] == pytest.approx(150.0) and path[1][0] == pytest.approx(100 - 30 / math.cos(
        math.pi / (4 * DEFAULT_ARC_SEGMENTS)), abs=1e-5)  # fmt: skip
    assert _clearance(path[1:-1], SQUARE) >= 30.0 - 1e-6
    assert _clearance(path, SQUARE) > 0.0


def test_self_intersecting_and_degenerate_zones() -> None:
    bowtie = shapely.Polygon([(100, 100), (200, 200), (200, 100), (100, 200)])
    assert not bowtie.is_valid
    p = ExactPlanner.build([bowtie], 10.0, BOX)
    res = p.plan((50.0, 150.0), (250.0, 150.0))
    assert res.status is PlanStatus.OK
    # Both lobes are avoided (by the margin) and the crossing point too.
    assert _clearance(res.path_xy, shapely.make_valid(bowtie)) >= 10.0 - 1e-6
    assert p.plan((120.0, 150.0), (250.0, 150.0)).status is PlanStatus.START_BLOCKED
    # Zero area: the outline (a line) is the zone, inflated like any other.
    flat = shapely.Polygon([(150, 50), (150, 250), (150, 150)])
    p = ExactPlanner.build([flat], 10.0, BOX)
    res = p.plan((100.0, 150.0), (200.0, 150.0))
    assert res.status is PlanStatus.OK
    assert _clearance(res.path_xy, shapely.LineString([(150, 50), (150, 250)])) >= 10.0 - 1e-6
    # The grid planner on the same inputs, and on no zones at all: clear results too.
    grid = build_grid([bowtie, flat], BOX, 5.0, 10.0)
    empty = build_grid([], BOX, 5.0, 10.0)
    for alg in PLANNER_ALGORITHMS:
        r = RoutePlanner(grid, alg).plan((20.0, 20.0), (280.0, 280.0))
        assert r.status is PlanStatus.OK, (alg, r.message)
        assert RoutePlanner(grid, alg).plan((150.0, 150.0), (5.0, 5.0)).status in (
            PlanStatus.START_BLOCKED,
            PlanStatus.UNREACHABLE,
        )
        r = RoutePlanner(empty, alg).plan((20.0, 20.0), (280.0, 200.0))
        assert r.status is PlanStatus.OK and len(r.path_xy) == 2


def test_route_planner_exact_is_the_default_and_uses_the_grid_polygons() -> None:
    assert ScenarioSettings().planner == "exact"
    grid = build_grid([SQUARE], BOX, 10.0, 20.0)
    rp = RoutePlanner(grid)
    assert rp.algorithm == "exact"
    res = rp.plan((50.0, 150.0), (250.0, 150.0))
    direct = ExactPlanner.build([SQUARE], 20.0, grid.extent_xy_m).plan(
        (50.0, 150.0), (250.0, 150.0)
    )
    assert res.status is PlanStatus.OK and res.length_m == pytest.approx(direct.length_m)
    # Grid routes (danger band of margin + a cell diagonal) are feasible for the exact problem,
    # so never shorter than exact.
    for alg in ("astar", "theta", "lazy-theta"):
        assert RoutePlanner(grid, alg).plan((50.0, 150.0), (250.0, 150.0)).length_m >= res.length_m
    # The exact route never touches a blocked cell: the service's replan check stays quiet.
    assert grid.segments_clear(res.path_xy[:-1], res.path_xy[1:]).all()
    through = rp.plan_through(np.array([[50.0, 150.0], [250.0, 150.0], [250.0, 250.0]]))
    assert through.status is PlanStatus.OK and "2 leg(s)" in through.message


def test_scenario_loader_accepts_every_planner_name() -> None:
    import json
    from pathlib import Path

    from aatc.scenario.io import ScenarioError, parse_scenario

    data = json.loads((Path(__file__).resolve().parents[2] / "scenarios" / "demo.json").read_text())
    for name in PLANNER_ALGORITHMS:
        data["settings"] = {"planner": name}
        assert parse_scenario(data).settings.planner == name
    data["settings"] = {"planner": "dijkstra"}
    with pytest.raises(ScenarioError, match=r"settings\.planner.*'exact'"):
        parse_scenario(data)


@pytest.mark.parametrize("margin", [0.0, 30.0, 100.0])
def test_axis_aligned_blocks_match_brute_force(margin: float) -> None:
    # Rectangles (the suite's tunnel and wall) put many vertices on one line: the case where
    # a segment runs along an edge or through several corners.
    polys = [shapely.box(100, 100, 900, 300), shapely.box(100, 500, 900, 700)]
    polys.append(shapely.box(400, 300, 420, 500))
    box = (0.0, 0.0, 1000.0, 1000.0)
    p = ExactPlanner.build(polys, margin, box, arc_segments=4)
    rng = np.random.default_rng(int(margin))
    for _ in range(6):
        while True:
            s, g = rng.uniform(0, 1000, (2, 2))
            if p.graph.in_free(s) and p.graph.in_free(g):
                break
        res = p.plan(s, g)
        ref = _brute_force_length(polys, margin, box, s, g, 4)
        if math.isinf(ref):
            assert res.status is PlanStatus.UNREACHABLE
        else:
            assert res.length_m == pytest.approx(ref, rel=1e-9, abs=1e-6)
