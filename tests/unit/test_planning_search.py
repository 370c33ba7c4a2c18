"""Grid searches (aatc.planning.search) and the route planner (aatc.planning.planner)."""

from __future__ import annotations

import heapq
import itertools
import math

import numpy as np
import pytest
import shapely

from aatc.planning import SEARCHES, Grid, PlanStatus, RoutePlanner, build_grid
from aatc.planning.search import (
    _clearance,
    _los,
    astar,
    drop_collinear,
    lazy_theta_star,
    line_of_sight,
    path_length,
    theta_star,
)
from aatc.scenario.model import PLANNER_ALGORITHMS

ANY_ANGLE = (theta_star, lazy_theta_star)
ALL = (astar, theta_star, lazy_theta_star)


def _octile(a: tuple[int, int], b: tuple[int, int]) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (math.sqrt(2) - 1) * min(dr, dc)


def _dijkstra(trav: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    """Independent reference: 8-connected, diagonal sqrt(2), no corner cutting."""
    rows, cols = trav.shape
    dist = {start: 0.0}
    heap = [(0.0, start)]
    done = set()
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) in done:
            continue
        done.add((r, c))
        if (r, c) == goal:
            return d
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= nr < rows and 0 <= nc < cols):
                    continue
                if not trav[nr, nc] or (dr and dc and not (trav[r, nc] and trav[nr, c])):
                    continue
                nd = d + (math.sqrt(2) if dr and dc else 1.0)
                if nd < dist.get((nr, nc), math.inf):
                    dist[(nr, nc)] = nd
                    heapq.heappush(heap, (nd, (nr, nc)))
    return math.inf


def _check_path(trav: np.ndarray, res, start, goal, any_angle: bool) -> None:
    cells = res.cells
    assert cells.shape[1] == 2 and len(cells) >= 1
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    assert trav[cells[:, 0], cells[:, 1]].all()
    assert res.length_cells == pytest.approx(path_length(cells), abs=1e-9)
    for a, b in itertools.pairwise(cells):
        if any_angle:
            assert line_of_sight(trav, a, b)
        else:
            assert np.abs(a - b).max() == 1  # A* moves between neighbours only
            assert line_of_sight(trav, a, b)  # ... and never cuts a corner


def test_searches_table_matches_scenario_names() -> None:
    # Every grid search has a scenario name; "exact" is the polygon planner.
    assert set(SEARCHES) | {"exact"} == set(PLANNER_ALGORITHMS)
    assert SEARCHES["astar"] is astar
    assert SEARCHES["theta"] is theta_star
    assert SEARCHES["lazy-theta"] is lazy_theta_star


def test_open_grid() -> None:
    trav = np.ones((30, 50), dtype=bool)
    s, g = (2, 3), (27, 45)
    r = astar(trav, s, g)
    assert r.found and r.los_checks == 0
    assert r.length_cells == pytest.approx(_octile(s, g), abs=1e-9)
    _check_path(trav, r, s, g, any_angle=False)
    # Tie-breaking toward larger g: no flooding of the many equal-f nodes.
    assert r.expanded <= 60
    assert drop_collinear(r.cells).shape[0] == 3  # one diagonal run, one straight run
    for f in ANY_ANGLE:
        r = f(trav, s, g)
        assert r.found and len(r.cells) == 2
        assert r.length_cells == pytest.approx(math.dist(s, g), abs=1e-9)
    for f in ALL:
        r = f(trav, s, s)
        assert r.found and len(r.cells) == 1 and r.length_cells == 0.0


def test_wall_with_gap() -> None:
    trav = np.ones((21, 21), dtype=bool)
    trav[:, 10] = False
    trav[15, 10] = True  # the only gap
    s, g = (5, 0), (5, 20)
    r = astar(trav, s, g)
    assert r.found
    # No corner cutting: the gap is entered and left orthogonally, (15, 9) -> (15, 11), and
    # (5, 0) -> (15, 9) is 9 diagonal steps plus one straight: 2 * (9*sqrt2 + 1) + 2.
    assert r.length_cells == pytest.approx(18 * math.sqrt(2) + 4, abs=1e-9)
    _check_path(trav, r, s, g, any_angle=False)
    for f in ANY_ANGLE:
        r = f(trav, s, g)
        assert r.found
        _check_path(trav, r, s, g, any_angle=True)
        # Any path crosses the wall's column inside the gap cell, whose corners are (15, 10)
        # and (15, 11) as seen from the two centres: a lower bound.  (5,0) -> (15,9) ->
        # (15,11) -> (5,20) is one valid any-angle path: an upper bound.
        lower = 2 * math.hypot(15 - 5.5, 10 - 0.5) + 1
        assert lower <= r.length_cells <= 2 * math.hypot(10, 9) + 2 + 1e-9
        assert r.los_checks > 0


