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
from pathlib import Path
from typing import Any

from aatc.commands.common import (
    OVER_ZENOH,
    add_service_arguments,
    environment,
    load_constants,
    load_scenarios,
    open_service,
)
from aatc.commands.errors import InputError, map_errors

__all__ = ["add_live", "add_viz"]


def add_viz(p: argparse.ArgumentParser) -> None:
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


def add_live(lv: argparse.ArgumentParser) -> None:
    lv.description = (
        "fly a scenario in real time and serve the visualiser in live mode "
        "(browsers watch, start it, and hijack drones)"
    )
    lv.add_argument("scenario", metavar="SCENARIO", help="scenario JSON file (its first scenario)")
    lv.add_argument("--port", type=int, default=8000, help="TCP port (0 = any free port)")
    lv.add_argument("--bind", default="127.0.0.1", help="address to listen on")
    lv.add_argument(
        "--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)"
    )
    add_service_arguments(lv, "an embedded dev node")
    lv.add_argument("--constants", help="APF constants JSON (default: built-in)")
    lv.add_argument("--out", help="write the run's report and event log here when it ends")
    lv.add_argument(
        "--autostart", action="store_true", help="start at once instead of waiting for a browser"
    )
    lv.set_defaults(func=_cmd_live)


def _cmd_viz(args: argparse.Namespace) -> int:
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
            f"aatc viz: warning: {names} not found; the page cannot draw the views that "
            f"need it. Install with: {install_hint(missing)}",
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
    from aatc.viz.live import LiveRun, LiveServer
    from aatc.viz.server import install_hint, missing_libraries

    if not 0 <= args.port <= 65535:
        raise InputError(f"--port {args.port}: must be 0..65535")
    if not (args.speed > 0 and math.isfinite(args.speed)) or args.speed > 1000:
        raise InputError(f"--speed {args.speed}: must be a number in (0, 1000]")
    scenario = load_scenarios([args.scenario])[0]
    constants = load_constants(args.constants)
    missing = missing_libraries()
    if missing:
        print(
            f"aatc live: warning: the page needs {install_hint(missing)}",
            file=sys.stderr,
        )
    with contextlib.ExitStack() as stack:
        link, local, where = _live_link(args, scenario, constants, stack)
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
    args: argparse.Namespace, scenario: Any, constants: Any, stack: contextlib.ExitStack
) -> tuple[Any, Any, str]:
    """The service ``aatc live`` flies against: in process, embedded dev node, or --connect."""
    from aatc.client.core import ServiceError

    with map_errors(also=OVER_ZENOH):
        service = open_service(args, stack)
    if service.inproc:
        from aatc.service.area import Area

        env = environment(scenario)
        return Area(env, constants=constants), env.local, service.where
    from aatc.client.core import Client
    from aatc.harness.lockstep import LockstepLink

    try:
        with map_errors(also=OVER_ZENOH):
            client = stack.enter_context(Client(service.endpoints or [], service.config_file))
            return LockstepLink(client, scenario, constants), None, service.where
    except ServiceError as exc:
        raise InputError(
            f"scenario {scenario.name!r}: the service refused it: {exc.message}"
        ) from None
