"""How a router copes with a large ACL: ``python -m aatc.security.aclbench --drones 10000``.

Opens a TLS router on 127.0.0.1 three times, with no ACL, with the ACL of a
deployment of 2 drones and with that of ``--drones`` drones (only two of which
get certificates: the ACL is what is measured).  Each time it reports how long
the router took to open, and the routing cost through it: the round-trip times
of registration queries (a drone's query to a frontend's queryable, the reply
back) and the rate of telemetry puts from a drone to a frontend's subscriber.
Loopback only; bounded by ``--queries`` and ``--puts``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from aatc.config import free_port, zenoh_config
from aatc.security.acl import build_acl
from aatc.security.bundle import write_bundle
from aatc.security.identities import Deployment
from aatc.security.zconfig import BundlePaths, client_config, router_config
from aatc.wire import keys


def _measure(
    paths: BundlePaths, small: Deployment, acl: dict[str, Any] | None, queries: int, puts: int
) -> dict[str, float]:
    by_name = {i.name: i for i in small.identities}
    extra = router_config(paths, by_name["router-1"], acl or {"enabled": False})
    ep = f"tls/127.0.0.1:{free_port()}"
    t0 = time.perf_counter()
    router = zenoh.open(zenoh_config("router", listen=[ep], extra=extra))
    open_s = time.perf_counter() - t0

    def client(name: str) -> zenoh.Session:
        extra = client_config(paths, by_name[name])
        return zenoh.open(zenoh_config("client", connect=[ep], extra=extra))

    t0 = time.perf_counter()
    drone = client("d-1")
    connect_s = time.perf_counter() - t0
    fe = client("fe-1")
    got = threading.Semaphore(0)
    sub = fe.declare_subscriber(keys.DRONE_TELEMETRY_ALL, lambda _s: got.release())
    qbl = fe.declare_queryable(
        keys.DRONE_REGISTER_ALL, lambda q: q.reply(q.key_expr, b"ok"), complete=True
    )
    time.sleep(0.5)
    reg = keys.drone_register("d-1")
    rtts = []
    for _ in range(queries):
        t0 = time.perf_counter()
        replies = [r for r in drone.get(reg, timeout=5.0) if r.ok is not None]
        if len(replies) != 1:
            raise RuntimeError("a registration query went unanswered")
        rtts.append(time.perf_counter() - t0)
    pub = drone.declare_publisher(
        keys.drone_telemetry_at("d-1", -0.1, 51.5), congestion_control=zenoh.CongestionControl.BLOCK
    )
    payload = bytes(200)
    t0 = time.perf_counter()
    for _ in range(puts):
        pub.put(payload)
    received = 0
    deadline = time.monotonic() + 30.0
    while received < puts and time.monotonic() < deadline:
        if got.acquire(timeout=1.0):
            received += 1
    put_s = time.perf_counter() - t0
    pub.undeclare()
    sub.undeclare()
    qbl.undeclare()
    for s in (drone, fe, router):
        s.close()
    rtts.sort()
    return {
        "router_open_s": round(open_s, 3),
        "drone_connect_s": round(connect_s, 3),
        "query_rtt_p50_ms": round(1000 * statistics.median(rtts), 3),
        "query_rtt_p99_ms": round(1000 * rtts[int(0.99 * (len(rtts) - 1))], 3),
        "puts_per_s": round(received / put_s, 0),
        "puts_lost": puts - received,
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aatc.security.aclbench", description=__doc__)
    p.add_argument("--drones", type=int, default=10_000)
    p.add_argument("--queries", type=int, default=500)
    p.add_argument("--puts", type=int, default=20_000)
    args = p.parse_args(argv)
    small = Deployment.build({"router-1": []}, frontends=["fe-1"], drones=["d-1", "d-2"])
    big = Deployment.build(
        {"router-1": []}, frontends=["fe-1"], drones=[f"d-{i + 1}" for i in range(args.drones)]
    )
    t0 = time.perf_counter()
    big_acl = build_acl(big)
    build_s = time.perf_counter() - t0
    results: dict[str, Any] = {
        "drones": args.drones,
        "acl_rules": len(big_acl["rules"]),
        "acl_subjects": len(big_acl["subjects"]),
        "acl_json_bytes": len(json.dumps(big_acl)),
        "acl_build_s": round(build_s, 3),
    }
    with tempfile.TemporaryDirectory() as tmp:
        write_bundle(Path(tmp), small)
        paths = BundlePaths(Path(tmp).resolve())
        for label, acl in (
            ("no_acl", None),
            ("acl_2_drones", build_acl(small)),
            (f"acl_{args.drones}_drones", big_acl),
        ):
            results[label] = _measure(paths, small, acl, args.queries, args.puts)
            print(label, results[label], flush=True)
    print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
