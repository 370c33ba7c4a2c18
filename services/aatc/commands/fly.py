"""Flying scenarios: ``aatc run``, ``aatc validate``, ``aatc serve`` (the dev node) and
``aatc bench suite`` (formerly ``bench-suite``).

``aatc run --inproc --store STORE SCENARIO`` routes every drone with the long-range planner
over a patch store (``aatc.planning.region``): a region scenario of any size
(``settings.region``).  A STORE that does not exist is built first from the scenario's
zones over the box of its waypoints (with a progress bar); an existing one must serve every
waypoint and hold every zone of each scenario, else each problem is named.  Without
``--store`` a region scenario beyond the grid planner's 40 km is refused up front, naming
the option.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

from aatc.commands.common import (
    OVER_ZENOH,
    add_service_arguments,
    environment,
    load_constants,
    load_scenarios,
    load_sourced_scenarios,
    open_service,
)
from aatc.commands.errors import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_UNROUTED,
    EXIT_UNSAFE,
    ErrorRule,
    UserError,
    map_errors,
    translate,
)

__all__ = ["add_bench_suite", "add_run", "add_serve", "add_validate"]


def add_run(run: argparse.ArgumentParser) -> None:
    run.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario JSON file(s)")
    run.add_argument("--out", default="out", help="directory for report.json and events.json")
    run.add_argument("--constants", help="APF constants JSON (default: built-in)")
    run.add_argument("--quiet", action="store_true", help="print only the summary lines")
    add_service_arguments(run, "over Zenoh against an embedded dev node")
    run.add_argument(
        "--command-deadline-s", type=float, default=None, metavar="S",
        help="over Zenoh: how long a drone waits for its command after a tick before it "
        "counts as missed (default: one tick, 1 s; a busy machine's checks may give more)",
    )  # fmt: skip
    region = run.add_argument_group(
        "region scenarios (settings.region: true; docs/global-nav.md, 'Scenarios for a region')"
    )
    region.add_argument(
        "--store", metavar="STORE",
        help="with --inproc: route every drone with the long-range planner over this patch "
        "store directory; if it holds no store yet, it is built first from the scenario's "
        "zones over the box of its waypoints plus 2 km (progress on stderr)",
    )  # fmt: skip
    region.add_argument(
        "--store-precision", type=int, default=4, metavar="N",
        help="building a store: geohash precision of its patches (default 4: about 24 km x "
        "20 km at London)",
    )  # fmt: skip
    region.add_argument(
        "--store-spacing-m", type=float, default=1000.0, metavar="M",
        help="building a store: spacing of the patches' edge points (default 1000 m)",
    )  # fmt: skip
    region.add_argument(
        "--store-workers", type=int, default=1, metavar="N",
        help="building a store: worker processes (default 1)",
    )  # fmt: skip
    run.set_defaults(func=_cmd_run)


def add_serve(serve: argparse.ArgumentParser) -> None:
    serve.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="router endpoint to listen on (repeatable; default tcp/127.0.0.1:7447: "
        "dev mode is open, so by default it stays on this machine)",
    )
    serve.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="other routers to join; with --no-router, the routers this service uses",
    )
    serve.add_argument(
        "--no-router", action="store_true", help="run the service only, as a client of --connect"
    )
    serve.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    serve.add_argument("--node-id", default="svc-1", help="this service node's name")
    serve.add_argument("--term", type=int, default=1, help="term stamped on every command")
    serve.add_argument("--scenario", help="load this scenario's environment at start")
    serve.add_argument(
        "--clock",
        choices=("realtime", "lockstep"),
        default="realtime",
        help="clock for --scenario (a bench loads its own environment, lockstep)",
    )
    serve.add_argument("--constants", help="APF constants JSON for --scenario")
    serve.set_defaults(func=_cmd_serve)


def add_validate(val: argparse.ArgumentParser) -> None:
    val.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    val.set_defaults(func=_cmd_validate)


def add_bench_suite(bench: argparse.ArgumentParser) -> None:
    bench.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    bench.add_argument("--runs", type=int, default=3, help="repetitions (median reported)")
    bench.add_argument("--constants", help="APF constants JSON")
    bench.set_defaults(func=_cmd_bench_suite)


def _cmd_run(args: argparse.Namespace) -> int:
    from aatc.bench.report import format_table, run_failed, summarise, unexpected_routing
    from aatc.progress import Progress
    from aatc.viz.report import write_outputs
    from aatc.viz.summary import viewer_command

    sourced = load_sourced_scenarios(args.scenarios)
    scenarios = [sc for _, _, sc in sourced]
    if args.store is not None and not args.inproc:
        raise UserError(
            "--store: the long-range planner flies in process only (for now): add --inproc"
        )
    if args.store is None and not args.connect:
        # Over --connect the service decides: one with planner replicas routes a region of
        # any size (docs/global-nav.md, "Scenarios for a region", over Zenoh).
        _check_fits_grid(sourced)
    constants = load_constants(args.constants)
    reports, logs = [], []
    with contextlib.ExitStack() as stack:
        if args.store is not None:
            fly = _store_flyer(args, sourced, constants, stack)
        else:
            fly = _flyer(args, constants, stack)
        progress = Progress("aatc run", len(scenarios), unit="scenarios")
        for sc in scenarios:
            progress.note(sc.name)
            result = fly(sc)
            progress.advance()
            reports.append(result.report)
            logs.append(result.log)
            if args.quiet:
                progress.print(format_table(result.report).splitlines()[-1])
            else:
                progress.print(format_table(result.report), end="\n\n")
        progress.close()
    report_path, log_path = write_outputs(args.out, reports, logs)
    s = summarise(reports)
    print(
        f"{s['scenarios']} scenario(s), {s['drones_total']} drones: {s['drones_landed']} landed, "
        f"{s['drones_dead']} dead, {s['drones_stuck']} stuck, {s['drones_unreachable']} "
        f"unreachable; losses of separation {s['losses_of_separation']}, NFZ intrusions "
        f"{s['nfz_intrusions']}; missed commands {s['missed_commands']}; "
        f"mean path efficiency {s['mean_path_efficiency']}"
    )
    print(f"report: {report_path}\nevent log: {log_path}")
    print(f"visualiser: {viewer_command(log_path)}")
    unrouted = unexpected_routing(reports)
    for line in unrouted:
        print(f"aatc: no route: {line}", file=sys.stderr)
    if run_failed(reports):
        return EXIT_UNSAFE
    return EXIT_UNROUTED if unrouted else EXIT_OK


def _check_fits_grid(sourced: list[tuple[str, str, Any]]) -> None:
    """Without --store, every region scenario must fit the grid planner: else one error
    naming each scenario that does not, and the option that flies it."""
    from aatc.service.environment import GRID_MAX_SIDE_M, Environment

    big = [
        f"{source}: {prefix}settings.region: scenario {sc.name!r} spans more than the grid "
        f"planner's {GRID_MAX_SIDE_M / 1000:g} km a side"
        for source, prefix, sc in sourced
        if sc.settings.region and not Environment.fits_grid(sc)
    ]
    if big:
        raise UserError(
            "\n".join(big) + "\nfly a region scenario this large with --inproc --store STORE "
            "(the long-range planner over a patch store; built from the scenario when STORE "
            "holds none), or with --connect to a service whose planner replicas route it"
        )


def _store_flyer(
    args: argparse.Namespace,
    sourced: list[tuple[str, str, Any]],
    constants: Any,
    stack: contextlib.ExitStack,
) -> Callable[[Any], Any]:
    """``--inproc --store STORE``: the store (built first if it holds none), every scenario
    checked against the region it serves, then one long-range planner for every flight."""
    from pathlib import Path

    from aatc.bench.inproc import fly_inproc
    from aatc.planning.longrange import LongRangePlanner
    from aatc.planning.region import LongRangeRoutePlanner, served_region_issues
    from aatc.planning.store import DB_NAME, PatchStore
    from aatc.scenario.io import ScenarioError
    from aatc.service.environment import Environment

    store_dir = Path(args.store)
    if not (store_dir / DB_NAME).is_file():
        _build_store(args, store_dir, sourced)
    elif (params := _unfinished(store_dir, sourced)) is not None:
        _build_store(args, store_dir, sourced, params)
    with map_errors(f"--store {store_dir}"):
        store = stack.enter_context(PatchStore.open_reader(store_dir))
        problems = [
            str(ScenarioError(issues, source))
            for source, prefix, sc in sourced
            if (issues := served_region_issues(sc, store, prefix))
        ]
        if problems:
            raise UserError(
                f"scenario(s) not served by the store {store_dir}:\n" + "\n".join(problems)
            )
        planner = LongRangePlanner(store)
    print(
        f"service: in process (no Zenoh); routes: the long-range planner over {store_dir} "
        f"({len(planner.store.geohashes())} patches at precision "
        f"{planner.params.precision})"
    )

    def fly(sc: Any) -> Any:
        with map_errors(f"scenario {sc.name!r}"):
            env = Environment.from_scenario(sc, grid=False)
            route_planner = LongRangeRoutePlanner(planner, env.frame)
            return fly_inproc(sc, constants=constants, env=env, planner=route_planner)

    return fly


def _unfinished(store_dir: Any, sourced: list[tuple[str, str, Any]]) -> Any:
    """The parameters of a store this command began to build for this very scenario and
    left unfinished (interrupted), so that building again resumes it; else None."""
    from aatc.planning.patches import cells_covering
    from aatc.planning.region import region_bbox
    from aatc.planning.store import PatchStore, StoreError

    if len(sourced) != 1:
        return None
    bbox = region_bbox(sourced[0][2])
    try:
        with PatchStore.open_reader(store_dir) as store:
            if [list(b) for b in store.boxes()] != [list(bbox)]:
                return None
            have = set(store.geohashes())
            params = store.params
            missing = any(p.geohash not in have for p in cells_covering(bbox, params))
            return params if missing else None
    except StoreError:
        return None  # reading it fails again, and says why, when it is opened to fly


def _build_store(
    args: argparse.Namespace,
    store_dir: Any,
    sourced: list[tuple[str, str, Any]],
    params: Any = None,
) -> None:
    """Precompute the store of the one scenario given, with a progress bar on stderr;
    ``params``: an unfinished store's own (resuming it), else those of the options."""
    import signal
    import threading

    from aatc.planning.patches import cells_covering
    from aatc.planning.region import build_region_store, region_bbox, region_params
    from aatc.planning.store import DB_NAME

    if len(sourced) != 1:
        raise UserError(
            f"--store {store_dir}: holds no patch store yet, and one is built from one "
            f"scenario's zones: give one scenario (got {len(sourced)}), or build the store "
            "with aatc precompute --nfz FILE --bbox W,S,E,N --store DIR"
        )
    if args.store_workers < 1:
        raise UserError(f"--store-workers: want a whole number >= 1, got {args.store_workers}")
    sc = sourced[0][2]
    if params is None:
        with map_errors("--store-precision/--store-spacing-m", also=_VALUE_ERRORS):
            params = region_params(sc, args.store_precision, args.store_spacing_m)
    bbox = region_bbox(sc)
    n = len(cells_covering(bbox, params))
    if n > 100_000:
        raise UserError(f"--store-precision {params.precision}: {n} patches, too many")
    doing = "resuming its build" if (store_dir / DB_NAME).is_file() else "building it"
    print(
        f"store {store_dir}: {doing} from scenario {sc.name!r} ({len(sc.no_fly_zones)} "
        f"zones) over lng {bbox[0]:.4f}..{bbox[2]:.4f}, lat {bbox[1]:.4f}..{bbox[3]:.4f}: "
        f"{n} patches at precision {params.precision}, edge points every "
        f"{params.spacing_m:g} m, margin {params.margin_m:g} m",
        flush=True,
    )
    # SIGTERM ends the build like Ctrl-C: every finished patch stays stored (a handler can
    # only be set from the main thread; elsewhere SIGTERM keeps its own meaning).
    main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, _raise_interrupt) if main_thread else None
    try:
        with map_errors(f"--store {store_dir}"):
            res = build_region_store(
                str(store_dir), sc, params, workers=args.store_workers, progress=sys.stderr
            )
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old)
    if res.interrupted:
        raise UserError(
            f"--store {store_dir}: interrupted after {res.computed} of {res.total - res.skipped} "
            "patches; every finished patch is stored: run the same command again to resume",
            EXIT_INTERRUPTED,
        )
    print(
        f"store {store_dir}: {res.computed} patches computed, {res.skipped} already stored, "
        f"in {res.seconds:.1f} s",
        flush=True,
    )


