"""Global navigation: patches, matrices, the store, resumable precompute, the long-range planner.

Small patches (geohash precision 5, points every 500 m) keep it fast; the defaults
(precision 4, 1 km) are measured over the London region in docs/benchmarks.md.
"""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pygeohash
import pytest
import shapely

from aatc.geo.frame import LocalFrame
from aatc.planning.exact import ExactPlanner
from aatc.planning.longrange import LongRangePlanner, PatchCache
from aatc.planning.nfzset import NfzError, nfz_hash, parse_nfz, synthetic_nfz
from aatc.planning.patches import (
    PatchId,
    PatchParams,
    cells_covering,
    compute_matrix,
    condensed_index,
    patch_geometry,
    patch_graph,
    sphere_distance_m,
    zones_to_local,
)
from aatc.planning.precompute import patch_zones, precompute
from aatc.planning.result import PlanStatus
from aatc.planning.store import DB_NAME, PatchStore, StoreError
from aatc.wire.messages import RouteReply, RouteRequest, WireError, pack

PARAMS = PatchParams(precision=5, spacing_m=500.0)
BBOX = (-0.20, 51.45, -0.05, 51.52)
START = (-0.19, 51.46)
GOAL = (-0.06, 51.51)
ZONES = synthetic_nfz(BBOX, zones=15, seed=3, keep_clear=[START, GOAL])


@pytest.fixture(scope="module")
def store_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("store")
    res = precompute(str(d), BBOX, ZONES, PARAMS, workers=1, progress=None)
    assert res.computed == res.total == len(cells_covering(BBOX, PARAMS))
    return d


def _region_exact(frame: LocalFrame) -> ExactPlanner:
    pids = cells_covering(BBOX, PARAMS)
    b = np.array([p.bounds(PARAMS) for p in pids])
    w, s, e, n = b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()
    xy = frame.xy(np.array([w, e, e, w]), np.array([s, s, n, n]))
    box = (xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max())
    return ExactPlanner.build(zones_to_local(frame, ZONES), PARAMS.margin_m, box)


# --- patches ------------------------------------------------------------------------------


@pytest.mark.parametrize("gh", ["gcpv", "gcpvj", "u10h", "9q8yy", "s0000", "zzzz"])
def test_geohash_round_trip_and_bounds_match_pygeohash(gh: str) -> None:
    pid = PatchId.from_geohash(gh)
    assert pid.geohash == gh
    params = PatchParams(precision=len(gh))
    w, s, e, n = pid.bounds(params)
    lat, lng = pygeohash.decode(gh)
    assert w < float(lng) < e and s < float(lat) < n
    assert pygeohash.encode(0.5 * (s + n), 0.5 * (w + e), precision=len(gh)) == gh
    assert PatchId.containing(0.5 * (w + e), 0.5 * (s + n), params) == pid


def test_edge_points_are_shared_with_every_neighbour_and_spaced() -> None:
    pid = PatchId.containing(*START, PARAMS)
    geo = patch_geometry(pid, PARAMS)
    mine = {tuple(k) for k in geo.keys.tolist()}
    for (di, dj), expect in {(1, 0): "side", (0, 1): "side", (1, 1): 1, (-1, -1): 1}.items():
        other = pid.neighbour(di, dj, PARAMS)
        theirs = {tuple(k) for k in patch_geometry(other, PARAMS).keys.tolist()}
        common = mine & theirs
        if expect == "side":
            assert len(common) >= 3
        else:
            assert len(common) == expect  # a corner
    # Every point lists the neighbours it is shared with, and those hold it too.
    for k, offs in enumerate(geo.shared):
        for di, dj in offs:
            q = pid.neighbour(di, dj, PARAMS)
            assert tuple(geo.keys[k]) in {tuple(x) for x in patch_geometry(q, PARAMS).keys.tolist()}
    # Spacing: consecutive points are at most the spacing apart.
    p = np.vstack([geo.points, geo.points[:1]])
    step = sphere_distance_m(p[:-1, 0], p[:-1, 1], p[1:, 0], p[1:, 1])
    assert step.max() <= PARAMS.spacing_m + 1e-6
    assert step.min() > 0.5 * PARAMS.spacing_m


