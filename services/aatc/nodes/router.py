"""The AATC Zenoh router: a Python Zenoh session in ``router`` mode.

Every other AATC process is a Zenoh client that lists every router's
endpoint.  ``python -m aatc.nodes.router --listen tcp/0.0.0.0:7447`` runs one
alone; ``aatc serve`` runs one with the service in the same process.

A router whose config has no mutual TLS and access control (dev mode: ``aatc
serve``, the embedded node of ``aatc run``) says so in one log line at start;
by default it listens on 127.0.0.1 only.  A cluster's routers are secured by
``aatc certs`` (``docs/security.md``).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence

import zenoh

from aatc.config import ConfigError, is_secured, merged_layers, zenoh_config, zenoh_reason

__all__ = ["DEFAULT_LISTEN", "main", "open_router"]

#: Dev mode is open (no authentication): by default only this machine may connect.
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
_LOOPBACK = ("127.", "localhost", "[::1]")
log = logging.getLogger("aatc.router")


def open_router(
    listen: Sequence[str] = (DEFAULT_LISTEN,),
    connect: Sequence[str] = (),
    config_file: str | None = None,
) -> zenoh.Session:
    """Open a router session listening on ``listen`` (and joining routers in ``connect``)."""
    config = zenoh_config("router", listen=listen, connect=connect, config_file=config_file)
    layers = merged_layers("router", listen=listen, connect=connect, config_file=config_file)
    try:
        session = zenoh.open(config)
    except Exception as exc:  # zenoh raises a generic ZError, e.g. for a port in use
        raise ConfigError(
            f"cannot start a router on {', '.join(listen)}: {zenoh_reason(exc)}"
        ) from None
    announce_dev_mode(layers)
    return session


def announce_dev_mode(layers: dict[str, object]) -> None:
    """The one start-up line of an open (unauthenticated) router, saying who can reach it."""
    if is_secured(layers):  # type: ignore[arg-type]
        return
    endpoints = (layers.get("listen") or {}).get("endpoints", [])  # type: ignore[union-attr]
    hosts = [str(e).partition("/")[2] for e in endpoints]
    local = bool(hosts) and all(h.startswith(_LOOPBACK) for h in hosts)
    where = "127.0.0.1 only" if local else "ALL interfaces given: " + ", ".join(endpoints)
    log.warning("dev mode: no authentication, no access control; listening on %s", where)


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