def _raise_interrupt(*_: object) -> None:
    raise KeyboardInterrupt


#: ``PatchParams`` says what is wrong with a parameter with a ValueError.
_VALUE_ERRORS = (ErrorRule("builtins:ValueError"),)


def _flyer(
    args: argparse.Namespace, constants: Any, stack: contextlib.ExitStack
) -> Callable[[Any], Any]:
    """How ``aatc run`` flies each scenario: in process, or over Zenoh (embedded or --connect)."""
    wait_s = args.command_deadline_s
    if wait_s is not None and not (math.isfinite(wait_s) and wait_s > 0):
        raise UserError(f"--command-deadline-s: want a number of seconds > 0, got {wait_s:g}")
    service = open_service(args, stack)
    print(f"service: {service.where}")
    if service.inproc:
        from aatc.bench.inproc import fly_inproc

        return lambda sc: fly_inproc(sc, constants=constants, env=environment(sc))

    from aatc.client.core import ServiceError
    from aatc.harness.lockstep import COMMAND_DEADLINE_S, fly_zenoh

    endpoints = service.endpoints or []
    deadline_s = COMMAND_DEADLINE_S if args.command_deadline_s is None else args.command_deadline_s

    def fly(sc: Any) -> Any:
        try:
            with map_errors(also=OVER_ZENOH):
                return fly_zenoh(
                    sc, endpoints, constants, command_deadline_s=deadline_s,
                    config_file=service.config_file,
                )  # fmt: skip
        except ServiceError as exc:
            raise UserError(
                f"scenario {sc.name!r}: the service refused it: {exc.message}"
            ) from None

    return fly


