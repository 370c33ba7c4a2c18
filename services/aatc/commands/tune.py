"""``aatc tune``: tune the APF constants with the 2017 genetic algorithm.

Thin: parses the options, draws a progress bar per generation on stderr
(``aatc.progress``) and prints a line per generation; the run is ``aatc.tune.runner``, the algorithm
``aatc.tune.ga``.  ``docs/tuning.md`` documents the options and outputs.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from aatc.commands.errors import UserError, map_errors
from aatc.progress import Progress

__all__ = ["add_tune"]


def add_tune(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Tune attraction, repulsion, return gain and influence distance with the "
        "2017 genetic algorithm (docs/tuning.md). Writes checkpoint.json after every "
        "generation, and best_constants.json, history.json and history.png, to --out."
    )
    p.add_argument(
        "--train",
        nargs="+",
        required=True,
        metavar="GLOB",
        help="training scenario files or glob patterns (quote them to let aatc expand them)",
    )
    p.add_argument(
        "--validate",
        nargs="+",
        required=True,
        metavar="GLOB",
        help="validation scenarios: the best entity of each generation is scored on them",
    )
    p.add_argument("--population", type=int, default=240, help="entities per generation")
    p.add_argument(
        "--generations",
        type=int,
        default=10,
        help="generations to evaluate, the initial grid population being the first "
        "(with --resume: the total to reach)",
    )
    p.add_argument("--elites", type=int, default=10, help="best entities kept unchanged")
    p.add_argument(
        "--mutation", type=float, default=0.05, help="mutation sd as a fraction of the value"
    )
    p.add_argument(
        "--workers", type=int, default=None, help="worker processes (default: every usable core)"
    )
    p.add_argument("--seed", type=int, default=2017, help="seed of the random generator")
    p.add_argument(
        "--constants",
        metavar="FILE",
        help="APF constants JSON for everything not tuned (default: built-in); one set, or a "
        "default set plus sets per drone class",
    )
    p.add_argument(
        "--drone-class",
        metavar="NAME",
        help="tune the set of this drone class (the scenarios' droneClass): only its drones "
        "fly the entities and are costed; the output is a constants file with that class",
    )
    p.add_argument("--out", default="out/tune", help="output directory (default out/tune)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run whose checkpoint.json is in --out (same settings)",
    )
    p.set_defaults(func=_cmd_tune)


def _cmd_tune(args: argparse.Namespace) -> int:
    from aatc.commands.common import load_constants
    from aatc.reactive.constants import drone_class_problem
    from aatc.tune.evaluate import default_workers
    from aatc.tune.runner import TuneSettings, load_suite, run_tuning

    workers = args.workers if args.workers is not None else default_workers()
    base = load_constants(args.constants)
    if args.drone_class is not None and (why := drone_class_problem(args.drone_class)):
        raise UserError(f"--drone-class: {why}")
    tuned = f"class {args.drone_class!r}" if args.drone_class else "the default set"
    settings = TuneSettings(args.population, args.elites, args.mutation, args.seed)

    def progress_for(g: int) -> Progress:
        # On a terminal one redrawn line; in a log a line every tenth of the way.
        return Progress(
            f"generation {g}/{args.generations}", unit="entities", log_lines=True, eta=True
        )

    def report(entry: dict[str, Any], wall_s: float) -> None:
        n = entry["evaluated"]
        per = f", {wall_s / n:.2f} s/entity" if n else ""
        print(
            f"generation {entry['generation']}/{args.generations}: "
            f"best {entry['best_cost']:,.0f}, mean {entry['mean_cost']:,.0f}, validation of best "
            f"{entry['validation_cost']:,.0f} ({n} evaluated in {wall_s:.1f} s{per})",
            flush=True,
        )
        for err in entry["failed"]:
            print(
                f"aatc tune: warning: a run raised (counted as not reached): {err}", file=sys.stderr
            )

    with map_errors():
        train = load_suite(args.train, "--train")
        validate = load_suite(args.validate, "--validate")
        print(
            f"aatc tune: {len(train.scenarios)} training and {len(validate.scenarios)} "
            f"validation scenario(s); population {settings.population}, elites "
            f"{settings.elites}, mutation {settings.mutation}, seed {settings.seed}, "
            f"{workers} worker(s); tuning {tuned}",
            flush=True,
        )
        result = run_tuning(
            train,
            validate,
            settings,
            args.generations,
            args.out,
            base=base,
            workers=workers,
            resume=args.resume,
            progress_for=progress_for,
            report=report,
            drone_class=args.drone_class,
        )

    def change(new: float, old: float) -> str:
        return f"{100.0 * (new - old) / old:+.2f}%" if old else "n/a"

    b = result.baseline
    print(
        f"best: train cost {result.best_cost:,.0f} ({change(result.best_cost, b['train_cost'])}"
        f" vs untuned {b['train_cost']:,.0f}), validation cost {result.best_validation_cost:,.0f}"
        f" ({change(result.best_validation_cost, b['validation_cost'])} vs untuned "
        f"{b['validation_cost']:,.0f})"
    )
    print(
        f"outputs in {result.out_dir}: best_constants.json, history.json, history.png, "
        "checkpoint.json"
    )
    return 0
