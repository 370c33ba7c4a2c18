"""Benchmark: one service tick (telemetry in, commands out) for N drones in one area.

    python loadtest/area_tick.py --drones 1000 10000 50000 --ticks 10

Registers N drones on random crossing missions in a 20 km square over London
with a few no-fly zones, then runs ticks in which every drone reports the
position it would have after following its last command, and prints, per N,
the median time of ``Area.ingest`` + ``Area.tick`` (wall and CPU) and the
drones per second that makes.  With ``--batches B`` it also runs the
real-time service's way: each second as B batches, each ingesting and
commanding N/B of the drones (``Area.tick(now, uids=...)``) against the
latest state of all.  Bounded: N drones, T ticks.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from aatc.scenario.io import parse_scenario
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.types import Registration, TelemetryBatch

REF = (-0.1276, 51.5072)
HALF_M = 10_000.0


def _scenario(n_zones: int, rng: np.random.Generator):
    from aatc.geo import LocalFrame

    frame = LocalFrame.around(*REF)
    zones = []
    for k in range(n_zones):
        cx, cy = rng.uniform(-HALF_M * 0.8, HALF_M * 0.8, 2)
        r = rng.uniform(150, 400)
        ring = [(cx - r, cy - r), (cx + r, cy - r), (cx + r, cy + r), (cx - r, cy + r)]
        ring.append(ring[0])
        lla = frame.to_lnglatalt(np.array([[x, y, 0.0] for x, y in ring]))
        zones.append(
            {
                "type": "Feature",
                "properties": {"name": f"zone {k}"},
                "geometry": {"type": "Polygon", "coordinates": [lla[:, :2].tolist()]},
            }
        )
    corners = frame.to_lnglatalt(np.array([[-HALF_M, -HALF_M, 60.0], [HALF_M, HALF_M, 60.0]]))
    drones = [
        {
            "uid": f"c{i}",
            "startTime": 0,
            "waypoints": [
                {"lng": float(p[0]), "lat": float(p[1]), "alt": 60.0} for p in corners[[i, 1 - i]]
            ],
        }
        for i in range(2)
    ]
    return frame, parse_scenario(
        {"name": "tick bench", "timeLimit": 100, "drones": drones, "noFlyZones": zones}
    )


def _bench(n_drones: int, args: argparse.Namespace) -> dict[str, float]:
    rng = np.random.default_rng(args.seed)
    frame, sc = _scenario(args.zones, rng)
    env = Environment.from_scenario(sc)
    area = Area(env)
    # Missions of 1-3 km with a clear straight line, so registration is quick
    # and the benchmark measures the tick, not the planner.
    start = rng.uniform(-HALF_M * 0.9, HALF_M * 0.9, (2 * n_drones, 2))
    goal = start + rng.normal(scale=1500.0, size=start.shape)
    clear = env.grid.segments_clear(start, goal, mask=~env.grid.traversable)
    start, goal = start[clear][:n_drones], goal[clear][:n_drones]
    n = len(start)
    alt = rng.uniform(40, 120, n)
    pos = np.column_stack([start, alt])
    lla_start = frame.to_lnglatalt(pos)
    lla_goal = frame.to_lnglatalt(np.column_stack([goal, alt]))
    uids = [f"d{i}" for i in range(n)]
    t0 = time.perf_counter()
    for i in range(n):
        area.register(Registration(uids[i], np.vstack([lla_start[i], lla_goal[i]]), 0.0))
    reg_s = time.perf_counter() - t0
    vel = np.zeros((n, 3))
    local = env.frame.to_local(lla_start[:, 0], lla_start[:, 1], lla_start[:, 2])
    order_of = {u: k for k, u in enumerate(uids)}

    def follow(cmds, local, vel):
        # Drones follow their commands exactly (no physics: this measures the service).
        rows = np.array([order_of[u] for u in cmds.uids], np.int64)
        vel = vel.copy()
        vel[rows] = cmds.vel_enu_mps
        return vel

    wall, cpu = [], []
    t = 0.0
    for t_i in range(1, args.ticks + 1):
        t = float(t_i)
        lla = env.frame.to_lnglatalt(local)
        batch = TelemetryBatch(tuple(uids), np.full(n, t), lla, vel)
        t1, c1 = time.perf_counter(), time.process_time()
        area.ingest(batch)
        cmds = area.tick(t)
        wall.append(time.perf_counter() - t1)
        cpu.append(time.process_time() - c1)
        vel = follow(cmds, local, vel)
        local = local + vel
    out = {
        "drones": n,
        "registration_s": reg_s,
        "tick_ms": statistics.median(wall) * 1000,
        "tick_cpu_ms": statistics.median(cpu) * 1000,
        "tick_min_ms": min(wall) * 1000,
        "tick_max_ms": max(wall) * 1000,
    }
    if args.batches > 1:
        per_s, per_s_cpu, worst = [], [], 0.0
        b_n = args.batches
        for t_i in range(args.ticks + 1, 2 * args.ticks + 1):
            w = c = 0.0
            for b in range(b_n):
                sl = slice(b * n // b_n, (b + 1) * n // b_n)
                now = t_i + b / b_n
                part = tuple(uids[sl])
                lla = env.frame.to_lnglatalt(local[sl])
                batch = TelemetryBatch(part, np.full(len(part), now), lla, vel[sl])
                t1, c1 = time.perf_counter(), time.process_time()
                area.ingest(batch)
                cmds = area.tick(now, uids=part)
                dw = time.perf_counter() - t1
                w, c, worst = w + dw, c + time.process_time() - c1, max(worst, dw)
                vel = follow(cmds, local, vel)
            local = local + vel
            per_s.append(w)
            per_s_cpu.append(c)
        out.update(
            batch_s_ms=statistics.median(per_s) * 1000,
            batch_s_cpu_ms=statistics.median(per_s_cpu) * 1000,
            batch_worst_ms=worst * 1000,
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, nargs="+", default=[10_000])
    ap.add_argument("--ticks", type=int, default=20)
    ap.add_argument("--zones", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--batches",
        type=int,
        default=0,
        help="also run each second as this many real-time batches (the service runs 10)",
    )
    args = ap.parse_args()
    for n_drones in args.drones:
        r = _bench(n_drones, args)
        n = r["drones"]
        line = (
            f"{n} drones, {args.zones} NFZs: registration {r['registration_s']:.1f} s total; "
            f"tick (ingest + commands) median {r['tick_ms']:.0f} ms wall, "
            f"{r['tick_cpu_ms']:.0f} ms CPU (min {r['tick_min_ms']:.0f}, max "
            f"{r['tick_max_ms']:.0f} ms over {args.ticks} ticks): "
            f"{n / (r['tick_ms'] / 1000):,.0f} drones/s"
        )
        if "batch_s_ms" in r:
            line += (
                f"; as {args.batches} batches a second: {r['batch_s_ms']:.0f} ms wall, "
                f"{r['batch_s_cpu_ms']:.0f} ms CPU per second (worst batch "
                f"{r['batch_worst_ms']:.0f} ms)"
            )
        print(line, flush=True)


if __name__ == "__main__":
    main()
