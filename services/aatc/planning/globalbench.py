"""The global-navigation figures: long-range routes against the exact planner on a region.

``run`` opens a precomputed store, builds the exact planner (``aatc.planning.exact``) over
the whole region (the union of the patches covering the box, one local frame around its
centre: the exact planner has no area limit, unlike the grid), and for each route
measures: the exact length, the long-range route's length in the same frame and its ratio,
the long-range time with a cold cache (a new planner, nothing loaded) and warm (the same
query again), the patches crossed and loaded.  ``table`` formats it for the terminal and
``docs/benchmarks.md``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely

from aatc.geo.frame import LocalFrame
from aatc.planning.exact import ExactPlanner
from aatc.planning.longrange import LongRangePlanner
from aatc.planning.patches import cells_covering, sphere_distance_m, zones_to_local
from aatc.planning.result import polyline_length
from aatc.planning.store import PatchStore

__all__ = ["TARGET_RATIO", "region_exact", "run", "table"]

#: The issue's target: long-range routes within 2 % of the exact shortest path.
TARGET_RATIO = 1.02


def region_exact(
    store: PatchStore, bbox: tuple[float, float, float, float], zones: Sequence[shapely.Geometry]
) -> tuple[LocalFrame, ExactPlanner, tuple[float, float, float, float], float]:
    """(frame, exact planner over the patches' union, their lng/lat bounds, build seconds)."""
    params = store.params
    pids = cells_covering(bbox, params)
    b = np.array([p.bounds(params) for p in pids])
    w, s, e, n = (
        float(b[:, 0].min()),
        float(b[:, 1].min()),
        float(b[:, 2].max()),
        float(b[:, 3].max()),
    )
    frame = LocalFrame.around(0.5 * (w + e), 0.5 * (s + n))
    t = np.linspace(0.0, 1.0, 65)
    lng = np.concatenate([w + (e - w) * t, np.full(65, e), e - (e - w) * t, np.full(65, w)])
    lat = np.concatenate([np.full(65, s), s + (n - s) * t, np.full(65, n), n - (n - s) * t])
    xy = frame.xy(lng, lat)
    box = (xy[:, 0].min(), xy[:, 1].min(), xy[:, 0].max(), xy[:, 1].max())
    t0 = time.perf_counter()
    planner = ExactPlanner.build(
        zones_to_local(frame, list(zones)), params.margin_m, box, params.arc_segments
    )
    return frame, planner, (w, s, e, n), time.perf_counter() - t0


def _random_pairs(
    planner: ExactPlanner,
    frame: LocalFrame,
    ll_box: tuple[float, float, float, float],
    count: int,
    min_m: float,
    seed: int,
) -> list[tuple[float, float, float, float]]:
    rng = np.random.default_rng(seed)
    w, s, e, n = ll_box
    out: list[tuple[float, float, float, float]] = []
    for _ in range(200 * max(count, 1)):
        if len(out) >= count:
            break
        p = rng.uniform([w, s, w, s], [e, n, e, n])
        if sphere_distance_m(p[0], p[1], p[2], p[3]) < min_m:
            continue
        a = frame.xy(p[0], p[1])
        b = frame.xy(p[2], p[3])
        if planner.graph.in_free(a) and planner.graph.in_free(b):
            out.append(tuple(float(x) for x in p))  # type: ignore[arg-type]
    return out


def run(
    store_dir: str,
    bbox: tuple[float, float, float, float],
    zones: Sequence[shapely.Geometry],
    pairs: Sequence[Sequence[float]],
    random_routes: int,
    min_m: float,
    runs: int,
    seed: int,
) -> dict[str, Any]:
    store = PatchStore.open_reader(store_dir)
    frame, exact, ll_box, build_s = region_exact(store, bbox, zones)
    routes = [tuple(p) for p in pairs] + _random_pairs(
        exact, frame, ll_box, random_routes, min_m, seed
    )
    rows = []
    for a_lng, a_lat, b_lng, b_lat in routes:
        a = frame.xy(a_lng, a_lat)
        b = frame.xy(b_lng, b_lat)
        t0 = time.perf_counter()
        ex = exact.plan(a, b)
        ex_s = time.perf_counter() - t0
        cold, warm = [], []
        res = None
        for _ in range(runs):
            planner = LongRangePlanner(store)
            t0 = time.perf_counter()
            res = planner.route((a_lng, a_lat), (b_lng, b_lat))
            cold.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            res = planner.route((a_lng, a_lat), (b_lng, b_lat))
            warm.append(time.perf_counter() - t0)
        assert res is not None
        row: dict[str, Any] = {
            "from": [a_lng, a_lat],
            "to": [b_lng, b_lat],
            "straight_km": float(sphere_distance_m(a_lng, a_lat, b_lng, b_lat)) / 1000.0,
            "exact_status": str(ex.status),
            "exact_m": ex.length_m,
            "exact_s": ex_s,
            "status": str(res.status),
            "message": res.message,
            "patches": list(res.patches),
            "loaded_cold": planner.cache.misses,
            "cold_s": statistics.median(cold),
            "warm_s": statistics.median(warm),
        }
        if res.ok:
            xy = frame.xy(res.route[:, 0], res.route[:, 1])
            row["length_m"] = polyline_length(xy)
            row["graph_length_m"] = res.graph_length_m
            row["ratio"] = row["length_m"] / ex.length_m if ex.ok else None
        # Agreement: within the target where a route exists, the same refusal where none does.
        row["agrees"] = (
            bool(ex.ok and res.ok and row["ratio"] <= TARGET_RATIO)
            if ex.ok
            else (not res.ok and str(res.status) == str(ex.status))
        )
        rows.append(row)
    stats = store.stats()
    params = store.params
    n_patches = len(cells_covering(bbox, params))
    w, s, e, n = ll_box
    area_km2 = float(
        sphere_distance_m(w, 0.5 * (s + n), e, 0.5 * (s + n)) * sphere_distance_m(w, s, w, n) / 1e6
    )
    ratios = [r["ratio"] for r in rows if r.get("ratio") is not None]
    return {
        "params": params.as_dict(),
        "region_lnglat": list(ll_box),
        "region_km2": area_km2,
        "patches": n_patches,
        "zones": len(zones),
        "exact_build_s": build_s,
        "exact_corners": exact.graph.n_corners,
        "routes": rows,
        "store": stats,
        "matrix_mb_per_100km_square": stats["matrix_bytes"] / area_km2 * 1e4 / 1e6
        if area_km2
        else 0.0,
        "max_ratio": max(ratios) if ratios else None,
        "all_within_target": bool(ratios) and all(r["agrees"] for r in rows),
    }


def table(out: dict[str, Any]) -> str:
    lines = [
        f"region {out['region_lnglat']} ({out['region_km2']:.0f} km2, {out['patches']} patches, "
        f"{out['zones']} zones, params {out['params']}); exact planner over the whole region "
        f"built in {out['exact_build_s']:.2f} s ({out['exact_corners']} corners)",
        "",
        "| from | to | straight (km) | exact (km) | long-range (km) | ratio | patches crossed "
        "| loaded cold | cold (ms) | warm (ms) |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in out["routes"]:
        ratio = f"{r['ratio']:.5f}" if r.get("ratio") is not None else r["status"]
        lines.append(
            f"| {r['from'][0]:.3f},{r['from'][1]:.3f} | {r['to'][0]:.3f},{r['to'][1]:.3f} "
            f"| {r['straight_km']:.1f} | {r['exact_m'] / 1000:.3f} "
            f"| {r.get('length_m', 0.0) / 1000:.3f} | {ratio} | {len(r['patches'])} "
            f"| {r['loaded_cold']} | {1e3 * r['cold_s']:.0f} | {1e3 * r['warm_s']:.0f} |"
        )
    st = out["store"]
    lines += [
        "",
        f"max ratio {out['max_ratio']}; store: {st['patches']} patches, matrices "
        f"{st['matrix_bytes'] / 1e6:.2f} MB, file {st['file_bytes'] / 1e6:.2f} MB; "
        f"matrices scaled to 100 km x 100 km: {out['matrix_mb_per_100km_square']:.2f} MB",
    ]
    return "\n".join(lines)
