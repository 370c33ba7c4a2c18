"""The load test's live zone judge (``aatc.loadgen.geofence.ZoneProbe``): who a new zone
concerns, when each was steered round it, and who flew in.  Pure: drones as arrays."""

from __future__ import annotations

import numpy as np
import shapely

from aatc.loadgen.geofence import ZoneProbe

#: 200 m x 200 m round (0, 0).
ZONE = shapely.box(-100.0, -100.0, 100.0, 100.0)


def _probe() -> tuple[ZoneProbe, np.ndarray]:
    probe = ZoneProbe(ZONE)
    pos = np.array([[-500.0, 0.0, 60.0], [-500.0, 400.0, 60.0], [0.0, 0.0, 60.0]])
    wps = np.array([[500.0, 0.0, 60.0], [500.0, 400.0, 60.0], [500.0, 0.0, 60.0]])
    probe.arm(10.0, pos, np.array([True, True, True]), wps)
    return probe, pos


def test_only_a_drone_outside_whose_leg_crosses_the_zone_is_affected() -> None:
    probe, _ = _probe()
    res = probe.result()
    # 0 flies through it; 1 passes 300 m north; 2 is inside (not steered round: led out).
    assert res["affected"] == 1 and res["commanded_round"] == 0
    assert res["answer_p50_ms"] is None


def test_a_drone_is_commanded_round_it_once_its_waypoint_moves_off_the_zone() -> None:
    probe, pos = _probe()
    # Same waypoint: not yet.
    probe.commands(10.5, np.array([0]), np.array([[500.0, 0.0, 60.0]]), pos[[0]])
    # A new waypoint whose leg still crosses the zone: not yet either.
    probe.commands(11.0, np.array([0]), np.array([[400.0, -10.0, 60.0]]), pos[[0]])
    # A corner north of it: steered round, 1.8 s after the zone was sent.
    probe.commands(11.8, np.array([0]), np.array([[0.0, 200.0, 60.0]]), pos[[0]])
    probe.commands(12.5, np.array([0]), np.array([[0.0, 300.0, 60.0]]), pos[[0]])  # kept
    res = probe.result(within_s=2.0)
    assert res["commanded_round"] == 1 and res["commanded_within"] == 1
    assert res["answer_p50_ms"] == 1800.0 and res["answer_max_ms"] == 1800.0
    assert probe.result(within_s=1.0)["commanded_within"] == 0


def test_intrusions_count_drones_that_were_outside_and_flew_in() -> None:
    probe, pos = _probe()
    later = pos.copy()
    later[1] = (0.0, 50.0, 60.0)  # drone 1 wanders in
    probe.check(later, np.array([True, True, True]))
    probe.check(later, np.array([True, True, True]))  # counted once
    res = probe.result()
    assert res["intrusions"] == 1  # drone 2 was inside already: not an intrusion
    assert res["intrusions_from_near"] == 0


def test_an_intrusion_by_a_drone_too_near_to_be_answered_is_counted_apart() -> None:
    probe = ZoneProbe(ZONE, near_m=20.0)
    pos = np.array([[-110.0, 0.0, 60.0], [-500.0, 0.0, 60.0]])  # 10 m and 400 m out
    probe.arm(0.0, pos, np.array([True, True]), np.array([[500.0, 0.0, 60.0]] * 2))
    probe.check(np.array([[-95.0, 0.0, 60.0], [-95.0, 10.0, 60.0]]), np.array([True, True]))
    res = probe.result()
    assert (res["intrusions"], res["intrusions_from_near"]) == (1, 1)


def test_a_drone_held_short_of_the_zone_counts_as_answered() -> None:
    """Its goal in the zone, a drone has no way round: HOLD where it is answers too."""
    probe, pos = _probe()
    nan = np.full((1, 3), np.nan)
    probe.commands(10.4, np.array([0]), nan, pos[[0]], np.array([True]))
    res = probe.result()
    assert res["commanded_round"] == 1 and res["of_them_held"] == 1
    assert res["answer_max_ms"] == 400.0
