"""Routes from the planner replicas in the service core (``Area(remote_routes=True)``).

A registration whose waypoints leave the planning box (the grid's extent) is not planned
locally: the drone holds with ``route_pending`` until the node delivers the route the
replicas planned; short ones stay local.  Pure: the "replica" here is the test.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from builders import drone, scenario, square_nfz, wp

from aatc.service.area import Area, DroneStatus
from aatc.service.environment import Environment
from aatc.service.types import CommandKind, Registration, TelemetryBatch


def _lla(*pts: tuple[float, float]) -> np.ndarray:
    return np.array([[w["lng"], w["lat"], w["alt"]] for w in (wp(x, y) for x, y in pts)])


def _area() -> Area:
    # The scenario's drone sets the box: (0, 0)..(2000, 0) plus 1 km.
    env = Environment.from_scenario(scenario([drone("d0", (0, 0), (2000, 0))]))
    return Area(env, remote_routes=True)


def _fly(area: Area, uid: str, t: float, xy: tuple[float, float]):
    area.ingest(TelemetryBatch.single(uid, t, tuple(_lla(xy)[0]), (0.0, 0.0, 0.0)))
    cmds = area.tick(t)
    i = cmds.uids.index(uid)
    return int(cmds.kind[i]), cmds.reason[i]


def test_a_short_registration_stays_local() -> None:
    area = _area()
    res = area.register(Registration("near", _lla((0, 0), (1500, 200))))
    assert res.status == "ok" and len(res.route) >= 2
    assert area.take_route_asks() == []


def test_a_long_registration_holds_until_the_route_is_delivered() -> None:
    area = _area()
    res = area.register(Registration("far", _lla((0, 0), (9000, 0), (9000, 4000)), time_s=1.0))
    assert res.accepted and res.status == "route_pending" and not len(res.route)
    assert area.status_of("far") == DroneStatus.ROUTE_PENDING
    assert [e["type"] for e in area.drain_events()] == ["route_pending"]
    (ask,) = area.take_route_asks()
    assert ask.uid == "far" and not ask.replan and ask.waypoints.shape == (3, 3)
    assert area.take_route_asks() == []
    kind, why = _fly(area, "far", 1.0, (0, 0))
    assert kind == CommandKind.HOLD and why.startswith("route_pending")
    area.route_waiting("far", ask.ask, "planner-a did not answer; asking planner-b")
    kind, why = _fly(area, "far", 2.0, (0, 0))
    assert why == "route_pending: planner-a did not answer; asking planner-b"
    route = _lla((0, 0), (4000, 800), (9000, 0), (9000, 4000))
    assert not area.deliver_route("far", ask.ask + 1, "ok", "", route, 2.5)  # not this ask
    assert area.deliver_route("far", ask.ask, "ok", "", route, 2.5, source="planner-b")
    assert not area.deliver_route("far", ask.ask, "ok", "", route, 2.6)  # delivered already
    (ev,) = area.drain_events()
    assert ev["type"] == "route" and ev["source"] == "planner-b" and len(ev["route"]) == 4
    got = area.route_of("far")
    assert got is not None and got.is_goal.tolist() == [False, False, True, True]
    assert got.length_m > 13000
    kind, why = _fly(area, "far", 3.0, (0, 0))
    assert kind == CommandKind.VELOCITY and why == ""
    assert area.status_of("far") == DroneStatus.ACTIVE


def test_no_route_from_the_replicas_holds_with_their_reason() -> None:
    area = _area()
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    (ask,) = area.take_route_asks()
    assert area.deliver_route("far", ask.ask, "goal_blocked", "leg 0: in a zone", None, 1.0)
    assert area.status_of("far") == DroneStatus.NO_ROUTE
    kind, why = _fly(area, "far", 1.0, (0, 0))
    assert kind == CommandKind.HOLD and why == "no route: leg 0: in a zone"


def test_a_route_that_misses_a_goal_is_no_route() -> None:
    area = _area()
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    (ask,) = area.take_route_asks()
    assert area.deliver_route("far", ask.ask, "ok", "", _lla((0, 0), (8000, 0)), 1.0)
    assert area.status_of("far") == DroneStatus.NO_ROUTE


def test_a_replica_route_through_a_zone_the_area_knows_is_refused() -> None:
    """The replicas' store may lack a zone the area has (a live one): the area never flies
    a route through it, and says why."""
    zone = square_nfz(2400, -300, 2600, 300, "live")
    env = Environment.from_scenario(scenario([drone("d0", (0, 0), (2000, 0))], nfz=[zone]))
    area = Area(env, remote_routes=True)
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    (ask,) = area.take_route_asks()
    # Straight through the zone: refused.
    assert area.deliver_route("far", ask.ask, "ok", "", _lla((0, 0), (9000, 0)), 1.0)
    assert area.status_of("far") == DroneStatus.NO_ROUTE
    kind, why = _fly(area, "far", 1.0, (0, 0))
    assert kind == CommandKind.HOLD and "crosses a zone this area knows" in why
    # Round it: flown.
    area.register(Registration("round", _lla((0, 0), (9000, 0))))
    (ask,) = area.take_route_asks()
    route = _lla((0, 0), (2500, 500), (9000, 0))
    assert area.deliver_route("round", ask.ask, "ok", "", route, 2.0)
    assert area.route_of("round") is not None


def test_a_new_registration_supersedes_the_old_ask() -> None:
    area = _area()
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    (old,) = area.take_route_asks()
    # Forgotten (lost), then registered again: the first answer is for nobody.
    area._status[area._row["far"]] = DroneStatus.LOST
    area.register(Registration("far", _lla((0, 0), (9500, 0))))
    (new,) = area.take_route_asks()
    assert new.ask != old.ask
    assert not area.deliver_route("far", old.ask, "ok", "", _lla((0, 0), (9000, 0)), 1.0)
    assert area.deliver_route("far", new.ask, "ok", "", _lla((0, 0), (9500, 0)), 1.0)


def test_a_stray_on_a_long_route_asks_the_replicas_and_flies_on() -> None:
    area = _area()
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    (ask,) = area.take_route_asks()
    area.deliver_route("far", ask.ask, "ok", "", _lla((0, 0), (9000, 0)), 0.0)
    kind, _ = _fly(area, "far", 20.0, (100, 400))  # 400 m off its route: a replan
    assert kind == CommandKind.VELOCITY
    (re,) = area.take_route_asks()
    assert re.replan and np.allclose(re.waypoints[0, :2], _lla((100, 400))[0, :2])
    assert "replan_asked" in [e["type"] for e in area.drain_events()]
    new = np.vstack([re.waypoints[:1], _lla((9000, 0))])
    assert area.deliver_route("far", re.ask, "ok", "", new, 21.0)
    assert area.drain_events()[-1]["type"] == "replan"
    assert area.status_of("far") == DroneStatus.ACTIVE


def test_an_outstanding_ask_goes_with_the_state_to_a_backup() -> None:
    area = _area()
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    assert len(area.take_route_asks()) == 1
    backup = _area()
    backup.import_state(area.export_state())
    (ask,) = backup.take_route_asks()  # asked again by the member that took the state
    assert ask.uid == "far" and np.allclose(ask.waypoints[:, :2], _lla((0, 0), (9000, 0))[:, :2])
    assert backup.status_of("far") == DroneStatus.ROUTE_PENDING
    assert backup.deliver_route("far", ask.ask, "ok", "", _lla((0, 0), (9000, 0)), 1.0)


def test_a_route_from_the_replicas_is_handed_over_with_the_drone() -> None:
    west, east = _area(), _area()
    west.register(Registration("far", _lla((0, 0), (9000, 0)), time_s=1.0))
    (ask,) = west.take_route_asks()
    route = _lla((0, 0), (4000, 300), (9000, 0))
    assert west.deliver_route("far", ask.ask, "ok", "", route, 1.0)
    border_x, x = 500.0, 300.0
    for t in range(1, 60):
        owner_west = x < border_x
        p = _lla((x, 0))[0]
        rows = TelemetryBatch(("far",), np.array([float(t)]), p[None], np.array([[5.0, 0, 0]]))
        for area, owned in ((west, owner_west), (east, not owner_west)):
            area.ingest(rows, owned=np.array([owned]))
            area.tick(float(t))
        if owner_west:
            east.import_record(west.handover_record("far"))
        x += 5.0
    assert east.status_of("far") == DroneStatus.ACTIVE
    assert west.status_of("far") == DroneStatus.HALO
    got = east.route_of("far")
    assert got is not None and np.allclose(got.points_lla[:, :2], route[:, :2], atol=1e-9)
    assert east.take_route_asks() == []  # flown on as handed over, not asked again


class _Replicas:
    """The bench's service: an ``Area`` with remote routes, whose asks a stand-in for the
    planner replicas answers three ticks later (planned over the whole scenario's grid)."""

    def __init__(self, area: Area, whole: Environment) -> None:
        self.area, self.whole = area, whole
        self.waiting: list[tuple[float, object]] = []

    def register(self, reg):
        res = self.area.register(reg)
        self.waiting += [(reg.time_s + 3.0, a) for a in self.area.take_route_asks()]
        return res

    def ingest(self, batch):
        return self.area.ingest(batch)

    def tick(self, now_s: float):
        for due, ask in [w for w in self.waiting if w[0] <= now_s]:
            self.waiting.remove((due, ask))
            f = self.whole.frame
            pts = f.to_local(ask.waypoints[:, 0], ask.waypoints[:, 1], ask.waypoints[:, 2])
            xy = [pts[0, :2]]
            for a, b in itertools.pairwise(pts):
                xy += list(self.whole.planner().plan(a[:2], b[:2]).path_xy[1:])
            xy = np.asarray(xy)
            lla = f.to_lnglatalt(np.column_stack([xy, np.full(len(xy), pts[0, 2])]))
            lla[-1] = ask.waypoints[-1]
            self.area.deliver_route(ask.uid, ask.ask, "ok", "", lla, now_s, "stand-in")
        return self.area.tick(now_s)

    def drain_events(self):
        return self.area.drain_events()


def test_the_bench_flies_a_drone_whose_route_comes_later() -> None:
    from builders import square_nfz

    from aatc.bench.sim import run_scenario

    zone = square_nfz(2500, -300, 2900, 300, "block")
    whole = scenario(
        [drone("hop", (0, 600), (1500, 600)), drone("far", (0, 0), (4500, 0))], [zone],
        time_limit=1500,
    )  # fmt: skip
    small = scenario([drone("hop", (0, 600), (1500, 600))], [zone])
    area = Area(Environment.from_scenario(small), remote_routes=True)
    whole_env = Environment.from_scenario(whole)
    run = run_scenario(whole, _Replicas(area, whole_env), local=whole_env.local)
    rep = run.report
    far = next(d for d in rep["drones"] if d["uid"] == "far")
    assert far["route_status"] == "ok" and far["route_length_m"] > 4500.0
    assert rep["drones_reached"] == 2 and rep["nfz_intrusions"] == 0
    types = [e["type"] for e in run.events if e.get("uid") == "far"]
    assert types.index("route_pending") < types.index("route") < types.index("land")


def _rows(uid: str, t: float, xy: tuple[float, float]) -> TelemetryBatch:
    return TelemetryBatch((uid,), np.array([t]), _lla(xy)[:1], np.zeros((1, 3)))


@pytest.mark.parametrize("record_first", [True, False])
def test_a_drone_crossing_a_border_while_its_route_is_planned_is_asked_for_again(
    record_first: bool,
) -> None:
    west, east = _area(), _area()
    west.register(Registration("far", _lla((480, 0), (9000, 0)), time_s=1.0))
    assert len(west.take_route_asks()) == 1
    west.ingest(_rows("far", 1.0, (480, 0)), owned=np.array([True]))
    east.ingest(_rows("far", 1.0, (480, 0)), owned=np.array([False]))  # in east's halo
    rec = west.handover_record("far")
    assert rec["ask"] and rec["route"] is None
    if record_first:
        east.import_record(rec)
    # It drifts across the border while it holds.
    west.ingest(_rows("far", 2.0, (520, 0)), owned=np.array([False]))
    east.ingest(_rows("far", 2.0, (520, 0)), owned=np.array([True]))
    assert west.status_of("far") == DroneStatus.HALO
    if not record_first:
        assert east.status_of("far") == DroneStatus.NO_ROUTE  # hand-over pending
        east.import_record(rec)
    assert east.status_of("far") == DroneStatus.ROUTE_PENDING
    (ask,) = east.take_route_asks()
    assert np.allclose(ask.waypoints[-1, :2], _lla((9000, 0))[0, :2])
    assert east.deliver_route("far", ask.ask, "ok", "", _lla((480, 0), (9000, 0)), 2.5)
    assert east.status_of("far") == DroneStatus.ACTIVE


def test_a_pending_drone_s_record_crosses_the_wire() -> None:
    from aatc.wire.cluster import HandoverMsg

    area = _area()
    area.register(Registration("far", _lla((0, 0), (9000, 0))))
    rec = area.handover_record("far")
    (back,) = HandoverMsg.decode(HandoverMsg("a1", 5, (rec,)).encode()).records
    assert back["status"] == DroneStatus.ROUTE_PENDING and len(back["ask"]) == 2
