"""The service core: registration, telemetry validation, commands per tick."""

from __future__ import annotations

import numpy as np
import pytest
from builders import drone, scenario, square_nfz, wp

from aatc.planning import PlanStatus
from aatc.service.area import Area, DroneStatus
from aatc.service.environment import Environment
from aatc.service.types import CommandKind, Registration, TelemetryBatch


def _area(sc) -> Area:
    return Area(Environment.from_scenario(sc))


def _lla(x: float, y: float, alt: float = 60.0) -> tuple[float, float, float]:
    p = wp(x, y, alt)
    return (p["lng"], p["lat"], p["alt"])


def _register(area: Area, uid: str, *pts: tuple[float, float], t: float = 1.0):
    return area.register(Registration(uid, np.array([_lla(*p) for p in pts]), t))


def _report(area: Area, uid: str, x: float, y: float, t: float, vel=(0.0, 0.0, 0.0)):
    return area.ingest(TelemetryBatch.single(uid, t, _lla(x, y), vel))


@pytest.fixture()
def boxed():
    # A box between x=400..600, y=-100..100; drones fly from x=0 to x=1000.
    return scenario(
        [drone("a", (0, 0), (1000, 0)), drone("b", (0, 300), (1000, 300))],
        [square_nfz(400, -100, 600, 100, "box")],
    )


def test_registration_plans_a_route_around_the_nfz(boxed) -> None:
    area = _area(boxed)
    res = _register(area, "a", (0, 0), (1000, 0))
    assert res.routed and res.status == "ok"
    route = area.route_of("a")
    assert route is not None and route.is_goal[-1] and not route.is_goal[0]
    assert route.length_m > 1000.0  # it must go around the box
    assert area.env.grid.segments_clear(route.points_m[:-1, :2], route.points_m[1:, :2]).all()
    xy = area.env.frame.to_local(res.route[:, 0], res.route[:, 1])[:, :2]
    assert np.allclose(xy, route.points_m[:, :2], atol=0.01)


def test_bad_and_duplicate_registrations_change_nothing(boxed) -> None:
    area = _area(boxed)
    assert _register(area, "a", (0, 0), (1000, 0)).routed
    dup = _register(area, "a", (0, 0), (1000, 0))
    assert not dup.accepted and "already registered" in dup.message
    bad = area.register(Registration("c", np.array([[np.nan, 51.5, 60], [0.0, 51.5, 60]])))
    assert not bad.accepted and "finite" in bad.message
    short = area.register(Registration("d", np.array([[0.0, 51.5, 60]])))
    assert not short.accepted and "K >= 2" in short.message
    with pytest.raises(KeyError):
        area.status_of("c")


def test_unreachable_goal_gets_hold_with_a_reason() -> None:
    ring = square_nfz(400, -200, 800, 200, "ring")
    hole = [
        [p["lng"], p["lat"]]
        for p in (wp(500, -100), wp(700, -100), wp(700, 100), wp(500, 100), wp(500, -100))
    ]
    ring["geometry"]["coordinates"].append(hole)
    sc = scenario([drone("a", (0, 0), (600, 0))], [ring])
    area = _area(sc)
    res = _register(area, "a", (0, 0), (600, 0))
    assert res.accepted and not res.routed
    assert res.status == PlanStatus.UNREACHABLE.value
    assert area.status_of("a") == DroneStatus.NO_ROUTE
    _report(area, "a", 0, 0, 1.0)
    cmds = area.tick(1.0)
    assert cmds.uids == ("a",) and cmds.kind[0] == CommandKind.HOLD
    assert "no route" in cmds.reason[0]


