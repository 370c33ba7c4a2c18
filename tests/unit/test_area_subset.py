"""``Area.tick(now, uids=...)``: commanding a subset, the rest still obstacles."""

from __future__ import annotations

import numpy as np
from builders import drone, scenario, wp

from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.types import Registration, TelemetryBatch


def _lla(x: float, y: float, alt: float = 60.0) -> tuple[float, float, float]:
    p = wp(x, y, alt)
    return (p["lng"], p["lat"], p["alt"])


def _area() -> Area:
    sc = scenario([drone("a", (0, 0), (2000, 0)), drone("b", (0, 300), (2000, 300))], [])
    return Area(Environment.from_scenario(sc))


def _fly(area: Area, uid: str, x: float, y: float, gx: float, gy: float) -> None:
    area.register(Registration(uid, np.array([_lla(x, y), _lla(gx, gy)]), 0.0))


def _report(area: Area, uid: str, x: float, y: float, t: float, vel=(0.0, 0.0, 0.0)) -> None:
    area.ingest(TelemetryBatch.single(uid, t, _lla(x, y), vel))


def test_only_the_drones_named_are_commanded_and_all_of_them_equals_a_full_tick() -> None:
    a, b = _area(), _area()
    for area in (a, b):
        _fly(area, "east", 0, 0, 1000, 0)
        _fly(area, "north", 0, 300, 0, 1300)
        _report(area, "east", 0, 0, 1.0)
        _report(area, "north", 0, 300, 1.0)
    some = a.tick(1.0, uids=["north", "nobody"])
    assert some.uids == ("north",)
    full, named = b.tick(2.0), a.tick(2.0, uids=["east", "north"])
    assert set(full.uids) == set(named.uids) == {"east", "north"}
    order = [named.uids.index(u) for u in full.uids]
    assert np.allclose(full.vel_enu_mps, named.vel_enu_mps[order])
    assert a.tick(2.0, uids=[]).uids == ()


def test_a_drone_not_named_still_repels_at_its_position_extrapolated_to_now() -> None:
    def east_command(mover_at: tuple[float, float], mover_t: float) -> np.ndarray:
        area = _area()
        _fly(area, "east", 0, 0, 1000, 0)
        _fly(area, "mover", 30, -40, 30, 1000)
        _report(area, "mover", *mover_at, mover_t, vel=(0.0, 5.0, 0.0))
        _report(area, "east", 0, 0, 1.85)
        return area.tick(1.9, uids=["east"]).vel_enu_mps[0]

    alone = _area()
    _fly(alone, "east", 0, 0, 1000, 0)
    _report(alone, "east", 0, 0, 1.85)
    free = alone.tick(1.9, uids=["east"]).vel_enu_mps[0]
    # The mover reported 0.9 s ago at y=-40, flying north at 5 m/s: it counts
    # where it is now, 4.5 m further north, exactly as if it had just said so.
    old = east_command((30, -40), 1.0)
    fresh = east_command((30, -35.5), 1.9)
    assert np.allclose(old, fresh, atol=1e-6)
    assert np.linalg.norm(old - free) > 0.05  # and it does push east aside
    assert not np.allclose(old, east_command((30, -40), 1.9), atol=1e-3)


def test_rogue_detection_advances_only_for_the_drones_commanded() -> None:
    area = _area()
    _fly(area, "r", 0, 0, 1000, 0)
    _fly(area, "q", 0, 300, 1000, 300)
    _report(area, "r", 0, 0, 1.0)
    _report(area, "q", 0, 300, 1.0)
    area.tick(1.0)  # both commanded east
    for t in (2.0, 3.0, 4.0):
        # r flies west against its command; q obeys but is never named.
        _report(area, "r", -5 * (t - 1), 0, t, vel=(-5.0, 0.0, 0.0))
        _report(area, "q", 5 * (t - 1), 300, t, vel=(-5.0, 0.0, 0.0))
        area.tick(t, uids=["r"])
    assert area.is_rogue("r")
    assert not area.is_rogue("q")  # never commanded again, so never judged


def test_status_counts_by_name() -> None:
    area = _area()
    _fly(area, "a", 0, 0, 1000, 0)
    _fly(area, "b", 0, 300, 1000, 300)
    _report(area, "a", 0, 0, 1.0)
    assert area.status_counts(("a", "b")) == {"active": 1, "registered": 1}
    assert area.status_counts(()) == {}
