"""Benchmarks: ``aatc bench grid`` and ``aatc bench plan`` (formerly ``grid-bench`` and
``plan-bench``) of the global layer, and ``aatc bench viz`` (``viz-bench``) of the
visualiser.  (``bench suite`` is in ``fly``, ``bench global|region`` in ``navigation``,
``bench load`` in ``loadtest``.)

* ``grid-bench``: every problem of a Moving AI scenario file through one grid search, checked
  against the file's optimal lengths (``aatc.planning.movingai``); exit code 1 if a problem
  is unsolved or (for A*) any length differs from the optimum.
* ``plan-bench``: the 2017 planner study redone (``aatc.planning.study``): every planner over
  the London scenarios of the suite on a 40 km x 40 km grid at 10 m, plus the issue's targets
  measured side by side on the hard 34-zone case; a table, optionally JSON and a PNG plot.

They only parse arguments, call the planning core and print; bad input raises
``UserError`` (one clear line, exit code 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from aatc.commands.common import checkout_path
from aatc.commands.errors import UserError
from aatc.progress import Progress

__all__ = ["add_grid", "add_plan", "add_viz_bench"]


def add_grid(gb: argparse.ArgumentParser) -> None:
    gb.add_argument("--map", required=True, help="Moving AI .map file")
    gb.add_argument("--scen", required=True, help="Moving AI .scen file for that map")
    gb.add_argument(
        "--algorithm", choices=("astar", "theta", "lazy-theta"), default="astar", help="search"
    )
    gb.add_argument("--json", action="store_true", help="print the result as JSON")
    gb.set_defaults(func=_cmd_grid_bench)


def add_plan(pb: argparse.ArgumentParser) -> None:
    pb.add_argument(
        "scenarios",
        nargs="*",
        metavar="SCENARIO",
        help="scenario files (default: every scenarios/*.json with a no-fly zone, from a "
        "checkout of the repository)",
    )
    pb.add_argument("--runs", type=int, default=3, help="repetitions per timing (median)")
    pb.add_argument(
        "--area-km", type=float, default=40.0, help="side of the square planning area (km)"
    )
    pb.add_argument("--json", action="store_true", help="print the result as JSON")
    pb.add_argument("--plot", metavar="PNG", help="write a plot of time and length per planner")
    pb.add_argument("--no-tcod", action="store_true", help="skip the libtcod comparison")
    pb.add_argument(
        "--no-targets", action="store_true", help="only the study, not the target measurements"
    )
    pb.set_defaults(func=_cmd_plan_bench)


def add_viz_bench(p: argparse.ArgumentParser) -> None:
    p.description = (
        "How fast the visualiser loads and plays a large log: a synthetic log of N drones "
        "over T ticks, served by aatc viz's server and timed in headless Chromium."
    )
    p.add_argument("--drones", type=int, default=1000, help="drones in the log (default 1000)")
    p.add_argument("--ticks", type=int, default=1000, help="ticks in the log (default 1000)")
    p.add_argument("--runs", type=int, default=5, help="page loads to time (default 5)")
    p.set_defaults(func=_cmd_viz_bench)


def _cmd_viz_bench(args: argparse.Namespace) -> int:
    from aatc.viz.bench import run_bench

    for name in ("drones", "ticks", "runs"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name} must be at least 1, got {getattr(args, name)}")
    run_bench(args.drones, args.ticks, args.runs, out=sys.stdout)
    return 0


# --------------------------------------------------------------------------------------------


def _cmd_grid_bench(args: argparse.Namespace) -> int:
    from aatc.planning.movingai import read_map, read_scen, run_problems

    trav = read_map(args.map)
    problems = read_scen(args.scen)
    with Progress("grid-bench", len(problems), unit="problems") as bar:
        out = run_problems(trav, problems, args.algorithm, progress=bar)
    out["map"] = str(args.map)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"{Path(args.map).name} ({trav.shape[1]} x {trav.shape[0]}), {args.algorithm}: "
            f"{out['solved']}/{out['problems']} solved, {out['matched']} at the optimal length; "
            f"max error {out['max_abs_error']:.3g} ({out['max_rel_error']:.3g} relative); "
            f"mean ratio to optimal {out['mean_ratio']:.6f} (max {out['max_ratio']:.6f}); "
            f"{out['expanded']} nodes expanded in {out['seconds']:.2f} s"
        )
    if out["solved"] < out["problems"]:
        return 1
    if args.algorithm == "astar" and out["matched"] < out["problems"]:
        return 1
    return 0


def _default_scenarios() -> list[Path]:
    return sorted(
        checkout_path(None, "scenarios", "SCENARIO", "the SCENARIO files to plan over").glob(
            "*.json"
        )
    )


def _cmd_plan_bench(args: argparse.Namespace) -> int:
    from aatc.planning import study
    from aatc.scenario.io import load_scenarios

    if args.runs < 1:
        raise UserError(f"--runs must be >= 1, got {args.runs}")
    if not 1.0 <= args.area_km <= 40.0:
        raise UserError(
            f"--area-km must be between 1 and 40 (the largest area), got {args.area_km}"
        )
    side = 1000.0 * args.area_km
    paths = [Path(p) for p in args.scenarios] or _default_scenarios()
    if not paths:
        raise UserError("no scenario files given and none found in scenarios/")
    scenarios = []
    for path in paths:
        scenarios.extend(load_scenarios(path))
    # Scenarios without zones are straight lines for every planner: nothing to compare.
    if not args.scenarios:
        scenarios = [s for s in scenarios if s.no_fly_zones]
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UserError("--plot needs matplotlib: pip install 'aatc[bench]'") from None
    if not args.no_tcod and not args.no_targets:
        try:
            import tcod  # noqa: F401
        except ImportError:
            raise UserError(
                "the libtcod comparison needs tcod: pip install 'aatc[bench]' (or pass --no-tcod)"
            ) from None

    cases = [study.suite_case(s, side) for s in scenarios] + [study.hard_case(side)]
    result: dict = {"cases": []}
    for case in cases:
        print(f"plan-bench: {case.name} ({len(case.legs)} legs)...", file=sys.stderr, flush=True)
        result["cases"].append(study.run_case(case, runs=args.runs))
    if not args.no_targets:
        print("plan-bench: targets...", file=sys.stderr, flush=True)
        result["targets"] = study.measure_targets(runs=args.runs, tcod=not args.no_tcod)
    if args.plot:
        _plot(result["cases"], args.plot)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(_table(result))
    return 0


def _table(result: dict) -> str:
    lines = [
        "| case | algorithm | time (s, median) | length (m) | ratio to exact | ratio to exact "
        "at the band | expanded | LOS checks | failed legs |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for c in result["cases"]:
        for r in c["algorithms"]:
            ratio = "" if r["ratio_to_exact"] is None else f"{r['ratio_to_exact']:.5f}"
            band = r.get("ratio_to_exact_band")
            band_s = "" if band is None else f"{band:.5f}"
            lines.append(
                f"| {c['case']} | {r['algorithm']} | {r['seconds']:.3f} | {r['length_m']:.1f} "
                f"| {ratio} | {band_s} | {r['expanded']} | {r['los_checks']} | {r['failed']} |"
            )
    t = result.get("targets")
    if t:
        gb = t["grid_build"]
        lines += [
            "",
            f"grid build {gb['shape'][0]} x {gb['shape'][1]}, {gb['zones']} zones, "
            f"{100 * gb['blocked_fraction']:.1f} % blocked: {gb['seconds']:.2f} s; "
            f"held {gb['held_mb']:.0f} MB, peak "
            + ("n/a" if gb["peak_mb"] is None else f"{gb['peak_mb']:.0f} MB"),
            f"distance queries: {t['distance_queries']['points']} points in "
            f"{1e3 * t['distance_queries']['seconds']:.1f} ms",
        ]
        for k, v in t["astar_vs_tcod"].items():
            lines.append(
                f"corner to corner {k}: {v['seconds']:.3f} s, {v['length_cells']:.2f} cells"
            )
        for k, v in t["corner_to_corner"].items():
            lines.append(
                f"corner to corner planner {k}: {v['seconds']:.3f} s, {v['length_m']:.1f} m, "
                f"ratio {v['ratio_to_exact']:.5f}, expanded {v['expanded']}, "
                f"LOS {v['los_checks']}"
            )
        p = t["production"]
        lines.append(
            f"production ({p['algorithm']}): {p['queries']} random routes across the area, "
            f"p50 {p['p50_ms']:.2f} ms, p95 {p['p95_ms']:.2f} ms, max {p['max_ms']:.2f} ms; "
            f"graph {p['corners']} corners, {p['edges']} edges, built in {p['graph_build_s']:.3f} s"
        )
    return "\n".join(lines)


def _plot(cases: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    algs = [r["algorithm"] for r in cases[0]["algorithms"]]
    names = [c["case"] for c in cases]
    fig, (ax_t, ax_l) = plt.subplots(1, 2, figsize=(13, 0.45 * len(names) + 2.5))
    h = 0.8 / len(algs)
    for k, alg in enumerate(algs):
        y = [i + k * h for i in range(len(names))]
        secs = [next(r for r in c["algorithms"] if r["algorithm"] == alg)["seconds"] for c in cases]
        ratio = [
            next(r for r in c["algorithms"] if r["algorithm"] == alg)["ratio_to_exact"] or 1.0
            for c in cases
        ]
        ax_t.barh(y, secs, height=h, label=alg)
        ax_l.barh(y, [100.0 * (r - 1.0) for r in ratio], height=h, label=alg)
    for ax in (ax_t, ax_l):
        ax.set_yticks([i + 0.4 - h / 2 for i in range(len(names))])
        ax.set_yticklabels(names, fontsize=8)
        ax.invert_yaxis()
    ax_t.set_xscale("log")
    ax_t.set_xlabel("wall time over all legs, s (median; log scale)")
    ax_l.set_xlabel("total length over exact, % longer")
    ax_l.set_yticklabels([])
    ax_t.legend(fontsize=8)
    fig.suptitle("Global planners on a 40 km x 40 km grid at 10 m (aatc plan-bench)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
