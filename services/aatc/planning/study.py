"""The 2017 planner study, redone: every planner over the London scenarios on a 40 km grid.

Pure apart from the clock: scenarios come in as ``Scenario`` objects (``aatc plan-bench``
loads the files) and results go out as plain dicts.  Two kinds of case:

* **suite cases**: one per London scenario of the suite, its NFZs on a 40 km x 40 km grid at
  the reference 10 m cells, centred on the scenario's reference point; the legs are every
  drone's consecutive waypoints;
* **the hard case**: 34 polygon zones covering about 15 % of the 40 km area (generated from a
  fixed seed, so every run sees the same map), one leg corner to corner: the case the issue's
  earlier measurements (numba A* 2.2 s, Lazy Theta* 8.8 s, Theta* 27 s, libtcod 2.1 s) used.

Also here: the side-by-side target measurements (grid build, A* against libtcod's C A* in
the same run, memory, batch distance queries, production route latency).  ``tcod`` is an
optional, benchmark-only dependency (the ``bench`` extra).
"""

from __future__ import annotations

import gc
import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from aatc.planning.exact import ExactPlanner
from aatc.planning.grid import Grid, build_grid
from aatc.planning.planner import RoutePlanner
from aatc.planning.result import PlanStatus
from aatc.planning.search import astar
from aatc.scenario.local import LocalScenario
from aatc.scenario.model import PLANNER_ALGORITHMS, Scenario

__all__ = [
    "AREA_SIDE_M",
    "Case",
    "hard_case",
    "measure_targets",
    "run_case",
    "suite_case",
    "synthetic_zones",
    "tcod_astar",
]

AREA_SIDE_M = 40_000.0
CELL_M = 10.0
MARGIN_M = 30.0


@dataclass(frozen=True, eq=False)
class Case:
    name: str
    polygons: tuple[shapely.Geometry, ...]
    #: (L, 2, 2) metres: start and goal of every leg.
    legs: np.ndarray
    bounds_xy_m: tuple[float, float, float, float]
    margin_m: float = MARGIN_M


