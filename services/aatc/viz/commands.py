"""``aatc viz``: play event logs back in the browser (2D map and 3D view).

``aatc viz [LOG...] [--port 8000] [--bind 127.0.0.1]`` serves the web app and
the given logs (``events.json`` files, their compact ``.aatcviz``
companions, or directories holding them, e.g. an ``aatc run --out`` folder).
The page also opens logs from the user's disk through a file picker.
"""

from __future__ import annotations

import argparse
import sys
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