def test_no_corner_cutting() -> None:
    trav = np.ones((2, 2), dtype=bool)
    trav[0, 1] = trav[1, 0] = False
    assert not line_of_sight(trav, (0, 0), (1, 1))
    for f in ALL:
        r = f(trav, (0, 0), (1, 1))
        assert not r.found and r.cells.shape == (0, 2)
    # A longer line that passes exactly through a blocked corner is not a line of sight.
    trav = np.ones((5, 5), dtype=bool)
    trav[1, 2] = False  # touches the (0,0)-(4,4) diagonal at the corner (r=2, c=2)
    assert not line_of_sight(trav, (0, 0), (4, 4))
    assert not line_of_sight(trav, (4, 4), (0, 0))
    assert line_of_sight(trav, (0, 0), (4, 0)) and line_of_sight(trav, (4, 0), (4, 4))
    assert line_of_sight(trav, (0, 0), (4, 2))  # passes beside it
    for f in ANY_ANGLE:
        r = f(trav, (0, 0), (4, 4))
        assert r.found and r.length_cells > math.dist((0, 0), (4, 4)) + 1e-6
        _check_path(trav, r, (0, 0), (4, 4), any_angle=True)


def test_unreachable_and_blocked_endpoints() -> None:
    trav = np.ones((20, 20), dtype=bool)
    trav[5:15, 5] = trav[5:15, 14] = trav[5, 5:15] = trav[14, 5:15] = False  # a closed ring
    for f in ALL:
        r = f(trav, (1, 1), (10, 10))
        assert not r.found and r.cells.shape == (0, 2)
        assert r.expanded == 20 * 20 - 10 * 10  # all of the outside, then it gave up
        r = f(trav, (10, 10), (1, 1))
        assert not r.found and r.expanded <= 64  # only the inside
        r = f(trav, (5, 5), (1, 1))
        assert not r.found and r.expanded == 0
        r = f(trav, (1, 1), (14, 9))
        assert not r.found and r.expanded == 0
    with pytest.raises(ValueError, match="outside"):
        astar(trav, (0, 0), (20, 3))


def test_astar_matches_dijkstra_and_any_angle_bounds() -> None:
    rng = np.random.default_rng(42)
    lazy_excess = []
    n_found = 0
    for _ in range(150):
        rows, cols = (int(v) for v in rng.integers(6, 30, 2))
        trav = rng.random((rows, cols)) > rng.uniform(0.05, 0.4)
        free = np.argwhere(trav)
        if len(free) < 2:
            continue
        s, g = (tuple(int(v) for v in p) for p in free[rng.choice(len(free), 2, replace=False)])
        ref = _dijkstra(trav, s, g)
        a = astar(trav, s, g)
        assert a.found == math.isfinite(ref)
        # The planner's shortcut: reachable exactly when both lie in one 4-connected component.
        grid = Grid((0.0, 0.0), 1.0, ~trav, np.zeros_like(trav), np.zeros(trav.shape, "f4"), 0.0)
        labels = grid.components
        assert a.found == (labels[s] == labels[g] != 0)
        if not a.found:
            for f in ANY_ANGLE:
                assert not f(trav, s, g).found
            continue
        n_found += 1
        assert a.length_cells == pytest.approx(ref, abs=1e-9)
        _check_path(trav, a, s, g, any_angle=False)
        t = theta_star(trav, s, g)
        lz = lazy_theta_star(trav, s, g)
        for r in (t, lz):
            assert r.found
            _check_path(trav, r, s, g, any_angle=True)
            assert r.length_cells >= math.dist(s, g) - 1e-9
        # Basic Theta*'s g never exceeds the grid distance, so it is never longer than A*.
        assert t.length_cells <= a.length_cells + 1e-9
        lazy_excess.append(lz.length_cells / a.length_cells)
    assert n_found > 80
    # Lazy Theta* has no such guarantee: a vertex expanded before its grid-optimal predecessor
    # and then repaired from its closed neighbours can come out slightly longer (rare, a few %).
    assert max(lazy_excess) <= 1.06
    assert np.mean(np.array(lazy_excess) <= 1 + 1e-9) > 0.95