def _cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from aatc.config import zenoh_config
    from aatc.nodes.router import DEFAULT_LISTEN, open_router, wait_for_signal
    from aatc.nodes.service import ServiceNode
    from aatc.wire.messages import EnvRequest

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if not 1 <= len(args.node_id) <= 64 or not args.node_id.isprintable():
        raise UserError("--node-id: 1..64 printable characters")
    if args.term < 0:
        raise UserError("--term: a whole number >= 0")
    initial = None
    if args.scenario:
        from aatc.scenario.io import scenario_to_json

        sc = load_scenarios([args.scenario])[0]
        consts = load_constants(args.constants) if args.constants else None
        initial = EnvRequest(
            scenario_to_json(sc), args.clock, consts.to_dict() if consts is not None else None
        )
    listen = args.listen or [DEFAULT_LISTEN]
    if args.no_router and not args.connect:
        raise UserError("--no-router needs --connect ENDPOINT (the routers to use)")
    try:
        if args.no_router:
            import zenoh

            session = zenoh.open(
                zenoh_config("client", connect=args.connect, config_file=args.config)
            )
            where = f"client of {', '.join(args.connect)}"
        else:
            session = open_router(listen, args.connect, args.config)
            where = f"router listening on {', '.join(listen)}"
        node = ServiceNode(session, args.node_id, args.term, initial_env=initial)
    except Exception as exc:  # the table's (config, wire), else zenoh's ZError
        raise translate(exc) or UserError(f"cannot start: {exc}") from None
    print(f"aatc serve: {where}; service node {args.node_id!r} term {args.term} ready", flush=True)
    try:
        wait_for_signal()
    finally:
        node.close()
        session.close()
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from aatc.scenario.io import ScenarioError
    from aatc.scenario.io import load_scenarios as load

    bad = 0
    for path in args.scenarios:
        try:
            found = load(path)
        except ScenarioError as exc:
            bad += 1
            print(exc)
            continue
        names = ", ".join(s.name for s in found)
        print(f"{path}: ok ({names})")
    return EXIT_BAD_INPUT if bad else EXIT_OK


def _cmd_bench_suite(args: argparse.Namespace) -> int:
    from aatc.bench.inproc import fly_inproc
    from aatc.bench.sim import BenchConfig

    scenarios = load_scenarios(args.scenarios)
    constants = load_constants(args.constants)
    envs = [environment(sc) for sc in scenarios]
    cfg = BenchConfig(record_frames=False)
    # One warm-up run compiles the planners; it is not counted.
    fly_inproc(scenarios[0], constants, cfg, envs[0])
    totals = []
    sim_s = 0.0
    for _ in range(max(1, args.runs)):
        t0 = time.perf_counter()
        sim_s = 0.0
        for sc, env in zip(scenarios, envs, strict=True):
            sim_s += fly_inproc(sc, constants, cfg, env).report["duration_s"]
        totals.append(time.perf_counter() - t0)
    med = statistics.median(totals)
    print(
        f"{len(scenarios)} scenarios, {sim_s:.0f} simulated seconds: median {med:.2f} s wall "
        f"over {len(totals)} runs ({', '.join(f'{t:.2f}' for t in totals)})"
    )
    return EXIT_OK