def test_small_patch_matrix_equals_direct_planning() -> None:
    pids = cells_covering(BBOX, PARAMS)
    per = patch_zones(pids, PARAMS, ZONES)
    # A patch with zones in it whose edge points are mostly usable.
    graphs = {p: patch_graph(p, PARAMS, per[p]) for p in pids if len(per[p]) >= 2}
    pid = max(graphs, key=lambda p: (graphs[p].usable.sum(), len(per[p])))
    pg = graphs[pid]
    m = compute_matrix(pid, PARAMS, per[pid])
    direct = ExactPlanner(pg.graph)
    n = m.n
    checked = 0
    blocked = 0
    for a, b in zip(*np.triu_indices(n, 1), strict=True):
        cost = float(m.costs[condensed_index(n, a, b)])
        if not (pg.usable[a] and pg.usable[b]):
            assert math.isinf(cost)
            blocked += 1
            continue
        res = direct.plan(pg.points_xy[a], pg.points_xy[b])
        if res.ok:
            assert cost == pytest.approx(res.length_m, rel=1e-5, abs=1e-3)
            checked += 1
        else:
            assert math.isinf(cost)
    assert checked >= 100
    # Some routes bend round a zone (longer than the straight line).
    iu = np.triu_indices(n, 1)
    straight = np.hypot(*(pg.points_xy[iu[0]] - pg.points_xy[iu[1]]).T)
    finite = np.isfinite(m.costs)
    assert (m.costs[finite] > straight[finite] * (1 + 1e-4)).sum() >= 5
    # Far from the zones, a matrix entry is the straight line.
    free = shapely.union_all(zones_to_local(pg.frame, per[pid])).buffer(PARAMS.margin_m)
    for a, b in [(0, n // 2), (1, n // 3)]:
        seg = shapely.LineString([pg.points_xy[a], pg.points_xy[b]])
        if not seg.intersects(free) and pg.usable[a] and pg.usable[b]:
            straight = float(np.hypot(*(pg.points_xy[a] - pg.points_xy[b])))
            assert float(m.costs[condensed_index(n, a, b)]) == pytest.approx(straight, rel=1e-6)


# --- store --------------------------------------------------------------------------------


def test_store_round_trip_integrity_one_writer_and_params(store_dir: Path, tmp_path: Path) -> None:
    with PatchStore.open_reader(store_dir) as st:
        gh = st.geohashes()[0]
        rec = st.get(gh)
        assert rec is not None and rec.geohash == gh
        assert len(rec.costs) == len(rec.points) * (len(rec.points) - 1) // 2
        assert st.params == PARAMS
        assert len(st.nfz()) == len(ZONES)
        assert st.get("zzzzz") is None
    # A second writer is refused while one is open; other parameters are refused.
    d = tmp_path / "s"
    w = PatchStore.open_writer(d, PARAMS)
    try:
        with pytest.raises(StoreError, match="another writer"):
            PatchStore.open_writer(d, PARAMS)
    finally:
        w.close()
    with pytest.raises(StoreError, match="built with"):
        PatchStore.open_writer(d, PatchParams(precision=4))
    with pytest.raises(StoreError, match="no patch store here"):
        PatchStore.open_reader(tmp_path / "nothing")


def _corrupt(store: Path, gh: str) -> None:
    with sqlite3.connect(store / DB_NAME) as conn:
        (blob,) = conn.execute("SELECT costs FROM patches WHERE geohash = ?", (gh,)).fetchone()
        b = bytearray(blob)
        b[len(b) // 2] ^= 0xFF
        conn.execute("UPDATE patches SET costs = ? WHERE geohash = ?", (bytes(b), gh))


# --- precompute: resume, skip, rebuild -----------------------------------------------------


def test_precompute_resumes_after_interruption_and_skips_what_is_stored(tmp_path: Path) -> None:
    d = tmp_path / "store"
    total = len(cells_covering(BBOX, PARAMS))

    def stop_after_3(_gh: str, stored: int) -> None:
        if stored == 3:
            raise KeyboardInterrupt

    first = precompute(str(d), BBOX, ZONES, PARAMS, progress=None, on_stored=stop_after_3)
    assert first.interrupted and first.computed == 3
    with PatchStore.open_reader(d) as st:
        assert len(st.geohashes()) == 3  # finished patches survived the interrupt
    second = precompute(str(d), BBOX, ZONES, PARAMS, progress=None)
    assert not second.interrupted
    assert (second.skipped, second.computed) == (3, total - 3)
    third = precompute(str(d), BBOX, ZONES, PARAMS, workers=2, progress=None)
    assert (third.skipped, third.computed) == (total, 0)
    # A damaged patch fails its check on read and is rebuilt by the next precompute.
    with PatchStore.open_reader(d) as st:
        gh = st.geohashes()[1]
    _corrupt(d, gh)
    with PatchStore.open_reader(d) as st, pytest.raises(StoreError, match=f"{gh} fails"):
        st.get(gh)
    fourth = precompute(str(d), BBOX, ZONES, PARAMS, progress=None)
    assert (fourth.rebuilt_damaged, fourth.computed) == (1, 1)
    # Moving one zone recomputes only the patches it matters to.
    moved = [*ZONES[:-1], shapely.affinity.translate(ZONES[-1], 0.001, 0.0)]
    per_old = patch_zones(cells_covering(BBOX, PARAMS), PARAMS, ZONES)
    affected = sum(1 for z in per_old.values() if any(q.equals(ZONES[-1]) for q in z))
    fifth = precompute(str(d), BBOX, moved, PARAMS, progress=None)
    assert 1 <= fifth.computed <= affected + 1
    assert fifth.skipped == total - fifth.computed


def test_precompute_in_parallel_matches_serial(tmp_path: Path, store_dir: Path) -> None:
    d = tmp_path / "par"
    res = precompute(str(d), BBOX, ZONES, PARAMS, workers=2, progress=None)
    assert res.computed == res.total
    with PatchStore.open_reader(d) as a, PatchStore.open_reader(store_dir) as b:
        assert a.content_hashes() == b.content_hashes()
        for gh in a.geohashes():
            assert np.array_equal(a.get(gh).costs, b.get(gh).costs)


# --- long-range planner ------------------------------------------------------------------------


def test_route_across_patches_matches_the_exact_path(store_dir: Path) -> None:
    with PatchStore.open_reader(store_dir) as st:
        lr = LongRangePlanner(st, direct_max_m=0.0)
        res = lr.route(START, GOAL)
        assert res.ok, res.message
        assert res.method == "patches"
        assert len(res.patches) >= 3
        frame = LocalFrame.around(*START)
        exact = _region_exact(frame).plan(frame.xy(*START), frame.xy(*GOAL))
        assert exact.ok
        xy = frame.xy(res.route[:, 0], res.route[:, 1])
        length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
        assert length == pytest.approx(res.length_m, rel=1e-9)
        assert exact.length_m * (1 - 1e-3) <= length <= 1.02 * exact.length_m
        assert res.length_m <= res.graph_length_m * (1 + 1e-6)  # straightening never lengthens
        # The route keeps the margin from every zone (to the planners' float tolerance).
        zones = shapely.union_all(zones_to_local(frame, ZONES))
        assert shapely.LineString(xy).distance(zones) >= PARAMS.margin_m * (1 - 2e-3)
        assert np.allclose(res.route[0], START) and np.allclose(res.route[-1], GOAL)
        # Warm: the same answer with nothing loaded from the store.
        again = lr.route(START, GOAL)
        assert again.loaded == 0 and again.cache_hits > 0
        assert again.length_m == pytest.approx(res.length_m, rel=1e-12)


def test_lru_cache_evicts_and_the_route_stays_the_same(store_dir: Path) -> None:
    with PatchStore.open_reader(store_dir) as st:
        cache = PatchCache(st, st.params, capacity=2)
        ghs = st.geohashes()[:3]
        for gh in ghs:
            assert cache.get(PatchId.from_geohash(gh)) is not None
        assert len(cache) == 2 and cache.evictions == 1
        assert ghs[0] not in cache and ghs[2] in cache
        cache.get(PatchId.from_geohash(ghs[1]))  # a hit refreshes it
        cache.get(PatchId.from_geohash(ghs[0]))  # reload: evicts ghs[2], the least recent
        assert ghs[2] not in cache and ghs[1] in cache and cache.evictions == 2
        big = LongRangePlanner(st, cache_patches=256, direct_max_m=0.0).route(START, GOAL)
        small_planner = LongRangePlanner(st, cache_patches=2, direct_max_m=0.0)
        small = small_planner.route(START, GOAL)
        assert small_planner.cache.evictions > 0
        assert small.length_m == pytest.approx(big.length_m, rel=1e-12)
        assert small.patches == big.patches


def test_route_statuses_and_direct_routes(store_dir: Path) -> None:
    with PatchStore.open_reader(store_dir) as st:
        lr = LongRangePlanner(st)
        lr.warm_up()
        assert len(lr.cache) == 0 and lr.cache.misses == 0  # warmed up, cache cold again
        inside = ZONES[0].representative_point()
        r = lr.route((inside.x, inside.y), GOAL, mode="patches")
        assert r.status is PlanStatus.START_BLOCKED and "inside a no-fly zone" in r.message
        r = lr.route((10.0, 40.0), GOAL)
        assert r.status is PlanStatus.OUTSIDE_GRID and "not in the store" in r.message
        near = (START[0] + 0.01, START[1] + 0.005)
        d = lr.route(START, near)
        p = lr.route(START, near, mode="patches")
        assert d.ok and d.method == "direct" and p.ok and p.method == "patches"
        assert d.length_m <= p.length_m * (1 + 1e-3)
        r = lr.route(START, GOAL, mode="direct")
        assert r.ok and r.method == "direct"
        with pytest.raises(ValueError, match="mode"):
            lr.route(START, GOAL, mode="fast")


# --- NFZ file and wire ---------------------------------------------------------------------------


def test_nfz_parse_errors_name_the_feature_and_hash_ignores_order() -> None:
    good = {"type": "Feature", "geometry": json_poly(), "properties": {}}
    with pytest.raises(NfzError, match=r"features\[1\]\.geometry: must be a Polygon"):
        parse_nfz({"type": "FeatureCollection", "features": [good, {"geometry": None}]}, "f.json")
    bad = {
        "type": "Feature",
        "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [500, 0], [0, 1], [0, 0]]]},
    }
    with pytest.raises(NfzError, match=r"lng -180\.\.180"):
        parse_nfz([bad], "f.json")
    z = parse_nfz([good, good], "f.json")
    assert nfz_hash(z) == nfz_hash(list(reversed(z)))
    assert nfz_hash(z) != nfz_hash(z[:1])


def json_poly() -> dict:
    return {"type": "Polygon", "coordinates": [[[0, 0], [0.01, 0], [0.01, 0.01], [0, 0]]]}


def test_route_messages_round_trip_and_name_bad_fields() -> None:
    req = RouteRequest(np.array([[0.0, 51.0, 10.0], [1.0, 52.0, 20.0]]), "patches", "d1")
    back = RouteRequest.decode(req.encode())
    assert back.mode == "patches" and back.uid == "d1"
    assert np.array_equal(back.waypoints, req.waypoints)
    rep = RouteReply(
        "ok", "1 leg(s)", req.waypoints, 1234.5, ("gcpv", "gcpy"), "patches", "p1", 12.0
    )
    again = RouteReply.decode(rep.encode())
    assert again.patches == rep.patches and again.length_m == rep.length_m
    with pytest.raises(WireError, match=r"route\.mode: must be one of"):
        RouteRequest.decode(pack({"v": 2, "wps": [[0, 0, 0], [1, 1, 1]], "mode": "x"}))
    with pytest.raises(WireError, match=r"route: missing field\(s\) wps"):
        RouteRequest.decode(pack({"v": 2}))
    with pytest.raises(WireError, match=r"route\.wps: must be an array of 2\.\."):
        RouteRequest.decode(pack({"v": 2, "wps": [[0, 0, 0]]}))
    with pytest.raises(WireError, match=r"route_reply\.patches\[0\]"):
        RouteReply.decode(
            pack({"v": 2, "st": "ok", "route": [], "len": 1.0, "node": "p", "patches": [5]})
        )


def test_global_bench_measures_against_the_exact_planner(store_dir: Path) -> None:
    from aatc.planning import globalbench

    out = globalbench.run(str(store_dir), BBOX, ZONES, [(*START, *GOAL)], 1, 5_000.0, 1, 3)
    assert out["routes"][0]["ratio"] <= globalbench.TARGET_RATIO
    assert out["all_within_target"]
    assert out["store"]["patches"] == len(cells_covering(BBOX, PARAMS))
    assert "| ratio |" in globalbench.table(out)


def test_cli_bad_input_is_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from aatc.cli import main

    nfz = tmp_path / "nfz.json"
    nfz.write_text('{"type": "FeatureCollection", "features": [{"geometry": {"type": "Point"}}]}')
    args = ["precompute", "--nfz", str(nfz), "--store", str(tmp_path / "s")]
    assert main([*args, "--bbox=1,2,3"]) == 2
    assert "--bbox: expected 4" in capsys.readouterr().err
    assert main([*args, "--bbox=1,2,0,3"]) == 2
    assert "W < E" in capsys.readouterr().err
    assert main([*args, "--bbox=0,51,0.1,51.1"]) == 2
    assert "features[0].geometry: must be a Polygon" in capsys.readouterr().err
    assert main(["route", "--store", str(tmp_path / "none"), "--from=0,51", "--to=1,51"]) == 2
    assert "no patch store here" in capsys.readouterr().err


def test_without_zones_a_long_route_is_the_straight_line(tmp_path: Path) -> None:
    res = precompute(str(tmp_path / "s"), BBOX, [], PARAMS, progress=None)
    assert res.computed == res.total
    with PatchStore.open_reader(tmp_path / "s") as st:
        r = LongRangePlanner(st, direct_max_m=0.0).route(START, GOAL)
    assert r.ok and r.method == "patches" and len(r.route) == 2
    frame = LocalFrame.around(*START)
    assert r.length_m == pytest.approx(float(np.hypot(*frame.xy(*GOAL))), rel=1e-9)
    # The graph path crosses borders at edge points: a little longer than the line.
    assert r.length_m <= r.graph_length_m <= 1.02 * r.length_m
