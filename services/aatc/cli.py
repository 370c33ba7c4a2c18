"""The ``aatc`` command: one entry point, one sub-command per job.

Sub-commands only parse arguments, call the pure core and print; they turn
every expected failure (a bad scenario, a bad constants file, an area too
large) into one clear message and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import statistics
import sys
import time
from collections.abc import Sequence

__all__ = ["main"]

EXIT_OK = 0
#: The run completed but a drone died or entered a no-fly zone.
EXIT_UNSAFE = 1
#: Bad input: the scenario, constants or arguments are wrong.
EXIT_BAD_INPUT = 2
#: The run was safe, but a drone had no route and the scenario did not expect that.
EXIT_UNROUTED = 3


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return int(args.func(args))
    except InputError as exc:
        print(f"aatc: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


class InputError(Exception):
    """Bad input from the user: printed as one clear line, exit code 2."""

    pass


#: Further sub-commands live next to what they serve: each module listed here
#: has ``register(subparsers)``, adding parsers whose ``func(args) -> int``
#: raises ``aatc.cli.InputError`` for bad input.
COMMAND_MODULES: tuple[str, ...] = (
    "aatc.commands.viz",
    "aatc.commands.bench",
    "aatc.commands.tune",
    "aatc.commands.navigation",
    "aatc.nodes.planner",
    "aatc.commands.cluster",
    "aatc.commands.data",
    "aatc.commands.loadtest",
    "aatc.commands.security",
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="aatc", description="Autonomous air traffic control for drones"
    )
    sub = p.add_subparsers(metavar="COMMAND")

    run = sub.add_parser("run", help="fly scenarios through the bench; print and write the report")
    run.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario JSON file(s)")
    run.add_argument("--out", default="out", help="directory for report.json and events.json")
    run.add_argument("--constants", help="APF constants JSON (default: built-in)")
    run.add_argument("--quiet", action="store_true", help="print only the summary lines")
    how = run.add_mutually_exclusive_group()
    how.add_argument(
        "--inproc",
        action="store_true",
        help="drive the service core in this process (no Zenoh); "
        "default: over Zenoh against an embedded dev node",
    )
    how.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="fly against the service at this router endpoint (repeat for every router), "
        "e.g. tcp/127.0.0.1:7447",
    )
    run.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    run.set_defaults(func=_cmd_run)

    serve = sub.add_parser(
        "serve", help="run a Zenoh router and the drone service in one process (dev node)"
    )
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

    val = sub.add_parser("validate", help="check scenario files; print every problem")
    val.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    val.set_defaults(func=_cmd_validate)

    bench = sub.add_parser(
        "bench-suite", help="benchmark: wall time of the in-process bench over scenarios"
    )
    bench.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    bench.add_argument("--runs", type=int, default=3, help="repetitions (median reported)")
    bench.add_argument("--constants", help="APF constants JSON")
    bench.set_defaults(func=_cmd_bench_suite)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return p


def _load_all(paths: Sequence[str]):
    from aatc.scenario.io import ScenarioError, load_scenarios

    scenarios, errors = [], []
    for path in paths:
        try:
            scenarios.extend(load_scenarios(path))
        except ScenarioError as exc:
            errors.append(str(exc))
    if errors:
        raise InputError("invalid scenario(s):\n" + "\n".join(errors))
    return scenarios


def _load_constants(path: str | None):
    from aatc.reactive.constants import ConstantsBook, ConstantsError

    if path is None:
        return ConstantsBook()
    try:
        # One set, or a default set plus sets per drone class (docs/tuning.md).
        return ConstantsBook.load(path)
    except ConstantsError as exc:
        raise InputError(str(exc)) from None


def _environment(scenario):
    from aatc.planning import GridError
    from aatc.service.environment import Environment

    try:
        return Environment.from_scenario(scenario)
    except GridError as exc:
        raise InputError(f"scenario {scenario.name!r}: {exc}") from None


def _cmd_run(args: argparse.Namespace) -> int:
    from aatc.bench.report import (
        format_table,
        run_failed,
        summarise,
        unexpected_routing,
    )
    from aatc.viz.report import write_outputs
    from aatc.viz.summary import viewer_command

    scenarios = _load_all(args.scenarios)
    constants = _load_constants(args.constants)
    reports, logs = [], []
    with contextlib.ExitStack() as stack:
        fly = _flyer(args, constants, stack)
        for sc in scenarios:
            result = fly(sc)
            reports.append(result.report)
            logs.append(result.log)
            if args.quiet:
                print(format_table(result.report).splitlines()[-1])
            else:
                print(format_table(result.report), end="\n\n")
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


def _flyer(args: argparse.Namespace, constants, stack: contextlib.ExitStack):
    """How ``aatc run`` flies each scenario: in process, or over Zenoh (embedded or --connect)."""
    from aatc.bench.inproc import fly_inproc

    if args.inproc:
        print("service: in process (no Zenoh)")
        return lambda sc: fly_inproc(sc, constants=constants, env=_environment(sc))

    from aatc.client.core import ConnectError, ServiceError, ServiceUnavailableError
    from aatc.config import ConfigError
    from aatc.harness.lockstep import fly_zenoh

    endpoints = args.connect
    try:
        if not endpoints:
            from aatc.nodes.devnode import DevNode

            node = stack.enter_context(DevNode.local(config_file=args.config))
            endpoints = node.endpoints
            print(f"service: embedded dev node over Zenoh at {', '.join(endpoints)}")
        else:
            print(f"service: over Zenoh at {', '.join(endpoints)}")
    except ConfigError as exc:
        raise InputError(str(exc)) from None

    def fly(sc):
        try:
            return fly_zenoh(sc, endpoints, constants, config_file=args.config)
        except (ConnectError, ConfigError, ServiceUnavailableError) as exc:
            raise InputError(f"{exc} (is `aatc serve` running there?)") from None
        except ServiceError as exc:
            raise InputError(
                f"scenario {sc.name!r}: the service refused it: {exc.message}"
            ) from None

    return fly


def _cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from aatc.config import ConfigError, zenoh_config
    from aatc.nodes.router import DEFAULT_LISTEN, open_router, wait_for_signal
    from aatc.nodes.service import ServiceNode
    from aatc.wire.messages import EnvRequest, WireError

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if not 1 <= len(args.node_id) <= 64 or not args.node_id.isprintable():
        raise InputError("--node-id: 1..64 printable characters")
    if args.term < 0:
        raise InputError("--term: a whole number >= 0")
    initial = None
    if args.scenario:
        from aatc.scenario.io import scenario_to_json

        sc = _load_all([args.scenario])[0]
        consts = _load_constants(args.constants) if args.constants else None
        initial = EnvRequest(
            scenario_to_json(sc), args.clock, consts.to_dict() if consts is not None else None
        )
    listen = args.listen or [DEFAULT_LISTEN]
    try:
        if args.no_router:
            if not args.connect:
                raise InputError("--no-router needs --connect ENDPOINT (the routers to use)")
            import zenoh

            session = zenoh.open(
                zenoh_config("client", connect=args.connect, config_file=args.config)
            )
            where = f"client of {', '.join(args.connect)}"
        else:
            session = open_router(listen, args.connect, args.config)
            where = f"router listening on {', '.join(listen)}"
        node = ServiceNode(session, args.node_id, args.term, initial_env=initial)
    except (ConfigError, WireError) as exc:
        raise InputError(str(exc)) from None
    except InputError:
        raise
    except Exception as exc:  # zenoh's ZError when no router answers --connect
        raise InputError(f"cannot start: {exc}") from None
    print(f"aatc serve: {where}; service node {args.node_id!r} term {args.term} ready", flush=True)
    try:
        wait_for_signal()
    finally:
        node.close()
        session.close()
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from aatc.scenario.io import ScenarioError, load_scenarios

    bad = 0
    for path in args.scenarios:
        try:
            found = load_scenarios(path)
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

    scenarios = _load_all(args.scenarios)
    constants = _load_constants(args.constants)
    envs = [_environment(sc) for sc in scenarios]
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


if __name__ == "__main__":
    # Run as ``python -m aatc.cli`` this file is ``__main__``, a second copy of
    # the module; use the importable one so that ``aatc.cli.InputError`` raised
    # by command modules is the class ``main`` catches.
    from aatc.cli import main as _main

    sys.exit(_main())
