"""Grid: NFZ rasterisation, danger band, distance field, segment checks (aatc.planning.grid)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from scipy import ndimage

from aatc.constants import CELL_SIZE_M
from aatc.planning import Grid, GridError, build_grid
from aatc.planning.grid import _edt

CS = 10.0


def _square_grid(margin: float = 30.0) -> Grid:
    # Square NFZ 100..200 m on a 300 m grid: its edges lie on grid lines, so the blocked cells
    # are exactly cols/rows 10..19.
    return build_grid([shapely.box(100, 100, 200, 200)], (0, 0, 300, 300), CS, margin)


def test_shape_origin_and_cell_conversions() -> None:
    g = build_grid([], (-50.0, 20.0, 245.0, 120.0), CS, 0.0)
    assert g.shape == (10, 30)  # 295 m -> 30 cells, 100 m -> exactly 10
    assert g.origin_xy_m == (-50.0, 20.0)
    xy = np.array([[-50.0, 20.0], [-40.01, 29.99], [-40.0, 30.0], [244.9, 119.9]])
    assert g.cell_of(xy).tolist() == [[0, 0], [0, 0], [1, 1], [9, 29]]
    assert g.contains(xy).all()
    assert not g.contains(np.array([[-50.1, 25.0], [100.0, 120.0], [250.0, 50.0]])).any()
    rc = np.array([[0, 0], [9, 29], [3, 7]])
    assert np.allclose(g.centre_of(rc), [[-45.0, 25.0], [245.0, 115.0], [25.0, 55.0]])
    assert (g.cell_of(g.centre_of(rc)) == rc).all()
    assert not g.blocked.any() and not g.danger.any()
    assert g.traversable.all()
    assert np.isinf(g.distance_to_nfz(np.array([[0.0, 50.0]]))).all()


def test_square_inside_outside_and_danger_band() -> None:
    g = _square_grid(margin=30.0)
    expected = np.zeros(g.shape, dtype=bool)
    expected[10:20, 10:20] = True
    assert (g.blocked == expected).all()
    # Danger: free cells whose centre is within 30 m + one cell diagonal (44.1 m)
    # of a blocked cell centre.
    rows, cols = np.indices(g.shape)
    dr = np.maximum(np.maximum(10 - rows, rows - 19), 0)
    dc = np.maximum(np.maximum(10 - cols, cols - 19), 0)
    within = np.hypot(dr, dc) * CS <= 30.0 + CS * np.sqrt(2)
    assert (g.danger == (within & ~expected)).all()
    # Spot checks of the band's width: 4 cells straight out (40 m) but not 5 (50 m);
    # (3, 3) cells diagonally (42.4 m) but not (4, 3) (50 m) nor (4, 4).
    assert g.danger[15, 6] and g.danger[15, 23] and not g.danger[15, 5]
    assert g.danger[7, 7] and not g.danger[6, 6]
    assert not g.danger[6, 7] and not g.danger[23, 24]
    assert (g.traversable == (~g.blocked & ~g.danger)).all()


def test_unaligned_edges_block_the_cells_they_cross() -> None:
    # Edges at x = 107 and 193 cross cols 10 and 19, whose centres (105, 195) are outside.
    g = build_grid([shapely.box(107, 107, 193, 193)], (0, 0, 300, 300), CS, 0.0)
    expected = np.zeros(g.shape, dtype=bool)
    expected[10:20, 10:20] = True
    assert (g.blocked == expected).all()
    # A thin sliver that contains no cell centre is still blocked where its edges pass.
    g = build_grid([shapely.box(0, 151, 300, 152)], (0, 0, 300, 300), CS, 0.0)
    assert g.blocked[15].all() and g.blocked.sum() == 30


def test_polygon_with_hole_and_overlapping_polygons() -> None:
    outer = [(50, 50), (250, 50), (250, 250), (50, 250)]
    hole = [(100, 100), (200, 100), (200, 200), (100, 200)]
    g = build_grid([shapely.Polygon(outer, [hole])], (0, 0, 300, 300), CS, 0.0)
    assert g.blocked[5:10, 5:25].all() and g.blocked[20:25, 5:25].all()
    assert g.blocked[10:20, 5:10].all() and g.blocked[10:20, 20:25].all()
    assert not g.blocked[10:20, 10:20].any()  # the hole is not NFZ
    assert not g.blocked[:5].any() and not g.blocked[:, 25:].any()
    # Two overlapping NFZs: the overlap stays blocked (union, not even-odd across polygons).
    a = shapely.box(50, 50, 150, 150)
    b = shapely.box(100, 100, 200, 200)
    g = build_grid([a, b], (0, 0, 300, 300), CS, 0.0)
    assert g.blocked[12, 12] and g.blocked[7, 7] and g.blocked[17, 17]
    expected = np.zeros(g.shape, dtype=bool)
    expected[5:15, 5:15] = True
    expected[10:20, 10:20] = True
    assert (g.blocked == expected).all()
    # A MultiPolygon and a polygon reaching far outside the grid are accepted.
    multi = shapely.MultiPolygon([shapely.box(0, 0, 20, 20), shapely.box(-5000, 280, 5000, 900)])
    g = build_grid([multi], (0, 0, 300, 300), CS, 0.0)
    assert g.blocked[:2, :2].all() and g.blocked[28:].all() and g.blocked.sum() == 4 + 60


def _random_polygons(rng: np.random.Generator, n: int, side: float) -> list[shapely.Polygon]:
    polys = []
    for _ in range(n):
        cx, cy = rng.uniform(0.15 * side, 0.85 * side, 2)
        k = int(rng.integers(5, 12))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.03, 0.12) * side * rng.uniform(0.4, 1.0, k)
        polys.append(shapely.Polygon(np.c_[cx + rad * np.cos(ang), cy + rad * np.sin(ang)]))
    return polys


def test_raster_matches_shapely_cell_by_cell() -> None:
    rng = np.random.default_rng(7)
    polys = _random_polygons(rng, 6, 1000.0)
    g = build_grid(polys, (0, 0, 1000, 1000), CS, 0.0)
    union = shapely.union_all(polys)
    rows, cols = np.indices(g.shape)
    x0 = cols.ravel() * CS
    y0 = rows.ravel() * CS
    # Open cells: the cell's interior meets an NFZ exactly when the NFZ covers its centre or
    # an edge passes through it, which is the definition of blocked.
    cells = shapely.box(x0 + 1e-6, y0 + 1e-6, x0 + CS - 1e-6, y0 + CS - 1e-6)
    expected = shapely.intersects(cells, union).reshape(g.shape)
    assert (g.blocked == expected).all()


def test_distance_field_vs_shapely() -> None:
    rng = np.random.default_rng(3)
    polys = _random_polygons(rng, 5, 1000.0)
    g = build_grid(polys, (0, 0, 1000, 1000), CS, 25.0)
    union = shapely.union_all(polys)
    rows, cols = np.indices(g.shape)
    centres = g.centre_of(np.c_[rows.ravel(), cols.ravel()])
    true = shapely.distance(shapely.points(centres), union).reshape(g.shape)
    assert (g.distance_m[g.blocked] == 0).all()
    free = ~g.blocked
    # Centre-to-blocked-centre distance is within half a cell diagonal of the true distance.
    assert np.abs(g.distance_m[free] - true[free]).max() <= CS * math.sqrt(0.5) + 1e-3
    assert g.distance_m.dtype == np.float32
    assert (g.danger == (free & (g.distance_m <= 25.0 + CS * math.sqrt(2)))).all()
    # The margin holds for the true distance of every traversable cell centre.
    assert true[g.traversable].min() > 25.0


def test_distance_to_nfz_random_points() -> None:
    rng = np.random.default_rng(11)
    polys = _random_polygons(rng, 5, 1000.0)
    g = build_grid(polys, (0, 0, 1000, 1000), CS, 30.0)
    union = shapely.union_all(polys)
    pts = rng.uniform(0, 1000, (3000, 2))
    d = g.distance_to_nfz(pts)
    true = shapely.distance(shapely.points(pts), union)
    assert d.shape == (3000,)
    assert np.abs(d - true).max() <= CS  # about one cell
    # Exactly the field at cell centres; clamped to the edge outside the grid.
    rc = np.array([[3, 4], [50, 60], [99, 99]])
    assert np.allclose(g.distance_to_nfz(g.centre_of(rc)), g.distance_m[rc[:, 0], rc[:, 1]])
    out = g.distance_to_nfz(np.array([[-500.0, 5.0], [5.0, 5.0]]))
    assert out[0] == pytest.approx(out[1])


def test_distance_to_nfz_batch_matches_numpy_bilinear() -> None:
    # Speed is measured by `aatc plan-bench` (docs/benchmarks.md), not asserted here.
    g = _square_grid()
    pts = np.random.default_rng(0).uniform(-10, 310, (100_000, 2))
    d = g.distance_to_nfz(pts)
    rows, cols = g.shape
    v = np.clip(pts[:, 1] / CS - 0.5, 0, rows - 1)
    u = np.clip(pts[:, 0] / CS - 0.5, 0, cols - 1)
    r0, c0 = np.floor(v).astype(int), np.floor(u).astype(int)
    r1, c1 = np.minimum(r0 + 1, rows - 1), np.minimum(c0 + 1, cols - 1)
    fv, fu = v - r0, u - c0
    f = g.distance_m.astype(np.float64)
    ref = (f[r0, c0] * (1 - fu) + f[r0, c1] * fu) * (1 - fv) + (
        f[r1, c0] * (1 - fu) + f[r1, c1] * fu
    ) * fv
    assert d.shape == (100_000,) and np.allclose(d, ref, rtol=1e-6, atol=1e-4)
    assert np.isnan(g.distance_to_nfz([np.nan, 5.0])[0])


def test_distance_field_matches_scipy_edt() -> None:
    rng = np.random.default_rng(5)
    for shape, p in (((1, 1), 1.0), ((7, 9), 0.1), ((60, 50), 0.02), ((200, 300), 0.001)):
        blocked = rng.random(shape) < p
        blocked.flat[0] = True
        ref = ndimage.distance_transform_edt(~blocked, sampling=CS)
        assert np.abs(_edt(blocked, CS) - ref).max() <= 1e-5 * max(1.0, ref.max())


def test_segments_clear() -> None:
    g = _square_grid(margin=30.0)
    a = np.array([[50.0, 150.0], [50.0, 50.0], [50.0, 95.0], [95.0, 50.0], [5.0, 5.0]])
    b = np.array([[250.0, 150.0], [250.0, 50.0], [250.0, 95.0], [95.0, 250.0], [295.0, 295.0]])
    # Through the square; below it; skimming just below (row 9 is free); beside it; diagonal
    # through it.
    assert g.segments_clear(a, b).tolist() == [False, True, True, True, False]
    # With the danger band as the mask the skimming segment is no longer clear.
    bad = ~g.traversable
    assert g.segments_clear(a, b, mask=bad).tolist() == [False, True, False, False, False]
    # Broadcasting one start to many ends; leaving the grid is never clear.
    ends = np.array([[60.0, 60.0], [350.0, 50.0], [50.0, -1.0]])
    assert g.segments_clear(np.array([50.0, 50.0]), ends).tolist() == [True, False, False]
    assert g.segments_clear([50.0, 50.0], [np.nan, 50.0]).tolist() == [False]
    assert g.segments_clear([50.0, 50.0], [50.0, 50.0]).tolist() == [True]


def test_segments_clear_exact_corner_crossings() -> None:
    blocked = np.zeros((4, 4), dtype=bool)
    blocked[1, 2] = True  # touches the corner (2, 2) of cells (1,1), (1,2), (2,1), (2,2)
    g = Grid((0.0, 0.0), 1.0, blocked, np.zeros_like(blocked), np.zeros((4, 4), np.float32), 0.0)
    # The diagonal through corner (x=2, y=2) touches cell (1,2) at a point: not clear.
    assert not g.segments_clear([1.5, 1.5], [2.5, 2.5])[0]
    assert not g.segments_clear([3.5, 3.5], [0.5, 0.5])[0]
    # The same diagonal shifted by one row misses it.
    assert g.segments_clear([1.5, 2.5], [2.5, 3.5])[0]
    assert g.segments_clear([0.5, 3.5], [3.5, 2.5])[0]
    # Ending exactly on the blocked cell's boundary touches it.
    assert not g.segments_clear([0.5, 1.5], [2.0, 1.5])[0]
    assert g.segments_clear([0.5, 1.5], [1.999, 1.5])[0]
    # Starting on a corner of it, or running along one of its edges, touches it too.
    assert not g.segments_clear([3.0, 2.0], [3.5, 3.5])[0]
    assert not g.segments_clear([0.5, 2.0], [3.5, 2.0])[0]
    assert not g.segments_clear([3.0, 0.5], [3.0, 3.5])[0]
    assert g.segments_clear([0.5, 2.0 + 1e-9], [3.5, 2.0 + 1e-9])[0]
    # The grid's own outer edge is inside the grid.
    assert g.segments_clear([0.0, 0.0], [0.0, 3.5])[0]
    assert g.segments_clear([0.0, 0.0], [1.5, 0.0])[0]


def test_segments_clear_matches_dense_sampling() -> None:
    rng = np.random.default_rng(5)
    polys = _random_polygons(rng, 6, 1000.0)
    g = build_grid(polys, (0, 0, 1000, 1000), CS, 0.0)
    a = rng.uniform(1, 999, (400, 2))
    b = a + rng.normal(0, 150, (400, 2))
    b = np.clip(b, 1, 999)
    clear = g.segments_clear(a, b)
    t = np.linspace(0, 1, 4001)
    for i in range(len(a)):
        pts = a[i] + t[:, None] * (b[i] - a[i])
        rc = g.cell_of(pts)
        hit = g.blocked[rc[:, 0], rc[:, 1]].any()
        if hit:
            assert not clear[i]
        elif not clear[i]:
            # Only a touch the sampling missed: the segment comes within a hair of a blocked cell.
            rr, cc = np.nonzero(g.blocked)
            boxes = shapely.box(cc * CS, rr * CS, (cc + 1) * CS, (rr + 1) * CS)
            line = shapely.LineString([a[i], b[i]])
            assert shapely.distance(boxes, line).min() < 0.01


def test_grid_errors() -> None:
    with pytest.raises(GridError, match="exceed"):
        build_grid([], (0, 0, 45_000, 1000))
    with pytest.raises(GridError, match="positive"):
        build_grid([], (0, 0, 1000, 1000), 0.0)
    with pytest.raises(GridError, match="cells"):
        build_grid([], (0, 0, 40_000, 40_000), 5.0)
    with pytest.raises(GridError, match="empty"):
        build_grid([], (0, 0, 0, 1000))
    with pytest.raises(GridError):
        build_grid([shapely.Point(0, 0)], (0, 0, 100, 100))
    assert issubclass(GridError, ValueError)
    # The reference 40 km area at the reference cell size fits, with the padding allowance.
    assert CELL_SIZE_M == 10.0


def _blobs(rng: np.random.Generator, n: int, side_m: float) -> list[shapely.Polygon]:
    return [
        shapely.Point(rng.uniform(0.1, 0.9) * side_m, rng.uniform(0.1, 0.9) * side_m).buffer(
            rng.uniform(60.0, 400.0), quad_segs=3
        )
        for _ in range(n)
    ]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_zones_added_to_a_grid_give_the_grid_built_with_them(seed: int) -> None:
    """A live zone updates the grid round itself only: the same blocked cells, danger band
    and (within the exact window) distances as a grid built over every zone at once."""
    from aatc.planning.grid import EXACT_DISTANCE_CELLS, add_zones

    rng = np.random.default_rng(seed)
    side = 6000.0  # 600 x 600 cells: wider than the exact window, so a window is used
    base, live = _blobs(rng, 4, side), _blobs(rng, 2, side)
    bands = [(None, None)] * 4 + [(0.0, 120.0), (None, None)]
    whole = build_grid(base + live, (0, 0, side, side), CS, 30.0, bands_m=bands)
    grown = add_zones(
        build_grid(base, (0, 0, side, side), CS, 30.0, bands_m=bands[:4]), live, bands[4:]
    )
    assert np.array_equal(grown.blocked, whole.blocked)
    assert np.array_equal(grown.danger, whole.danger)
    assert grown.nfz_bands_m == whole.nfz_bands_m and len(grown.nfz_polygons) == 6
    near = whole.distance_m <= EXACT_DISTANCE_CELLS * CS
    assert np.allclose(grown.distance_m[near], whole.distance_m[near])
    assert (grown.distance_m[~near] > EXACT_DISTANCE_CELLS * CS).all()
    # Onto a grid with no zone at all, and a zone that changes nothing on the raster.
    empty = build_grid([], (0, 0, side, side), CS, 30.0)
    one = add_zones(empty, live[:1])
    assert np.array_equal(one.blocked, build_grid(live[:1], (0, 0, side, side), CS, 30.0).blocked)
    outside = add_zones(whole, [shapely.box(-900, -900, -500, -500)])
    assert np.array_equal(outside.blocked, whole.blocked) and len(outside.nfz_polygons) == 7


@pytest.mark.parametrize("algorithm", ["exact", "lazy-theta"])
def test_a_planner_over_the_grown_grid_plans_as_a_new_one(algorithm: str) -> None:
    from aatc.planning import RoutePlanner
    from aatc.planning.grid import add_zones

    rng = np.random.default_rng(7)
    side = 6000.0
    base, live = _blobs(rng, 4, side), _blobs(rng, 2, side)
    before = RoutePlanner(build_grid(base, (0, 0, side, side), CS, 30.0), algorithm)
    grown = add_zones(before.grid, live)
    after = before.with_grid(grown)
    fresh = RoutePlanner(build_grid(base + live, (0, 0, side, side), CS, 30.0), algorithm)
    if algorithm != "exact":  # the any-angle searches' clearance, updated round the zones
        assert np.array_equal(after._clearance, fresh._clearance)
    for _ in range(5):
        a, b = rng.uniform(200, side - 200, 2), rng.uniform(200, side - 200, 2)
        ra, rf = after.plan(a, b), fresh.plan(a, b)
        assert ra.status == rf.status
        if len(rf.path_xy):
            assert np.allclose(ra.path_xy, rf.path_xy)
