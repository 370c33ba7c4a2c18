"""The load test's dev node: a router and the service node in one process.

``python -m aatc.loadgen.devserve --listen tcp/127.0.0.1:7447`` is what
``aatc serve`` runs (the same ``open_router`` + ``ServiceNode``), with the
real-time batch period as an option, so that the load test can measure the
service with its default (``RT_BATCH_S``) and with one batch a second (the
old whole-second tick) side by side.  It runs in its own process, so its CPU
and memory are measured apart from the load generator's.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from aatc.config import ConfigError
from aatc.nodes.router import open_router, wait_for_signal
from aatc.nodes.service import RT_BATCH_S, ServiceNode

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aatc.loadgen.devserve", description=__doc__)
    p.add_argument("--listen", action="append", required=True, help="router endpoint")
    p.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    p.add_argument(
        "--rt-batch-s",
        type=float,
        default=RT_BATCH_S,
        help=f"real-time batch period, s (default {RT_BATCH_S:g}; 1 = one tick a second)",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    try:
        session = open_router(args.listen, config_file=args.config)
    except ConfigError as exc:
        print(f"devserve: error: {exc}", file=sys.stderr)
        return 2
    try:
        node = ServiceNode(session, "svc-1", 1, rt_batch_s=args.rt_batch_s)
    except ValueError as exc:
        session.close()
        print(f"devserve: error: {exc}", file=sys.stderr)
        return 2
    print(f"devserve: router on {', '.join(args.listen)}; service node ready", flush=True)
    try:
        wait_for_signal()
    finally:
        node.close()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