def test_line_of_sight_jumps_agree_with_cell_walk() -> None:
    # Sparse obstacles: long open stretches where the clearance jumps are taken.
    rng = np.random.default_rng(9)
    trav = rng.random((300, 300)) > 0.002
    trav[100:200, 150] = False
    clear = _clearance(trav)
    # Clearance is the Chebyshev distance to the nearest non-traversable or outside cell.
    bad = np.argwhere(~trav)
    for r, c in rng.integers(0, 300, (50, 2)):
        d_bad = np.abs(bad - (r, c)).max(axis=1).min() if trav[r, c] else 0
        d_edge = min(r + 1, c + 1, 300 - r, 300 - c) if trav[r, c] else 0
        assert clear[r, c] == min(d_bad, d_edge, 255)
    free = np.argwhere(trav)
    pairs = free[rng.integers(0, len(free), (600, 2))]
    n_clear = 0
    for a, b in pairs:
        fast = _los(trav, clear, a[0], a[1], b[0], b[1])
        assert fast == line_of_sight(trav, a, b)
        n_clear += fast
    assert 20 < n_clear < 580


def test_drop_collinear() -> None:
    cells = np.array([[0, 0], [0, 1], [0, 2], [1, 3], [2, 4], [3, 4]])
    assert drop_collinear(cells).tolist() == [[0, 0], [0, 2], [2, 4], [3, 4]]
    assert drop_collinear(cells[:2]).tolist() == [[0, 0], [0, 1]]
    # A U-turn is kept (opposite directions are not "collinear and onward").
    u = np.array([[0, 0], [0, 2], [0, 1]])
    assert drop_collinear(u).tolist() == u.tolist()


# --------------------------------------------------------------------------------------------
# Planner
# --------------------------------------------------------------------------------------------

CS = 10.0
SQUARE = shapely.box(400, 400, 600, 600)


def _square_planner(algorithm: str, margin: float = 30.0) -> RoutePlanner:
    grid = build_grid([SQUARE], (0, 0, 1000, 1000), CS, margin)
    return RoutePlanner(grid, algorithm)


def _sample_cells(grid, path: np.ndarray, step_m: float = 0.25) -> list[np.ndarray]:
    """Cells hit by dense samples along each segment of path, one array per segment."""
    out = []
    for a, b in itertools.pairwise(path):
        n = max(2, int(np.linalg.norm(b - a) / step_m) + 1)
        pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
        out.append(grid.cell_of(pts))
    return out


@pytest.mark.parametrize("algorithm", tuple(SEARCHES))
def test_route_around_square_stays_clear(algorithm: str) -> None:
    planner = _square_planner(algorithm)
    grid = planner.grid
    start, goal = np.array([100.0, 480.0]), np.array([900.0, 530.0])
    res = planner.plan(start, goal)
    assert res.status is PlanStatus.OK and res.ok, res.message
    path = res.path_xy
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    assert len(path) >= 3
    for rc in _sample_cells(grid, path):
        assert grid.traversable[rc[:, 0], rc[:, 1]].all()
    assert grid.segments_clear(path[:-1], path[1:], mask=~grid.traversable).all()
    # Corner points are cell centres.
    inner = path[1:-1]
    assert np.allclose(grid.centre_of(grid.cell_of(inner)), inner)
    assert res.length_m == pytest.approx(path_length(path))
    # Longer than the straight line, shorter than going around the margin-inflated box badly.
    assert 800.0 < res.length_m < 800.0 + 2 * 250.0
    assert res.expanded > 0 and (res.los_checks > 0) == (algorithm != "astar")
    # Clearance from the real polygon: at least the margin, everywhere along the route.
    pts = np.concatenate(
        [a + np.linspace(0, 1, 200)[:, None] * (b - a) for a, b in itertools.pairwise(path)]
    )
    assert shapely.distance(shapely.points(pts), SQUARE).min() >= 30.0


def test_direct_route_when_visible() -> None:
    planner = _square_planner("lazy-theta")
    res = planner.plan((100.0, 100.0), (900.0, 200.0))
    assert res.status is PlanStatus.OK
    assert res.path_xy.tolist() == [[100.0, 100.0], [900.0, 200.0]]
    assert res.expanded == 0 and res.length_m == pytest.approx(math.hypot(800, 100))


@pytest.mark.parametrize("algorithm", tuple(SEARCHES))
def test_danger_band_start_and_goal_escape(algorithm: str) -> None:
    planner = _square_planner(algorithm)
    grid = planner.grid
    start = np.array([385.0, 500.0])  # 15 m west of the NFZ: in the danger band
    goal = np.array([615.0, 450.0])  # 15 m east of it
    assert grid.danger[tuple(grid.cell_of(start)[0])] and grid.danger[tuple(grid.cell_of(goal)[0])]
    res = planner.plan(start, goal)
    assert res.status is PlanStatus.OK, res.message
    path = res.path_xy
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    # The escape segments cross the band but no blocked cell; everything else is traversable.
    assert grid.segments_clear(path[:-1], path[1:]).all()
    assert grid.traversable[tuple(grid.cell_of(path[1])[0])]
    assert grid.traversable[tuple(grid.cell_of(path[-2])[0])]
    inner = _sample_cells(grid, path[1:-1])
    for rc in inner:
        assert grid.traversable[rc[:, 0], rc[:, 1]].all()
    # The escape goes to a nearby cell (the band is 30 m wide), not somewhere far away.
    assert np.linalg.norm(path[1] - start) <= 30.0 + CS
    assert np.linalg.norm(path[-2] - goal) <= 30.0 + CS