def test_bad_telemetry_is_refused_and_leaves_state_alone(boxed) -> None:
    def run(with_noise: bool):
        area = _area(boxed)
        _register(area, "a", (0, 0), (1000, 0))
        _register(area, "b", (0, 300), (1000, 300))
        rejected = []
        for t in (1.0, 2.0, 3.0):
            x = 5.0 * (t - 1)
            batch = TelemetryBatch(
                ("a", "b"), np.array([t, t]), np.array([_lla(x, 0), _lla(x, 300)]), np.zeros((2, 3))
            )
            area.ingest(batch)
            if with_noise:
                for bad in (
                    TelemetryBatch.single("ghost", t, _lla(0, 0), (0, 0, 0)),
                    TelemetryBatch.single("a", t, (np.nan, 51.5, 60.0), (0, 0, 0)),
                    TelemetryBatch.single("a", t, _lla(0, 0), (np.inf, 0, 0)),
                    TelemetryBatch.single("b", t - 0.5, _lla(50, 50), (0, 0, 0)),
                    TelemetryBatch.single("a", t, (0.0, 95.0, 60.0), (0, 0, 0)),
                ):
                    rep = area.ingest(bad)
                    assert rep.accepted == 0 and len(rep.rejected) == 1
                    rejected.append(rep.rejected[0])
            cmds = area.tick(t)
        return cmds, rejected

    clean, _ = run(False)
    noisy, rejected = run(True)
    assert clean.uids == noisy.uids
    assert np.array_equal(clean.vel_enu_mps, noisy.vel_enu_mps)
    reasons = " | ".join(r for _, r in rejected)
    for word in ("unknown uid", "non-finite", "out-of-order", "out of range"):
        assert word in reasons


def test_commands_only_for_fresh_drones_and_land_at_the_goal() -> None:
    sc = scenario([drone("a", (0, 0), (30, 0)), drone("b", (0, 300), (500, 300))])
    area = _area(sc)
    _register(area, "a", (0, 0), (30, 0))
    _register(area, "b", (0, 300), (500, 300))
    _report(area, "a", 0, 0, 1.0)
    cmds = area.tick(1.0)
    assert cmds.uids == ("a",)  # b has not reported: no command
    assert cmds.kind[0] == CommandKind.VELOCITY and cmds.vel_enu_mps[0, 0] > 4.9
    _report(area, "a", 29.5, 0, 2.0)
    cmds = area.tick(2.0)
    assert cmds.kind[0] == CommandKind.LAND
    assert area.status_of("a") == DroneStatus.LANDED


def test_silent_drone_stays_an_obstacle_at_its_dead_reckoned_position() -> None:
    sc = scenario([drone("a", (0, 0), (1000, 0)), drone("s", (300, -200), (300, 800))])
    area = _area(sc)
    _register(area, "a", (0, 0), (1000, 0))
    _register(area, "s", (300, -200), (300, 800))
    # s reports once, flying north at 5 m/s, then goes silent.
    area.ingest(TelemetryBatch.single("s", 1.0, _lla(100, -30), (0.0, 0.0, 0.0)))
    _report(area, "a", 60, 0, 1.0)
    area.tick(1.0)
    for t in (2.0, 3.0, 4.0, 5.0):
        _report(area, "a", 60 + 0 * t, 0, t)
        cmds = area.tick(t)
    assert cmds.uids == ("a",)  # no command for the silent drone
    # a's command is bent away from where s must be; compare with s forgotten.
    lonely = _area(sc)
    _register(lonely, "a", (0, 0), (1000, 0))
    _report(lonely, "a", 60, 0, 5.0)
    alone = lonely.tick(5.0)
    assert abs(cmds.vel_enu_mps[0, 1] - alone.vel_enu_mps[0, 1]) > 0.05
    # After lost_after_s the silent drone is forgotten.
    t = 5.0 + area.config.lost_after_s + 1
    _report(area, "a", 60, 0, t)
    area.tick(t)
    assert area.status_of("s") == DroneStatus.LOST


def test_a_drone_flying_against_its_commands_is_flagged_rogue() -> None:
    sc = scenario([drone("r", (0, 0), (1000, 0))])
    area = _area(sc)
    _register(area, "r", (0, 0), (1000, 0))
    _report(area, "r", 0, 0, 1.0)
    area.tick(1.0)  # commanded east
    for t in (2.0, 3.0, 4.0):
        _report(area, "r", -5 * (t - 1), 0, t, vel=(-5.0, 0.0, 0.0))  # flies west
        area.tick(t)
    assert area.is_rogue("r")
    kinds = [e["type"] for e in area.drain_events()]
    assert "rogue" in kinds


