"""Benchmark: one service tick (telemetry in, commands out) for N drones in one area.

    python loadtest/area_tick.py --drones 10000 --ticks 20

Registers N drones on random crossing missions in a 20 km square over London
with a few no-fly zones, then runs ticks in which every drone reports the
position it would have after following its last command, and prints the
median time of ``Area.ingest`` + ``Area.tick``.  Bounded: N drones, T ticks.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=10_000)
    ap.add_argument("--ticks", type=int, default=20)
    ap.add_argument("--zones", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    frame, sc = _scenario(args.zones, rng)
    env = Environment.from_scenario(sc)
    area = Area(env)
    # Missions of 1-3 km with a clear straight line, so registration is quick
    # and the benchmark measures the tick, not the planner.
    start = rng.uniform(-HALF_M * 0.9, HALF_M * 0.9, (2 * args.drones, 2))
    goal = start + rng.normal(scale=1500.0, size=start.shape)
    clear = env.grid.segments_clear(start, goal, mask=~env.grid.traversable)
    start, goal = start[clear][: args.drones], goal[clear][: args.drones]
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
    times = []
    for t in range(1, args.ticks + 1):
        lla = env.frame.to_lnglatalt(local)
        batch = TelemetryBatch(tuple(uids), np.full(n, float(t)), lla, vel)
        t1 = time.perf_counter()
        area.ingest(batch)
        cmds = area.tick(float(t))
        times.append(time.perf_counter() - t1)
        # Drones follow their commands exactly (no physics: this measures the service).
        idx = {u: k for k, u in enumerate(cmds.uids)}
        order = np.array([idx.get(u, -1) for u in uids])
        got = order >= 0
        vel = np.zeros((n, 3))
        vel[got] = cmds.vel_enu_mps[order[got]]
        local = local + vel
    print(
        f"{n} drones, {args.zones} NFZs: registration {reg_s:.1f} s total; "
        f"tick (ingest + commands) median {statistics.median(times) * 1000:.0f} ms, "
        f"min {min(times) * 1000:.0f} ms, max {max(times) * 1000:.0f} ms over {len(times)} ticks"
    )


if __name__ == "__main__":
    main()
