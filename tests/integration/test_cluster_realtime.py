"""The cluster's real-time path over real Zenoh: the routers deliver each report to its area.

A cluster in one process (``cluster.harness.InProcessCluster``: a router, one frontend, two
area pairs) on two neighbouring geohash cells of central London, ``west`` and ``east``.
Drone ``a`` reports on the key of its position's cell (``keys.drone_telemetry``) and flies
east across the border in real time, wall-clock seconds, reporting once a second.  Every
report is answered within a second, by west's active before the border and by east's
after it (a hand-over with no frontend in between), each command labelled with the
drone's next whole-second tick as the dev node does (the count goes on across the
border); the frontend sees none of the reports; west's active sends the drone's rows to
east while it is in east's halo, and the other way round after the crossing.  A report
put on the key of a cell its position is not in is dropped where it lands, and counted.
"""

from __future__ import annotations

import time

import numpy as np
import zenoh
from cluster.harness import TWO_CELLS, WEST, InProcessCluster

from aatc.client import connect
from aatc.geo import LocalFrame
from aatc.geo.geohash import cell_bounds
from aatc.service.area import DroneStatus
from aatc.service.types import CommandKind
from aatc.wire import keys
from aatc.wire.messages import Telemetry

_W, _S, _E, _N = cell_bounds(WEST)
#: Local metres round a point on the border (x east).
FRAME = LocalFrame.around(_E, 0.5 * (_S + _N))
#: The drone starts this far west of the border and flies to as far east of it.
START_X_M, GOAL_X_M = -25.0, 90.0
#: Reports this often: one command per tick period answers each.
REPORT_EVERY_S = 1.0


def _lla(x: float) -> tuple[float, float, float]:
    lng, lat, alt = FRAME.to_lnglatalt(np.array([x, 0.0, 60.0]))
    return (float(lng), float(lat), float(alt))


def test_reports_go_straight_to_their_areas_and_a_drone_is_handed_over_in_real_time() -> None:
    scenario = {
        "name": "real-time border crossing",
        "timeLimit": 600,
        "drones": [
            {
                "uid": "a",
                "startTime": 0,
                "waypoints": [
                    dict(zip(("lng", "lat", "alt"), _lla(x), strict=True))
                    for x in (START_X_M, GOAL_X_M)
                ],
            }
        ],
    }
    with (
        InProcessCluster(frontends=1, doc=TWO_CELLS) as cluster,
        connect(cluster.endpoints) as client,
    ):
        client.load_environment(scenario, clock="realtime")
        drone = client.drone("a")
        assert drone.register([_lla(START_X_M), _lla(GOAL_X_M)]).status == "ok"
        t0 = time.monotonic()
        x, vx = START_X_M, 0.0
        answered_by: list[tuple[float, str]] = []
        ticks: list[float] = []
        latencies = []
        last = time.monotonic()
        while x < GOAL_X_M - 20.0 and time.monotonic() - t0 < 60.0:
            time.sleep(max(0.0, last + REPORT_EVERY_S - time.monotonic()))
            now = time.monotonic()
            x += vx * (now - last)  # the drone flies its last command meanwhile
            last = now
            before = drone.latest.order() if drone.latest is not None else None
            drone.send_telemetry(_lla(x), (vx, 0.0, 0.0), t=now - t0)
            while time.monotonic() - now < 1.0:
                cmd = drone.latest
                if cmd is not None and (before is None or cmd.order() > before):
                    break
                time.sleep(0.005)
            else:
                raise AssertionError(f"no command within 1 s for the report at x = {x:.1f} m")
            latencies.append(time.monotonic() - now)
            assert cmd.kind == CommandKind.VELOCITY, cmd
            vx = cmd.vel[0]
            answered_by.append((x, cmd.node))
            ticks.append(cmd.tick)
        assert x >= GOAL_X_M - 20.0, f"the drone only got to x = {x:.1f} m"
        # West's active answered before the border, east's after it, and no one else.
        west = {node for xi, node in answered_by if xi < -1.0}
        east = {node for xi, node in answered_by if xi > 1.0}
        assert west == {"west-a"} and east == {"east-a"}, answered_by
        # One command per report, on whole-second ticks one apart, right across the border.
        assert all(t == int(t) for t in ticks) and np.all(np.diff(ticks) == 1.0), ticks
        members = cluster.members
        assert members["east-a"]._area_core.status_of("a") == DroneStatus.ACTIVE
        # West keeps it as a halo drone, from east's rows (the drone is within its halo).
        deadline = time.monotonic() + 2.0
        while members["west-a"]._area_core.status_of("a") != DroneStatus.HALO:
            assert time.monotonic() < deadline, "west never turned the drone into a halo one"
            time.sleep(0.02)
        for a, b in (("west-a", "east-a"), ("east-a", "west-a")):
            assert members[a].served["halo_rows_out"] > 0 and members[b].served["halo_rows_in"] > 0
        # The backups took the same reports from the routers, and commanded nobody.
        assert members["west-b"].served["telemetry"] > 0 and members["east-b"].served["telemetry"]
        assert "commands" not in members["west-b"].served | members["east-b"].served
        # No report passed through the frontend.
        fe = next(iter(cluster.frontends.values()))
        assert fe.served["telemetry"] == 0, fe.served

        # A report from west put on an east cell's key is dropped there, and counted.
        forged = Telemetry("a", drone.seq + 10, time.monotonic() - t0, _lla(-200.0), (0, 0, 0))
        east_key = keys.drone_telemetry_at("a", *_lla(200.0)[:2])
        block = zenoh.CongestionControl.BLOCK
        client.session.put(east_key, forged.encode(), congestion_control=block)
        deadline = time.monotonic() + 3.0
        while members["east-a"].drops["cell_mismatch"] < 1:
            assert time.monotonic() < deadline, members["east-a"].drops
            time.sleep(0.02)
        assert members["west-a"].drops["cell_mismatch"] == 0
        print("real-time latencies (s):", sorted(round(v, 3) for v in latencies)[-5:])