def synthetic_zones(
    n: int = 34, side_m: float = AREA_SIDE_M, fraction: float = 0.2, seed: int = 2017
) -> list[shapely.Polygon]:
    """n random star-shaped zones over [0, side]^2; ``fraction`` is the summed area asked
    (overlaps make the union smaller: about 15 % at the defaults)."""
    rng = np.random.default_rng(seed)
    mean_area = fraction * side_m * side_m / n
    polys = []
    for _ in range(n):
        k = int(rng.integers(7, 15))
        ang = np.sort(rng.uniform(0.0, 2.0 * math.pi, k))
        rad = rng.uniform(0.6, 1.0, k)
        scale = math.sqrt(mean_area / (math.pi * 0.65)) * rng.uniform(0.6, 1.4)
        centre = rng.uniform(0.1 * side_m, 0.9 * side_m, 2)
        xy = centre + scale * rad[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        polys.append(shapely.Polygon(xy))
    return polys


def hard_case(side_m: float = AREA_SIDE_M) -> Case:
    """34 zones over side_m x side_m (about 15 % blocked), one leg corner to corner."""
    legs = np.array([[[205.0, 205.0], [side_m - 205.0, side_m - 205.0]]]) * (side_m / AREA_SIDE_M)
    zones = tuple(synthetic_zones(side_m=side_m))
    return Case("hard: 34 zones, corner to corner", zones, legs, (0.0, 0.0, side_m, side_m))


def suite_case(scenario: Scenario, side_m: float = AREA_SIDE_M) -> Case:
    """A scenario's NFZs and drone legs on a side x side area centred on its reference point."""
    local = LocalScenario.build(scenario)
    legs = [
        np.stack([w[i, :2], w[i + 1, :2]])
        for w in local.drone_waypoints_m
        for i in range(len(w) - 1)
    ]
    h = side_m / 2.0
    return Case(
        scenario.name,
        tuple(local.nfz_polygons),
        np.array(legs).reshape(-1, 2, 2),
        (-h, -h, h, h),
        scenario.settings.nfz_margin_m,
    )


def _median_time(fn: Callable[[], object], runs: int) -> tuple[float, list[float], object]:
    times = []
    out = None
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times, out


def run_case(
    case: Case,
    algorithms: Sequence[str] = PLANNER_ALGORITHMS,
    runs: int = 3,
    cell_m: float = CELL_M,
) -> dict:
    """Every algorithm over every leg of the case: median wall time of ``runs`` passes over all
    legs (planner set-up excluded and reported apart), total length, ratio to exact, nodes
    expanded, line-of-sight checks, failed legs."""
    build_s, _, grid = _median_time(
        lambda: build_grid(list(case.polygons), case.bounds_xy_m, cell_m, case.margin_m), 1
    )
    assert isinstance(grid, Grid)
    rows = []
    for alg in algorithms:
        t = time.perf_counter()
        planner = RoutePlanner(grid, alg)
        setup_s = time.perf_counter() - t
        planner.plan(case.legs[0, 0], case.legs[0, 1])  # warm: compile, caches (components)

        def all_legs(p: RoutePlanner = planner) -> list:
            return [p.plan(a, b) for a, b in case.legs]

        med, times, results = _median_time(all_legs, runs)
        assert isinstance(results, list)
        ok = [r for r in results if r.status is PlanStatus.OK]
        rows.append(
            {
                "algorithm": alg,
                "seconds": med,
                "runs_s": times,
                "setup_s": setup_s,
                "legs": len(results),
                "failed": len(results) - len(ok),
                "length_m": float(sum(r.length_m for r in ok)),
                "per_leg_length_m": [r.length_m if r.ok else None for r in results],
                "expanded": int(sum(r.expanded for r in results)),
                "los_checks": int(sum(r.los_checks for r in results)),
            }
        )
    exact = next((r for r in rows if r["algorithm"] == "exact"), None)
    for r in rows:
        r["ratio_to_exact"] = None
        if exact is not None and exact["length_m"] > 0:
            # Compare leg by leg where both succeeded, so a failed leg cannot flatter a ratio.
            both = [
                (a, b)
                for a, b in zip(r["per_leg_length_m"], exact["per_leg_length_m"], strict=True)
                if a is not None and b is not None
            ]
            if both:
                r["ratio_to_exact"] = sum(a for a, _ in both) / sum(b for _, b in both)
    # A second reference: exact at the grid's danger-band threshold (margin + a cell diagonal),
    # i.e. the clearance grid routes are held to.  Against it the ratio shows the search's own
    # loss; against exact at the margin, what a user of the route gets.
    band = ExactPlanner.build(
        list(case.polygons), case.margin_m + math.sqrt(2.0) * cell_m, grid.extent_xy_m
    )
    band_len = [band.plan(a, b) for a, b in case.legs]
    for r in rows:
        both = [
            (a, b.length_m)
            for a, b in zip(r["per_leg_length_m"], band_len, strict=True)
            if a is not None and b.ok
        ]
        r["ratio_to_exact_band"] = (
            sum(a for a, _ in both) / sum(b for _, b in both)
            if both and r["algorithm"] != "exact"
            else None
        )
    blocked = float(grid.blocked.mean())
    return {
        "case": case.name,
        "zones": len(case.polygons),
        "legs": len(case.legs),
        "grid_shape": list(grid.shape),
        "blocked_fraction": blocked,
        "grid_build_s": build_s,
        "algorithms": rows,
    }


def tcod_astar(
    trav: np.ndarray, start_rc: tuple[int, int], goal_rc: tuple[int, int], corner_cutting: bool
) -> tuple[float, float]:
    """libtcod's A* (tcod.path.Pathfinder) on the same grid: (seconds, length in cells).

    ``corner_cutting=False`` builds the same graph as ours (a diagonal edge only where both
    orthogonal neighbours are free, through per-direction edge conditions); True is libtcod's
    plain ``SimpleGraph``, which allows cutting corners.  Costs are integers (1000 / 1414), as
    libtcod needs; the graph set-up is outside the timing, the search inside.
    """
    import tcod.path  # benchmark-only dependency (the "bench" extra)

    cost = trav.astype(np.int8)
    if corner_cutting:
        graph = tcod.path.SimpleGraph(cost=cost, cardinal=1000, diagonal=1414)
    else:
        graph = tcod.path.CustomGraph(trav.shape)
        graph.add_edges(edge_map=[[0, 1000, 0], [1000, 0, 1000], [0, 1000, 0]], cost=cost)
        rows, cols = trav.shape
        for dr in (-1, 1):
            for dc in (-1, 1):
                cond = np.zeros_like(cost)
                r0, r1 = max(0, -dr), rows - max(0, dr)
                c0, c1 = max(0, -dc), cols - max(0, dc)
                # condition[r, c]: both (r + dr, c) and (r, c + dc) are free.
                cond[r0:r1, c0:c1] = trav[r0 + dr : r1 + dr, c0:c1] & trav[r0:r1, c0 + dc : c1 + dc]
                graph.add_edge((dr, dc), 1414, cost=cost, condition=cond)
        graph.set_heuristic(cardinal=1000, diagonal=1414)
    t = time.perf_counter()
    pf = tcod.path.Pathfinder(graph)
    pf.add_root(tuple(start_rc))
    path = pf.path_to(tuple(goal_rc))
    seconds = time.perf_counter() - t
    d = np.abs(np.diff(path.astype(np.int64), axis=0))
    length = float(np.where(d.sum(axis=1) == 2, math.sqrt(2.0), 1.0).sum()) if len(d) else 0.0
    return seconds, length


def _status_kb(field: str) -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise OSError(f"{field} not in /proc/self/status")


def _peak_build_mb(polys: list, bounds: tuple[float, float, float, float]) -> float | None:
    """Peak memory of one grid build, in MB: the rise of this process's resident set.

    Linux lets a process reset its peak-RSS mark (``clear_refs``), so the build is measured
    alone, numba's allocations included (tracemalloc does not see them).  None elsewhere.
    """
    gc.collect()
    try:
        before = _status_kb("VmRSS")
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
        grid = build_grid(polys, bounds, CELL_M, MARGIN_M)
        peak = _status_kb("VmHWM")
    except OSError:
        return None
    del grid
    return (peak - before) / 1e3


def _free_points(graph_free: shapely.Geometry, bounds, n: int, rng: np.random.Generator):
    """n random points of free space (rejection sampling)."""
    xmin, ymin, xmax, ymax = bounds
    out = []
    while len(out) < n:
        p = rng.uniform((xmin, ymin), (xmax, ymax), (4 * n, 2))
        inside = shapely.covers(graph_free, shapely.points(p))
        out.extend(p[inside])
    return np.array(out[:n])


def measure_targets(runs: int = 3, tcod: bool = True, queries: int = 200) -> dict:
    """The issue's targets, side by side in this one run, on the hard case."""
    case = hard_case()
    polys = list(case.polygons)
    out: dict = {}

    # Grid build: rasterise + danger band + distance field; memory of the result and peak.
    build_grid(polys, (0, 0, 1000, 1000), CELL_M, MARGIN_M)  # compile
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        grid = build_grid(polys, case.bounds_xy_m, CELL_M, MARGIN_M)
        times.append(time.perf_counter() - t)
    held = grid.blocked.nbytes + grid.danger.nbytes + grid.distance_m.nbytes
    out["grid_build"] = {
        "shape": list(grid.shape),
        "zones": len(polys),
        "blocked_fraction": float(grid.blocked.mean()),
        "seconds": statistics.median(times),
        "runs_s": times,
        "held_mb": held / 1e6,
        "peak_mb": _peak_build_mb(polys, case.bounds_xy_m),
    }

    # Batch distance queries.
    pts = np.random.default_rng(0).uniform(0.0, AREA_SIDE_M, (1_000_000, 2))
    grid.distance_to_nfz(pts[:10])
    med, times, _ = _median_time(lambda: grid.distance_to_nfz(pts), max(runs, 5))
    out["distance_queries"] = {"points": len(pts), "seconds": med, "runs_s": times}

    # Grid searches corner to corner; A* and libtcod interleaved so that both see the same
    # machine load.
    trav = grid.traversable
    s = tuple(int(v) for v in grid.cell_of(case.legs[0, 0])[0])
    g = tuple(int(v) for v in grid.cell_of(case.legs[0, 1])[0])
    astar(trav, s, s)
    side: dict[str, list[float]] = {"astar": [], "tcod_same_graph": [], "tcod_corner_cutting": []}
    lengths: dict[str, float] = {}
    for _ in range(runs):
        t = time.perf_counter()
        res = astar(trav, s, g)
        side["astar"].append(time.perf_counter() - t)
        lengths["astar"] = res.length_cells
        if tcod:
            sec, length = tcod_astar(trav, s, g, corner_cutting=False)
            side["tcod_same_graph"].append(sec)
            lengths["tcod_same_graph"] = length
            sec, length = tcod_astar(trav, s, g, corner_cutting=True)
            side["tcod_corner_cutting"].append(sec)
            lengths["tcod_corner_cutting"] = length
    out["astar_vs_tcod"] = {
        k: {"seconds": statistics.median(v), "runs_s": v, "length_cells": lengths[k]}
        for k, v in side.items()
        if v
    }

    # Every planner corner to corner (through RoutePlanner, as the service calls it).
    exact_p = ExactPlanner.build(polys, MARGIN_M, grid.extent_xy_m)
    a, b = case.legs[0]
    ref = exact_p.plan(a, b)
    planners = {}
    for alg in PLANNER_ALGORITHMS:
        t = time.perf_counter()
        rp = RoutePlanner(grid, alg)
        setup = time.perf_counter() - t
        rp.plan(a, a + 1.0)
        med, times, res = _median_time(lambda rp=rp: rp.plan(a, b), runs)
        planners[alg] = {
            "seconds": med,
            "runs_s": times,
            "setup_s": setup,
            "length_m": res.length_m,
            "ratio_to_exact": res.length_m / ref.length_m,
            "expanded": res.expanded,
            "los_checks": res.los_checks,
        }
    out["corner_to_corner"] = planners

    # Production route latency: random pairs of free points across the whole area.
    rng = np.random.default_rng(1)
    ends = _free_points(exact_p.graph.free, grid.extent_xy_m, 2 * queries, rng)
    lat = []
    for i in range(queries):
        t = time.perf_counter()
        exact_p.plan(ends[2 * i], ends[2 * i + 1])
        lat.append(time.perf_counter() - t)
    t = time.perf_counter()
    ExactPlanner.build(polys, MARGIN_M, grid.extent_xy_m)
    graph_build = time.perf_counter() - t
    g_ = exact_p.graph
    out["production"] = {
        "algorithm": "exact",
        "queries": queries,
        "p50_ms": 1e3 * float(np.percentile(lat, 50)),
        "p95_ms": 1e3 * float(np.percentile(lat, 95)),
        "max_ms": 1e3 * float(np.max(lat)),
        "graph_build_s": graph_build,
        "corners": g_.n_corners,
        "edges": g_.n_edges,
    }
    return out
