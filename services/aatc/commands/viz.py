"""``aatc viz``: play event logs back in the browser (2D map and 3D view).

``aatc viz [LOG...] [--port 8000] [--bind 127.0.0.1]`` serves the web app and
the given logs (``events.json`` files, their compact ``.aatcviz``
companions, or directories holding them, e.g. an ``aatc run --out`` folder).
The page also opens logs from the user's disk through a file picker.

``aatc live SCENARIO [--port 8000] [--bind 127.0.0.1] [--speed 1.0]
[--connect ENDPOINT...]`` flies one scenario in real time against the
service (an embedded dev node over Zenoh by default) and serves the same app
in live mode (``aatc.viz.live``).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "viz", help="serve the visualiser: play event logs back in 2D and 3D in a browser"
    )
    p.add_argument(
        "logs",
        nargs="*",
        metavar="LOG",
        help="events.json / .aatcviz file(s) or directories holding them (default: none; "
        "open files from the page)",
    )
    p.add_argument("--port", type=int, default=8000, help="TCP port (0 = any free port)")
    p.add_argument("--bind", default="127.0.0.1", help="address to listen on")
    p.set_defaults(func=_cmd_viz)

    from aatc.viz import bench

    bench.register(subparsers)

    lv = subparsers.add_parser(
        "live",
        help="fly a scenario in real time and serve the visualiser in live mode "
        "(browsers watch, start it, and hijack drones)",
    )
    lv.add_argument("scenario", metavar="SCENARIO", help="scenario JSON file (its first scenario)")
    lv.add_argument("--port", type=int, default=8000, help="TCP port (0 = any free port)")
    lv.add_argument("--bind", default="127.0.0.1", help="address to listen on")
    lv.add_argument(
        "--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)"
    )
    how = lv.add_mutually_exclusive_group()
    how.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="fly against the service at this router endpoint (repeat for every router); "
        "default: an embedded dev node",
    )
    how.add_argument(
        "--inproc", action="store_true", help="drive the service core in this process (no Zenoh)"
    )
    lv.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    lv.add_argument("--constants", help="APF constants JSON (default: built-in)")
    lv.add_argument("--out", help="write the run's report and event log here when it ends")
    lv.add_argument(
        "--autostart", action="store_true", help="start at once instead of waiting for a browser"
    )
    lv.set_defaults(func=_cmd_live)


def _cmd_viz(args: argparse.Namespace) -> int:
    from aatc.cli import InputError
    from aatc.viz.server import VizServer, find_logs, install_hint, missing_libraries

    sources = [Path(s) for s in args.logs]
    absent = [str(s) for s in sources if not s.exists()]
    if absent:
        raise InputError("no such log file or directory: " + ", ".join(absent))
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port {args.port}: must be 0..65535")
    missing = missing_libraries()
    if missing:
        names = ", ".join(m.name for m in missing)
        print(
            f"aatc viz: warning: {names} not found under /usr/share/javascript; the page "
            f"cannot draw without it. Install with: {install_hint(missing)}",
            file=sys.stderr,
        )
    try:
        server = VizServer(sources, args.bind, args.port)
    except OSError as exc:
        raise InputError(f"cannot listen on {args.bind}:{args.port}: {exc.strerror}") from None
    logs = find_logs(sources)
    if sources and not logs:
        print("aatc viz: warning: no events.json or .aatcviz found in " + ", ".join(args.logs))
    for e in logs:
        print(f"log: {e.path}" + (f" (compact: {e.served.name})" if e.served != e.path else ""))
    print(f"visualiser: {server.url}  (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    finally:
        server.httpd.server_close()
    return 0


def _cmd_live(args: argparse.Namespace) -> int:
    from aatc.bench.sim import open_bench
    from aatc.cli import InputError, _environment, _load_all, _load_constants
    from aatc.viz.live import LiveRun, LiveServer
    from aatc.viz.server import install_hint, missing_libraries

    if not 0 <= args.port <= 65535:
        raise InputError(f"--port {args.port}: must be 0..65535")
    if not (args.speed > 0 and math.isfinite(args.speed)) or args.speed > 1000:
        raise InputError(f"--speed {args.speed}: must be a number in (0, 1000]")
    scenario = _load_all([args.scenario])[0]
    constants = _load_constants(args.constants)
    missing = missing_libraries()
    if missing:
        print(
            f"aatc live: warning: the page needs {install_hint(missing)}",
            file=sys.stderr,
        )
    with contextlib.ExitStack() as stack:
        link, local, where = _live_link(args, scenario, constants, stack, _environment)
        bench = open_bench(scenario, link, local=local)
        run = LiveRun(bench, args.speed)
        try:
            server = LiveServer(run, args.bind, args.port, out_dir=args.out and Path(args.out))
            server.start()
        except OSError as exc:
            raise InputError(f"cannot listen on {args.bind}:{args.port}: {exc.strerror}") from None
        print(f"service: {where}")
        print(
            f"live: {scenario.name!r}, {len(bench.uids)} drones, x{args.speed:g} real time; "
            f"open {server.url}  (Ctrl-C to stop)",
            flush=True,
        )
        if args.autostart:
            server.autostart()
        try:
            server.wait()
        finally:
            server.close()
        if server.log_path is not None:
            print(f"event log: {server.log_path}")
    return 0


def _live_link(
    args: argparse.Namespace,
    scenario: Any,
    constants: Any,
    stack: contextlib.ExitStack,
    environment: Callable[[Any], Any],
) -> tuple[Any, Any, str]:
    """The service ``aatc live`` flies against: in process, embedded dev node, or --connect."""
    from aatc.cli import InputError

    if args.inproc:
        from aatc.service.area import Area

        env = environment(scenario)
        return Area(env, constants=constants), env.local, "in process (no Zenoh)"
    from aatc.client.core import Client, ConnectError, ServiceError, ServiceUnavailableError
    from aatc.config import ConfigError
    from aatc.harness.lockstep import LockstepLink

    try:
        endpoints = args.connect
        if not endpoints:
            from aatc.nodes.devnode import DevNode

            node = stack.enter_context(DevNode.local(config_file=args.config))
            endpoints = node.endpoints
            where = f"embedded dev node over Zenoh at {', '.join(endpoints)}"
        else:
            where = f"over Zenoh at {', '.join(endpoints)}"
        client = stack.enter_context(Client(endpoints, args.config))
        return LockstepLink(client, scenario, constants), None, where
    except (ConnectError, ConfigError, ServiceUnavailableError) as exc:
        raise InputError(f"{exc} (is `aatc serve` running there?)") from None
    except ServiceError as exc:
        raise InputError(
            f"scenario {scenario.name!r}: the service refused it: {exc.message}"
        ) from None