def test_statuses() -> None:
    ring = shapely.Polygon(
        [(200, 200), (800, 200), (800, 800), (200, 800)],
        [[(300, 300), (700, 300), (700, 700), (300, 700)]],
    )
    grid = build_grid([ring, shapely.box(850, 50, 950, 150)], (0, 0, 1000, 1000), CS, 20.0)
    planner = RoutePlanner(grid, "astar")
    cases = {
        PlanStatus.START_BLOCKED: ((250.0, 500.0), (50.0, 50.0)),
        PlanStatus.GOAL_BLOCKED: ((50.0, 50.0), (900.0, 100.0)),
        PlanStatus.OUTSIDE_GRID: ((50.0, 50.0), (1000.0, 50.0)),
        PlanStatus.UNREACHABLE: ((50.0, 50.0), (500.0, 500.0)),
    }
    for status, (s, g) in cases.items():
        res = planner.plan(s, g)
        assert res.status is status, (status, res.message)
        assert res.path_xy.shape == (0, 2) and res.length_m == 0.0 and res.message
    assert "outside" in planner.plan((-1.0, 50.0), (50.0, 50.0)).message
    res = planner.plan((50.0, 50.0), (500.0, 500.0))
    assert "not reachable" in res.message
    assert res.expanded == 0  # decided by the component labels, without flooding the grid
    assert planner.plan((500.0, 450.0), (450.0, 550.0)).status is PlanStatus.OK  # inside the ring
    # A start in a danger pocket that no straight segment can leave is unreachable, not a crash.
    pocket = build_grid([ring], (0, 0, 1000, 1000), CS, 300.0)
    res = RoutePlanner(pocket, "lazy-theta").plan((500.0, 500.0), (50.0, 50.0))
    assert res.status is PlanStatus.UNREACHABLE and "too close" in res.message
    with pytest.raises(ValueError, match="'astar', 'theta', 'lazy-theta'"):
        RoutePlanner(grid, "dijkstra")
    with pytest.raises(ValueError, match="finite"):
        planner.plan((np.nan, 0.0), (50.0, 50.0))


def test_plan_through() -> None:
    planner = _square_planner("theta")
    pts = np.array([[100.0, 500.0], [900.0, 500.0], [900.0, 900.0], [100.0, 520.0]])
    res = planner.plan_through(pts)
    assert res.status is PlanStatus.OK, res.message
    legs = [planner.plan(a, b) for a, b in itertools.pairwise(pts)]
    assert res.length_m == pytest.approx(sum(leg.length_m for leg in legs))
    assert len(res.path_xy) == sum(len(leg.path_xy) for leg in legs) - (len(legs) - 1)
    for p in pts:
        assert (np.all(res.path_xy == p, axis=1)).any()
    assert res.expanded == sum(leg.expanded for leg in legs)
    bad = np.array([[100.0, 500.0], [900.0, 500.0], [500.0, 500.0], [100.0, 100.0]])
    res = planner.plan_through(bad)
    assert res.status is PlanStatus.GOAL_BLOCKED and res.message.startswith("leg 1 ")
    assert res.path_xy.shape == (0, 2)
    with pytest.raises(ValueError):
        planner.plan_through(np.array([[1.0, 2.0]]))


def test_workspace_reuse_gives_the_same_answers_and_is_left_reset() -> None:
    from aatc.planning.search import SearchWorkspace, clearance_map

    rng = np.random.default_rng(21)
    for _ in range(10):
        trav = rng.random((40, 50)) > rng.uniform(0.1, 0.45)
        ws = SearchWorkspace(trav.shape)
        clear = clearance_map(trav)
        free = np.argwhere(trav)
        for _ in range(6):
            a, b = free[rng.integers(len(free))], free[rng.integers(len(free))]
            for search in ALL:
                fresh = search(trav, a, b)
                reused = search(trav, a, b, clear, ws)
                assert fresh.found == reused.found and fresh.expanded == reused.expanded
                assert np.array_equal(fresh.cells, reused.cells)
        # Found or not, a search undoes every cell it touched.
        assert np.isinf(ws.g).all() and (ws.parent == -1).all() and not ws.closed.any()
    with pytest.raises(ValueError, match="workspace"):
        astar(np.ones((3, 3), bool), (0, 0), (2, 2), workspace=SearchWorkspace((3, 4)))
