"""A real-time node at capacity sheds load, never safety (``aatc.service.admission``).

Over real Zenoh, the dev node: three drones fly; the node's load governor is told the real-time work
takes 95 % of the worker (the only scripted part: a loaded machine cannot be made on
demand).  The node then refuses a new drone with ``busy`` and a retry-after, commands
the newest drone HOLD with the overload reason while the two oldest keep flying, says
so in its status, and once the load falls it releases the held drone and admits again.
The cluster: one area's active at capacity holds its newest drone and its area refuses
new drones at the frontend, while the neighbouring area still takes them.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from cluster.harness import EAST, TWO_CELLS, WEST, InProcessCluster

from aatc.client import CommandKind, connect
from aatc.client.core import ServiceError
from aatc.geo.geohash import cell_bounds
from aatc.nodes.devnode import DevNode
from aatc.service.admission import LoadGovernor, LoadLimits
from aatc.service.area import OVERLOAD_REASON

RETRY_S = 4.0


class ScriptedLoad(LoadGovernor):
    """The node's own governor, with the measured share replaced by the test's."""

    def __init__(self) -> None:
        super().__init__(LoadLimits(retry_after_s=RETRY_S, hold_step=0.05))
        self.scripted = 0.1

    def update(self, now_s: float, waiting: int = 0) -> bool:
        self._busy_s = self.scripted * 1.0  # one second's work at the scripted share
        if self._since_s is not None:
            self._since_s = min(self._since_s, now_s - 1.0)
        return super().update(now_s, waiting)


def _lla(lng: float, lat: float, north_m: float) -> list[float]:
    return [lng, lat + north_m / 111_320.0, 60.0]


def test_at_capacity_the_node_refuses_new_drones_and_holds_the_newest_then_recovers() -> None:
    lng, lat = -0.13, 51.51
    doc = {
        "name": "at capacity",
        "timeLimit": 600,
        "drones": [
            {"uid": "x", "startTime": 0, "waypoints": [
                {"lng": lng, "lat": lat, "alt": 60.0}, {"lng": lng + 0.02, "lat": lat, "alt": 60.0}
            ]}
        ],
    }  # fmt: skip
    load = ScriptedLoad()
    with DevNode.local(governor=load) as node, connect(node.endpoints) as client:
        client.load_environment(doc, clock="realtime")
        uids = ["first", "second", "newest"]
        drones = {u: client.drone(u) for u in uids}
        latest: dict[str, tuple[int, str]] = {}
        lock = threading.Lock()
        for i, uid in enumerate(uids):
            wps = np.array([_lla(lng, lat, 300.0 * i), _lla(lng + 0.01, lat, 300.0 * i)])

            def keep(cmd, uid=uid) -> None:
                with lock:
                    latest[uid] = (int(cmd.kind), cmd.reason)

            drones[uid].on_command(keep)
            assert drones[uid].register(wps).accepted
        stop = threading.Event()

        def talk() -> None:  # every drone reports at 5 Hz where it started
            t = 0.0
            while not stop.is_set():
                for i, uid in enumerate(uids):
                    drones[uid].send_telemetry(_lla(lng, lat, 300.0 * i), (0.0, 0.0, 0.0), t)
                t += 0.2
                stop.wait(0.2)

        def wait_for(what, timeout_s: float = 10.0) -> bool:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                with lock:
                    if what(dict(latest)):
                        return True
                time.sleep(0.1)
            return False

        talker = threading.Thread(target=talk, daemon=True)
        talker.start()
        try:
            flying = int(CommandKind.VELOCITY)
            assert wait_for(lambda got: all(got.get(u, (None,))[0] == flying for u in uids))

            load.scripted = 0.95
            held = (int(CommandKind.HOLD), OVERLOAD_REASON)
            assert wait_for(lambda got: got.get("newest") == held), latest
            with lock:
                assert latest["first"][0] == flying and latest["second"][0] == flying
            with pytest.raises(ServiceError) as refused:
                client.drone("late").register(
                    np.array([_lla(lng, lat, 900.0), _lla(lng + 0.01, lat, 900.0)])
                )
            assert refused.value.code == "busy" and refused.value.retry_s == RETRY_S
            assert "at capacity" in refused.value.message and "'late'" in refused.value.message
            status = client.status()
            assert status.served["held"] == 1 and status.served["load_pct"] >= 85
            assert status.errors["busy"] >= 1

            load.scripted = 0.1
            assert wait_for(lambda got: got.get("newest", (None,))[0] == flying), latest
            deadline = time.monotonic() + 10.0
            while True:  # admitted again once nothing is held and the load is down
                try:
                    rep = client.drone("late").register(
                        np.array([_lla(lng, lat, 900.0), _lla(lng + 0.01, lat, 900.0)])
                    )
                    break
                except ServiceError as exc:
                    assert exc.code == "busy" and time.monotonic() < deadline
                    time.sleep(0.5)
            assert rep.accepted
            assert client.status().served["held"] == 0
        finally:
            stop.set()
            talker.join(2.0)


def test_an_area_at_capacity_holds_its_newest_and_refuses_new_drones_its_neighbour_does_not() -> (
    None
):
    west_w, west_s, west_e, west_n = cell_bounds(WEST)
    east_w, _, east_e, _ = cell_bounds(EAST)
    mid_lat = 0.5 * (west_s + west_n)

    def in_cell(west: float, east: float, north_m: float) -> np.ndarray:
        lng = 0.5 * (west + east)
        return np.array([_lla(lng, mid_lat, north_m), _lla(lng + 0.2 * (east - west), mid_lat,
                                                            north_m)])  # fmt: skip

    load = ScriptedLoad()
    scenario = {
        "name": "an area at capacity",
        "timeLimit": 600,
        "drones": [{"uid": "x", "startTime": 0, "waypoints": [
            dict(zip(("lng", "lat", "alt"), p, strict=True)) for p in in_cell(west_w, west_e, 0)
        ]}],
    }  # fmt: skip
    with (
        InProcessCluster(frontends=1, doc=TWO_CELLS, governors={"west-a": load}) as cluster,
        connect(cluster.endpoints) as client,
    ):
        client.load_environment(scenario, clock="realtime")
        uids = ["first", "newest"]
        routes = {u: in_cell(west_w, west_e, 300.0 * i) for i, u in enumerate(uids)}
        drones = {u: client.drone(u) for u in uids}
        for uid in uids:
            assert drones[uid].register(routes[uid]).accepted
        stop = threading.Event()

        def talk() -> None:
            t = 0.0
            while not stop.is_set():
                for uid in uids:
                    drones[uid].send_telemetry(routes[uid][0], (0.0, 0.0, 0.0), t)
                t += 0.3
                stop.wait(0.3)

        def kind_of(uid: str) -> tuple[int, str] | None:
            cmd = drones[uid].latest
            return None if cmd is None else (int(cmd.kind), cmd.reason)

        def wait_for(what, timeout_s: float = 10.0) -> bool:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                if what():
                    return True
                time.sleep(0.1)
            return False

        talker = threading.Thread(target=talk, daemon=True)
        talker.start()
        flying = int(CommandKind.VELOCITY)
        try:
            assert wait_for(lambda: all((kind_of(u) or (None,))[0] == flying for u in uids))
            load.scripted = 0.95
            held = (int(CommandKind.HOLD), OVERLOAD_REASON)
            assert wait_for(lambda: kind_of("newest") == held), kind_of("newest")
            assert kind_of("first")[0] == flying
            assert drones["newest"].latest.node == "west-a"

            def refused_in_west() -> bool:
                try:
                    client.drone("late-west").register(in_cell(west_w, west_e, 600.0))
                except ServiceError as exc:
                    assert exc.code == "busy", exc
                    return exc.retry_s == RETRY_S and "area west" in exc.message
                return False

            # The frontend hears west's load within a second of it being high.
            assert wait_for(refused_in_west)
            assert client.drone("in-east").register(in_cell(east_w, east_e, 0.0)).accepted
            assert cluster.members["west-a"].served["held"] == 1

            load.scripted = 0.1
            assert wait_for(lambda: (kind_of("newest") or (None,))[0] == flying)

            def admitted_in_west() -> bool:
                try:
                    return (
                        client.drone("late-west").register(in_cell(west_w, west_e, 600.0)).accepted
                    )
                except ServiceError as exc:
                    assert exc.code == "busy", exc
                    return False

            assert wait_for(admitted_in_west)
        finally:
            stop.set()
            talker.join(2.0)
