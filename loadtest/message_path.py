"""Benchmark: the CPU cost of one report and one command on each side of the link.

    python loadtest/message_path.py --drones 5000 --rounds 5 [--profile OUT.prof]

What limits the real-time load test on a small machine is per-message Python
work, not Zenoh (docs/loadtest.md, docs/benchmarks.md): the dev node's single
worker thread and the load generator share two cores.  This measures, in one
process over a real loopback Zenoh link, each step a message takes, as CPU
microseconds per message of the thread doing it:

* ``gen_send``: the load generator encodes and puts a report (``Fleet.send_telemetry``);
* ``svc_ingest``: the node's worker takes it from its ring, admits it from its
  key, validates it and keeps it (``_pull_telemetry``);
* ``svc_tick``: the worker's real-time batch: ingest into the ``Area``, the
  tick, and encoding and putting each command (``svc_publish`` of it);
* ``gen_drain``: the load generator validates and takes a command (``Fleet.drain``).

N drones register on the load test's London missions; then, ``rounds``
times, each sends one report and gets one command.  Rounds start at least a
second apart (the node commands a drone once per tick period).  The figures
are medians over the rounds.  Bounded: N drones, R rounds.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from aatc.client.core import Client
from aatc.client.fleet import CommandArrivals, Fleet
from aatc.config import free_port, zenoh_config
from aatc.geo import LocalFrame
from aatc.loadgen.missions import RandomCityMissions, suite_zones
from aatc.nodes.service import ServiceNode
from aatc.wire import keys
from aatc.wire.guard import DroneGuard
from aatc.wire.messages import EnvRequest, RegisterRequest

ROOT = Path(__file__).resolve().parents[1]
#: How long a round waits for its messages to cross the link.
ARRIVAL_WAIT_S = 30.0


def _cpu(fn: Callable[[], Any]) -> tuple[float, Any]:
    c0 = time.thread_time()
    out = fn()
    return time.thread_time() - c0, out


def run(n: int, rounds: int, seed: int) -> dict[str, float]:
    source = RandomCityMissions(suite_zones(ROOT / "scenarios"), seed=seed)
    missions = source.missions(n)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config("peer", listen=[endpoint]))
    # Rate limits out of the way: rounds come faster than a drone's 5 reports/s.
    guard = DroneGuard(telemetry_rate_per_s=1e9, telemetry_burst=1e9, register_rate_per_s=1e9,
                       register_burst=1e9)  # fmt: skip
    node = ServiceNode(session, guard=guard, start_worker=False)
    client: Client | None = None
    fleet: Fleet | None = None
    try:  # whatever happens, close every session: open ones keep the process from exiting
        node._on_env(EnvRequest(source.environment(), clock="realtime").encode())
        client = Client([endpoint])
        uids = [f"mp-{i}" for i in range(n)]
        fleet = Fleet(client, "mp-", uids)
        return _rounds(node, fleet, source, missions, uids, rounds)
    finally:
        for closing in (fleet, client, node, session):
            if closing is not None:
                closing.close()


def _rounds(
    node: ServiceNode,
    fleet: Fleet,
    source: RandomCityMissions,
    missions: list[np.ndarray],
    uids: list[str],
    rounds: int,
) -> dict[str, float]:
    n = len(uids)
    t_reg = time.monotonic()
    for uid, wps in zip(uids, missions, strict=True):
        node._on_register(keys.drone_register(uid), RegisterRequest(uid, wps).encode())
    print(f"registered {n} drones in {time.monotonic() - t_reg:.1f} s", file=sys.stderr)
    frame = LocalFrame.around(*source.centre)
    starts = np.array([m[0] for m in missions])
    pos_m = frame.to_local(starts[:, 0], starts[:, 1], starts[:, 2])
    vel = np.zeros((n, 3))
    idx = np.arange(n)
    per: dict[str, list[float]] = {k: [] for k in
                                   ("gen_send", "svc_ingest", "svc_tick", "svc_publish",
                                    "gen_drain")}  # fmt: skip
    last_start = -np.inf
    for _ in range(rounds):
        time.sleep(max(0.0, last_start + 1.0 - time.monotonic()))
        last_start = time.monotonic()
        before = node.served["telemetry"] + node.served["superseded"]
        lla = frame.to_lnglatalt(pos_m)
        dt, _ = _cpu(lambda: fleet.send_telemetry(idx, lla, vel, t=node._now()))  # noqa: B023
        per["gen_send"].append(dt)
        # The worker takes them from its ring as they come (what it does between tasks).
        deadline = time.monotonic() + ARRIVAL_WAIT_S
        took = 0.0
        while node.served["telemetry"] + node.served["superseded"] - before < n:
            if time.monotonic() > deadline:
                break
            dt, got = _cpu(node._pull_telemetry)
            took += dt
            if not got:
                time.sleep(0.002)
        per["svc_ingest"].append(took)
        if node.served["telemetry"] + node.served["superseded"] - before != n:
            raise SystemExit(f"message_path: the node took {node.served['telemetry'] - before} "
                             f"of {n} reports (drops {dict(node.drops)})")  # fmt: skip
        area0, batch0 = node.served["area_us"], node.served["batch_us"]
        cmds0 = node.served["commands"]
        dt, _ = _cpu(node._realtime_tick)
        per["svc_tick"].append(dt)
        area_s = (node.served["area_us"] - area0) / 1e6
        batch_s = (node.served["batch_us"] - batch0) / 1e6
        per["svc_publish"].append(max(batch_s - area_s, 0.0))
        sent = node.served["commands"] - cmds0
        # The generator drains as they come (every step of its loop).
        deadline = time.monotonic() + ARRIVAL_WAIT_S
        took, got = 0.0, []
        while sum(len(a) for a in got) < sent and time.monotonic() < deadline:
            dt, part = _cpu(fleet.drain)
            took += dt
            got.append(part)
            if not len(part):
                time.sleep(0.002)
        per["gen_drain"].append(took)
        arr = CommandArrivals(*(np.concatenate([getattr(a, f) for a in got]) for f in
                                ("index", "recv_s", "tick_s", "kind", "vel_enu_mps")))  # fmt: skip
        if len(arr) != n:
            raise SystemExit(f"message_path: {len(arr)} of {n} drones got a command "
                             f"(client drops {dict(fleet.drops)})")  # fmt: skip
        # The drones fly their commands for a second.
        pos_m = pos_m + arr.vel_enu_mps[np.argsort(arr.index)] * 1.0
    return {k: 1e6 * statistics.median(v) / n for k, v in per.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--drones", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", help="write a cProfile of the whole run here")
    args = ap.parse_args(argv)
    if not 1 <= args.drones <= 50_000 or not 1 <= args.rounds <= 100:
        ap.error("--drones 1..50000, --rounds 1..100")
    if args.profile:
        import cProfile

        prof = cProfile.Profile()
        res = prof.runcall(run, args.drones, args.rounds, args.seed)
        prof.dump_stats(args.profile)
    else:
        res = run(args.drones, args.rounds, args.seed)
    print(f"{args.drones} drones, {args.rounds} rounds: CPU us per message (median round)")
    for k in ("gen_send", "svc_ingest", "svc_tick", "svc_publish", "gen_drain"):
        print(f"  {k:12s} {res[k]:8.1f}")
    svc = res["svc_ingest"] + res["svc_tick"]
    gen = res["gen_send"] + res["gen_drain"]
    print(f"  service per drone-second {svc:.1f} us -> one core serves {1e6 / svc:,.0f} drones")
    print(f"  generator per drone-second {gen:.1f} us -> one core drives {1e6 / gen:,.0f} drones")
    return 0


if __name__ == "__main__":
    sys.exit(main())
