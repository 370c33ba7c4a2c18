"""A large synthetic event log for the visualiser's scale test and benchmark.

Flying 1,000 drones for 1,000 ticks through the bench would take minutes;
loading and drawing need only a log of the same shape as ``events.json``
(every field the visualiser reads), so ``big_log`` builds one directly with
simple motion: drones on a 10 km grid, departing over the first 100 ticks,
flying straight at 5 m/s toward a goal 3 km away, landing when there.  Used
by ``tests/browser`` and ``aatc viz-bench``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["big_log"]

STATE_NAMES = ["pending", "flying", "landed", "dead", "stuck", "unrouted"]
LNG0, LAT0 = -0.12, 51.50
M_PER_DEG_LAT = 111_195.0
M_PER_DEG_LNG = M_PER_DEG_LAT * math.cos(math.radians(LAT0))


def big_log(n: int, ticks: int) -> dict[str, Any]:
    rng = np.random.default_rng(5)
    side = math.ceil(math.sqrt(n))
    k = np.arange(n)
    start = np.column_stack([(k % side) * 10_000 / side, (k // side) * 10_000 / side])
    heading = rng.uniform(0, 2 * math.pi, n)
    goal = start + 3000 * np.column_stack([np.cos(heading), np.sin(heading)])
    depart = rng.integers(1, 100, n)
    alt = rng.uniform(40, 120, n)
    t = np.arange(ticks, dtype=float)
    flown = np.clip((t[:, None] - depart[None, :]) * 5.0, 0, 3000)  # (T, N) metres along
    unit = (goal - start) / 3000
    xy = start[None] + flown[..., None] * unit[None]
    state = np.where(t[:, None] < depart[None, :], 0, np.where(flown >= 3000, 2, 1))
    vel = np.zeros((ticks, n, 3))
    moving = state == 1
    vel[..., 0] = np.where(moving, unit[None, :, 0] * 5.0, 0.0)
    vel[..., 1] = np.where(moving, unit[None, :, 1] * 5.0, 0.0)
    lng = LNG0 + xy[..., 0] / M_PER_DEG_LNG
    lat = LAT0 + xy[..., 1] / M_PER_DEG_LAT
    rows = np.stack([lng.round(7), lat.round(7), np.broadcast_to(alt, lng.shape).round(2),
                     vel[..., 0].round(2), vel[..., 1].round(2), vel[..., 2]], axis=-1)  # fmt: skip
    frames = [
        {"t": float(t[i]), "drones": rows[i].tolist(), "state": state[i].tolist()}
        for i in range(ticks)
    ]
    uids = [f"d{i:04d}" for i in range(n)]
    to_ll = lambda p: [LNG0 + p[0] / M_PER_DEG_LNG, LAT0 + p[1] / M_PER_DEG_LAT]  # noqa: E731
    drones = [
        {"uid": u, "route": [to_ll(start[i]) + [alt[i]], to_ll(goal[i]) + [alt[i]]],
         "route_status": "ok"}
        for i, u in enumerate(uids)
    ]  # fmt: skip
    events = []
    for i in np.argsort(depart, kind="stable"):
        events.append({"t": float(depart[i]), "type": "takeoff", "uid": uids[i]})
    for i in range(n):
        done = int(depart[i]) + 600
        if done < ticks:
            events.append({"t": float(done), "type": "landed", "uid": uids[i]})
    events.sort(key=lambda e: e["t"])
    scenario = {
        "name": "Scale: 1000 drones",
        "timeLimit": ticks,
        "drones": [
            {"uid": u, "startTime": int(depart[i]),
             "waypoints": [dict(zip(("lng", "lat", "alt"), drones[i]["route"][0], strict=True)),
                           dict(zip(("lng", "lat", "alt"), drones[i]["route"][1], strict=True))]}
            for i, u in enumerate(uids)
        ],
        "noFlyZones": [],
        "mannedAviation": [],
    }  # fmt: skip
    return {
        "name": scenario["name"],
        "scenario": scenario,
        "state_names": STATE_NAMES,
        "drones": drones,
        "manned": [],
        "frames": frames,
        "events": events,
        "report": None,
    }
