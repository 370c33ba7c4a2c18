"""The load generator's pure parts: ledger, physics, separation, missions, phases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aatc.constants import MAX_ACCEL_MPS2
from aatc.loadgen.engine import _van_der_corput
from aatc.loadgen.ledger import RING, Ledger, percentiles_ms
from aatc.loadgen.missions import MissionError, RandomCityMissions, ScenarioMissions, suite_zones
from aatc.loadgen.sim import DroneSim, SeparationMonitor
from aatc.service.types import CommandKind

ROOT = Path(__file__).resolve().parents[2]


def _stats(ledger: Ledger) -> dict[int, tuple[int, int, int, int]]:
    return {s: (v.sent, v.received, v.late, v.missed) for s, v in ledger.seconds.items()}


def test_ledger_maps_commands_to_reports_by_tick() -> None:
    led = Ledger(2)
    led.sent(np.array([0, 1]), 100.0, 0)
    led.received(np.array([0, 1]), np.array([100.05, 100.2]), np.array([3.0, 7.0]))
    led.sent(np.array([0, 1]), 101.0, 1)
    # Drone 0's answer to its second report is 1.3 s late: it arrives after the
    # third report was sent, and its tick (4) still says which report it answers.
    led.sent(np.array([1]), 102.0, 2)
    led.received(np.array([1, 1]), np.array([101.1, 102.1]), np.array([8.0, 9.0]))
    led.sent(np.array([0]), 102.0, 2)
    led.received(np.array([0]), np.array([102.3]), np.array([4.0]))
    led.close_all()
    assert _stats(led) == {0: (2, 2, 0, 0), 1: (2, 2, 1, 0), 2: (2, 1, 0, 1)}
    lat = np.sort(np.concatenate([led.seconds[s].latencies() for s in (0, 1, 2)]))
    assert np.allclose(lat, [0.05, 0.1, 0.1, 0.2, 1.3])
    assert led.unmatched == 0


def test_ledger_counts_a_report_missed_when_its_slot_comes_round_again() -> None:
    led = Ledger(1)
    led.sent(np.array([0]), 0.0, 0)
    led.received(np.array([0]), np.array([0.1]), np.array([1.0]))
    for k in range(1, RING + 2):  # the service goes quiet
        led.sent(np.array([0]), float(k), k)
    assert led.seconds[1].missed == 1 and led.seconds[2].missed == 0
    # A duplicate command for a report already answered is unmatched, not a latency.
    led.received(np.array([0]), np.array([RING + 1.05]), np.array([RING + 2.0]))
    led.received(np.array([0]), np.array([RING + 1.06]), np.array([RING + 2.0]))
    assert led.unmatched == 1
    assert percentiles_ms(np.zeros(0))["p99_ms"] is None


def test_physics_limits_acceleration_keeps_link_loss_and_lands() -> None:
    sim = DroneSim(np.zeros((2, 3)))
    sim.airborne[:] = True
    sim.take_commands(
        np.array([0, 1]),
        np.array([CommandKind.VELOCITY, CommandKind.VELOCITY], np.int8),
        np.array([[9.0, 0.0, 0.0], [0.0, 5.0, 0.0]]),
        0.0,
    )
    for k in range(10):
        sim.step(0.1, 0.1 * (k + 1))
    # 1 s at 2 m/s^2 from rest; the 9 m/s command is capped at 5 m/s.
    assert np.allclose(np.linalg.norm(sim.vel_mps, axis=1), MAX_ACCEL_MPS2 * 1.0)
    for k in range(40):  # no new command: after 2 s it brakes to a hover
        sim.step(0.1, 1.0 + 0.1 * (k + 1))
    assert np.allclose(sim.vel_mps, 0.0)
    land = sim.take_commands(
        np.array([1]), np.array([CommandKind.LAND], np.int8), np.zeros((1, 3)), 5.0
    )
    assert land.tolist() == [1] and not sim.airborne[1] and sim.airborne[0]


def test_separation_sees_a_pass_between_two_checks_and_counts_it_once() -> None:
    mon = SeparationMonitor()
    air = np.ones(3, bool)
    # Two drones pass head-on 4 m apart; the checks fall 20 m before and after.
    a0, b0 = np.array([-10.0, 0.0, 50.0]), np.array([10.0, 4.0, 50.0])
    far = np.array([500.0, 500.0, 50.0])
    assert mon.check(np.vstack([a0, b0, far]), air) == 0
    a1, b1 = a0 + [20.0, 0, 0], b0 - [20.0, 0, 0]
    assert mon.check(np.vstack([a1, b1, far]), air) == 1
    assert mon.min_distance_m == pytest.approx(4.0)
    assert mon.check(np.vstack([a1, b1, far]), air) == 1 - 1  # still close: not counted again
    apart = np.vstack([a1 + [50.0, 0, 0], b1, far])
    mon.check(apart, air)
    assert mon.losses == 1
    # Landed drones are out of the airspace.
    assert mon.check(np.vstack([far, far + 1, far - 1]), np.array([True, False, False])) == 0


def test_random_missions_are_clear_spread_and_reproducible() -> None:
    zones = suite_zones(ROOT / "scenarios")
    assert zones
    a = RandomCityMissions(zones, seed=3, half_width_m=4000.0)
    b = RandomCityMissions(zones, seed=3, half_width_m=4000.0)
    ma, mb = a.missions(300), b.missions(300)
    assert all(np.array_equal(x, y) for x, y in zip(ma, mb, strict=True))
    start = np.array([m[0] for m in ma])
    goal = np.array([m[-1] for m in ma])
    sxy, gxy = a.frame.xy(start[:, 0], start[:, 1]), a.frame.xy(goal[:, 0], goal[:, 1])
    trip = np.linalg.norm(gxy - sxy, axis=1)
    assert (trip >= a.min_trip_m - 1e-6).all() and (trip <= a.max_trip_m + 1e-6).all()
    from scipy.spatial import cKDTree

    assert not cKDTree(sxy).query_pairs(a.spacing_m - 1e-6)
    assert not cKDTree(gxy).query_pairs(a.spacing_m - 1e-6)
    margin = a._env.settings.nfz_margin_m + a.clearance_m
    assert (a._env.grid.distance_to_nfz(sxy) >= margin).all()
    assert (a._env.grid.distance_to_nfz(gxy) >= margin).all()
    nxt = a.renew(0, ma[0][-1])
    assert np.array_equal(nxt[0], ma[0][-1]) and len(nxt) == 2
    with pytest.raises(MissionError, match="cannot place"):
        RandomCityMissions(zones, seed=1, half_width_m=200.0).missions(500)


def test_scenario_missions_fly_a_files_drones_and_back() -> None:
    src = ScenarioMissions(str(ROOT / "scenarios" / "demo.json"))
    ms = src.missions(2)
    assert len(ms) == 2 and ms[0].shape[1] == 3
    back = src.renew(0, ms[0][-1])
    assert np.allclose(back[-1], ms[0][0])
    with pytest.raises(MissionError, match="drones"):
        src.missions(10_000)
    assert src.environment()["noFlyZones"]


def test_phases_spread_evenly_for_any_number_of_drones() -> None:
    for n in (7, 100, 1000, 1500):
        ph = _van_der_corput(n)
        assert len(np.unique(ph)) == n and ((ph >= 0) & (ph < 1)).all()
        counts = np.histogram(ph, bins=10, range=(0, 1))[0]
        assert counts.max() - counts.min() <= max(2, n // 50)
    assert np.array_equal(_van_der_corput(5, 10), _van_der_corput(15)[10:])


def test_ledger_with_the_service_clock_anchors_a_late_first_command_on_its_report() -> None:
    # Service clock = local time - 100 s.  The first report (service time 3.2, tick 3)
    # is answered only after the second was sent: without the clock that first
    # command would be taken for the second report's, and every later one too.
    for offset, late, unmatched in ((100.0, 1, 0), (None, 0, 1)):
        led = Ledger(1, service_offset_s=offset)
        led.sent(np.array([0]), 103.2, 0)
        led.sent(np.array([0]), 104.2, 1)
        led.received(np.array([0]), np.array([104.5]), np.array([3.0]))
        led.received(np.array([0]), np.array([104.6]), np.array([4.0]))
        led.finish_second(0)
        led.close_all()
        assert led.seconds[0].late == late and led.unmatched == unmatched
        assert led.seconds[0].missed == unmatched  # without the clock: report 0 looks missed
        assert sum(len(led.seconds[s].latencies()) for s in led.seconds) == 2 - unmatched


def test_a_ramp_step_is_judged_from_when_its_drones_are_registered() -> None:
    from aatc.loadgen.engine import LoadConfig, _ramp_step
    from aatc.loadgen.ledger import SecondStats

    cfg = LoadConfig(ramp=True, ramp_step_s=20.0, settle_s=5.0)
    ledger = Ledger(0)
    for s in range(0, 60):  # 100 reports a second, all answered in time
        ledger.seconds[s] = SecondStats(sent=100, received=100, latencies_s=[0.1] * 100)
    flying = {s: 90 + (s % 3) for s in range(60)}
    # Registrations of the step (it began at 10 s) still out: no verdict within its time...
    assert _ramp_step(cfg, ledger, 10.0, None, 29.0, 100, flying) is None
    # ... and behind after it, however well the others were served.
    late = _ramp_step(cfg, ledger, 10.0, None, 31.0, 100, flying)
    assert late is not None and not late["ok"] and "registrations" in late["why"]
    assert "busy" not in late["why"] and "registrations_busy" not in late
    # A service at capacity refused some as busy: the verdict says so.
    full = _ramp_step(cfg, ledger, 10.0, None, 31.0, 100, flying, busy=37)
    assert not full["ok"] and full["registrations_busy"] == 37
    assert "refused 37 as busy: at capacity" in full["why"]
    # Registered at 16 s: judged 20 s on, over the seconds after it settled.
    assert _ramp_step(cfg, ledger, 10.0, 16.0, 35.0, 100, flying) is None
    v = _ramp_step(cfg, ledger, 10.0, 16.0, 36.0, 100, flying)
    assert v is not None and v["ok"] and "why" not in v
    assert (v["from_s"], v["to_s"], v["sent"], v["within_1s"]) == (21, 35, 1400, 1.0)
    assert v["drones"] == 100 and v["flying"] == 90  # the fewest that reported in a second
    # Late answers fail it.
    ledger.seconds[30] = SecondStats(sent=100, received=100, late=10, latencies_s=[1.5] * 100)
    assert not _ramp_step(cfg, ledger, 10.0, 16.0, 36.0, 100, flying)["ok"]
