"""The AATC Zenoh router: a Python Zenoh session in ``router`` mode.

Every other AATC process is a Zenoh client that lists every router's
endpoint.  ``python -m aatc.nodes.router --listen tcp/0.0.0.0:7447`` runs one
alone; ``aatc serve`` runs one with the service in the same process.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

import zenoh

from aatc.nodes.config import ConfigError, zenoh_config, zenoh_reason

__all__ = ["DEFAULT_LISTEN", "main", "open_router"]

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def open_router(
    listen: Sequence[str] = (DEFAULT_LISTEN,),
    connect: Sequence[str] = (),
    config_file: str | None = None,
) -> zenoh.Session:
    """Open a router session listening on ``listen`` (and joining routers in ``connect``)."""
    config = zenoh_config("router", listen=listen, connect=connect, config_file=config_file)
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh raises a generic ZError, e.g. for a port in use
        raise ConfigError(
            f"cannot start a router on {', '.join(listen)}: {zenoh_reason(exc)}"
        ) from None


def wait_for_signal() -> None:
    """Block until SIGINT or SIGTERM."""
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    done.wait()


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aatc.nodes.router", description=__doc__)
    p.add_argument("--listen", action="append", help=f"endpoint (default {DEFAULT_LISTEN})")
    p.add_argument("--connect", action="append", default=[], help="another router to join")
    p.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    args = p.parse_args(argv)
    try:
        session = open_router(args.listen or [DEFAULT_LISTEN], args.connect, args.config)
    except ConfigError as exc:
        print(f"aatc router: error: {exc}", file=sys.stderr)
        return 2
    print(f"aatc router listening on {', '.join(args.listen or [DEFAULT_LISTEN])}", flush=True)
    wait_for_signal()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