def test_forgetting_frees_the_rows_of_landed_and_lost_drones_and_keeps_the_others() -> None:
    sc = scenario([drone("a", (0, 0), (30, 0)), drone("b", (0, 300), (900, 300))])
    area = _area(sc)
    _register(area, "a", (0, 0), (30, 0))
    _register(area, "b", (0, 300), (900, 300))
    _register(area, "c", (0, 600), (900, 600))  # registered, never heard from
    _report(area, "a", 0, 0, 1.0)
    _report(area, "b", 0, 300, 1.0, vel=(5.0, 0.0, 0.0))
    area.tick(1.0)
    _report(area, "a", 29.5, 0, 2.0)
    _report(area, "b", 5, 300, 2.0, vel=(5.0, 0.0, 0.0))
    before = area.tick(2.0)
    assert area.status_of("a") == DroneStatus.LANDED
    b_route = area.route_of("b")
    # Only the landed drone goes; the flying one and the waiting one stay as they were.
    assert area.forget(["a", "b", "c", "nobody"]) == 1
    assert len(area) == 2
    with pytest.raises(KeyError):
        area.status_of("a")
    assert area.status_of("b") == DroneStatus.ACTIVE and area.route_of("b") is b_route
    assert area.status_of("c") == DroneStatus.REGISTERED
    # b is commanded exactly as an area that never knew a: its state moved with its row.
    _report(area, "b", 10, 300, 3.0, vel=(5.0, 0.0, 0.0))
    after = area.tick(3.0)
    fresh = _area(sc)
    _register(fresh, "b", (0, 300), (900, 300))
    for t, x in ((1.0, 0), (2.0, 5), (3.0, 10)):
        _report(fresh, "b", x, 300, t, vel=(5.0, 0.0, 0.0))
        ref = fresh.tick(t)
    assert after.uids == ref.uids == ("b",)
    np.testing.assert_allclose(after.vel_enu_mps, ref.vel_enu_mps)
    assert set(before.uids) == {"a", "b"}
    # The freed row is reused: a drone registering again gets a row, nothing grows.
    cap = len(area._pos)
    _register(area, "a", (0, 0), (30, 0))
    assert len(area) == 3 and len(area._pos) == cap


def test_the_flat_routes_follow_every_change_of_route_without_a_rebuild_each(boxed) -> None:
    from aatc.service.area import Route

    area = _area(boxed)
    uids = [f"r{i}" for i in range(12)]
    for i, uid in enumerate(uids):
        assert _register(area, uid, (0, 40 * i - 300), (1000, 40 * i - 300)).accepted
    area._ensure_flat()
    rng = np.random.default_rng(3)
    rebuilds = 0
    for step in range(300):
        row = int(rng.integers(len(uids)))
        k = int(rng.integers(2, 9))
        pts = rng.normal(size=(k, 3)) * 100
        goal = np.zeros(k, bool)
        goal[-1] = True
        route = None if step % 17 == 0 else Route(pts, goal, rng.random(k), pts + 1000)
        was_dirty = area._flat_dirty
        area._set_route(row, route)
        rebuilds += (not was_dirty) and area._flat_dirty
        area._ensure_flat()
        # Every row reads exactly its own route out of the flat arrays.
        for r, rt in enumerate(area._routes):
            a, n = area._flat_start[r], area._flat_len[r]
            if rt is None:
                assert n == 0
                continue
            assert n == len(rt.points_m)
            assert np.array_equal(area._flat_pts[a : a + n], rt.points_m)
            assert np.array_equal(area._flat_lla[a : a + n], rt.points_lla)
            assert np.array_equal(area._flat_goal[a : a + n], rt.is_goal)
            assert np.array_equal(area._flat_rem[a : a + n], rt.goal_rem_m)
    # Dead points are reclaimed now and then, not after every change.
    assert 1 <= rebuilds <= 30
    # A row allocated since (a halo drone, no route yet) reads as having none.
    row = area._allocate("newcomer")
    area._ensure_flat()
    assert area._flat_len[row] == 0
