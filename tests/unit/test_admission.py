"""Load shedding (``aatc.service.admission``) and the held drones of ``Area.tick(hold=...)``."""

from __future__ import annotations

import numpy as np
import pytest
from builders import drone, scenario, wp

from aatc.service.admission import LoadGovernor, LoadLimits, newest
from aatc.service.area import OVERLOAD_REASON, Area
from aatc.service.environment import Environment
from aatc.service.types import CommandKind, Registration, TelemetryBatch


def _loaded(gov: LoadGovernor, share: float, seconds: int, start_s: float = 0.0) -> float:
    """Feed ``seconds`` whole seconds of work at ``share`` of wall time; the last time."""
    t = start_s
    if gov._since_s is None:
        gov.update(t)
    for _ in range(seconds):
        gov.note(share * 1.0)
        t += 1.0
        gov.update(t)
    return t


def test_a_light_load_admits_and_holds_nobody() -> None:
    gov = LoadGovernor()
    _loaded(gov, 0.3, 5)
    assert gov.share == pytest.approx(0.3, abs=0.02)
    assert gov.refusal() is None
    assert gov.hold_fraction == 0.0


def test_above_the_admission_share_new_drones_are_refused_with_a_retry_after() -> None:
    gov = LoadGovernor(LoadLimits(admit_share=0.6, hold_share=0.9, retry_after_s=7.0))
    _loaded(gov, 0.75, 12)
    refusal = gov.refusal()
    assert refusal is not None
    why, retry_s = refusal
    assert retry_s == 7.0
    assert "75 %" in why and "below 60 %" in why and "retry in 7 s" in why
    assert gov.hold_fraction == 0.0  # between the two shares: refuse, hold nobody


def test_above_the_hold_share_the_held_share_grows_to_its_cap_then_shrinks_when_load_falls() -> (
    None
):
    lim = LoadLimits(admit_share=0.6, hold_share=0.8, hold_step=0.1, max_hold_fraction=0.3)
    gov = LoadGovernor(lim)
    t = _loaded(gov, 0.95, 3)
    first = gov.hold_fraction
    assert first > 0.0
    t = _loaded(gov, 0.95, 10, t)
    assert gov.hold_fraction == pytest.approx(0.3)  # capped: the oldest keep flying
    assert gov.refusal() is not None
    # Load between the shares: the held stay held (no oscillation), still refusing.
    t = _loaded(gov, 0.7, 10, t)
    assert gov.hold_fraction == pytest.approx(0.3)
    # Load well down: released step by step, then admitting again.
    t = _loaded(gov, 0.2, 1, t)
    assert 0.0 < gov.hold_fraction < 0.3
    assert gov.refusal() is not None  # some still held: no new drones yet
    _loaded(gov, 0.2, 10, t)
    assert gov.hold_fraction == 0.0
    assert gov.refusal() is None


def test_the_load_is_folded_in_whole_seconds_only() -> None:
    gov = LoadGovernor(LoadLimits(smoothing=1.0))
    assert not gov.update(10.0)  # the first call only starts the clock
    gov.note(0.4)
    assert not gov.update(10.5)
    gov.note(0.4)
    assert gov.update(11.0)
    assert gov.share == pytest.approx(0.8)
    gov.note(5.0)  # more work than wall time (several threads): capped at the whole
    assert gov.update(12.0)
    assert gov.share == 1.0


@pytest.mark.parametrize(
    ("field", "value"),
    [("admit_share", 0.0), ("hold_share", 1.5), ("smoothing", -0.1), ("retry_after_s", 0.0)],
)
def test_bad_limits_are_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        LoadLimits(**{field: value})


def test_the_hold_share_may_not_be_below_the_admission_share() -> None:
    with pytest.raises(ValueError, match="hold_share"):
        LoadLimits(admit_share=0.8, hold_share=0.7)


def test_newest_picks_the_highest_admission_numbers() -> None:
    order = np.array([5, 1, 9, 3, 7, 2, 8, 4, 6, 0])
    held = newest(order, 0.3)
    assert set(order[held]) == {9, 8, 7}
    assert newest(order, 0.0).sum() == 0
    assert newest(order, 0.01).sum() == 1  # any share holds at least one
    assert newest(order, 1.0).all()
    assert newest(np.zeros(0, int), 0.5).shape == (0,)


# --- Area.tick(hold=...) -------------------------------------------------------------


def _lla(x: float, y: float, alt: float = 60.0) -> tuple[float, float, float]:
    p = wp(x, y, alt)
    return (p["lng"], p["lat"], p["alt"])


def _area_with(uids: list[str]) -> Area:
    area = Area(Environment.from_scenario(scenario([drone("a", (0, 0), (2000, 0))], [])))
    for i, uid in enumerate(uids):
        y = 200.0 * i
        area.register(Registration(uid, np.array([_lla(0, y), _lla(1500, y)]), 0.0))
        area.ingest(TelemetryBatch.single(uid, 1.0, _lla(0, y), (0.0, 0.0, 0.0)))
    return area


def test_held_drones_are_told_to_hold_with_the_overload_reason_and_the_rest_fly() -> None:
    area = _area_with(["old", "mid", "new"])
    cmds = area.tick(1.0, hold=["new", "nobody"])
    got = {u: (int(k), r) for u, k, r in zip(cmds.uids, cmds.kind, cmds.reason, strict=True)}
    assert got["new"] == (int(CommandKind.HOLD), OVERLOAD_REASON)
    for uid in ("old", "mid"):
        assert got[uid][0] == int(CommandKind.VELOCITY)
    i = cmds.uids.index("new")
    assert np.all(cmds.vel_enu_mps[i] == 0.0)
    # Released: steered again on the next tick, its route progress unchanged.
    area.ingest(TelemetryBatch.single("new", 2.0, _lla(0, 400), (0.0, 0.0, 0.0)))
    again = area.tick(2.0, uids=["new"])
    assert again.uids == ("new",) and int(again.kind[0]) == int(CommandKind.VELOCITY)
    assert int(again.waypoint_index[0]) == int(cmds.waypoint_index[i])


def test_a_held_drone_still_repels_its_neighbour() -> None:
    def command_of_flier(hold: list[str]) -> np.ndarray:
        area = Area(Environment.from_scenario(scenario([drone("a", (0, 0), (2000, 0))], [])))
        area.register(Registration("flier", np.array([_lla(0, 0), _lla(1000, 0)]), 0.0))
        area.register(Registration("held", np.array([_lla(25, 5), _lla(25, 1000)]), 0.0))
        area.ingest(TelemetryBatch.single("flier", 1.0, _lla(0, 0), (5.0, 0.0, 0.0)))
        area.ingest(TelemetryBatch.single("held", 1.0, _lla(25, 5), (0.0, 0.0, 0.0)))
        cmds = area.tick(1.0, hold=hold)
        return cmds.vel_enu_mps[cmds.uids.index("flier")]

    # The held drone sits just ahead of the flier's path: the flier's command bends away
    # from it exactly as when the other drone is steered (obstacles are the same).
    held = command_of_flier(["held"])
    free = command_of_flier([])
    assert np.allclose(held, free)
    assert held[1] < -0.05  # pushed south, away from the drone at y = +5


def test_drones_admitted_and_not_flying_yet_count_against_the_capacity() -> None:
    gov = LoadGovernor(LoadLimits(admit_share=0.6, smoothing=1.0, min_sample=10))
    gov.update(0.0)
    # 1,000 drones commanded in a second at 30 % of the worker: 2,000 fit below 60 %.
    gov.note(0.3, commanded=1000)
    gov.update(1.0, waiting=0)
    assert gov.reporting == 1000 and gov.room == 1000
    assert gov.refusal() is None
    gov.admitted(999)
    assert gov.refusal() is None
    gov.admitted()
    refusal = gov.refusal()  # a burst: refused before any of them flies
    assert refusal is not None and "not flying yet" in refusal[0]
    # Next second, the 1,000 admitted are not reporting yet: still no room.
    gov.note(0.3, commanded=1000)
    gov.update(2.0, waiting=1000)
    assert gov.room == 0 and gov.refusal() is not None


def test_with_too_few_drones_to_measure_a_cost_the_share_alone_decides() -> None:
    gov = LoadGovernor(LoadLimits(admit_share=0.6, smoothing=1.0, min_sample=10))
    gov.update(0.0)
    gov.note(0.1, commanded=3)
    gov.update(1.0)
    assert gov.room is None and gov.refusal() is None
    gov.admitted(10_000)  # nothing to measure a cost by: no limit from the count
    assert gov.refusal() is None
    gov.note(0.9, commanded=3)  # but a worker this busy refuses whatever it serves
    gov.update(2.0)
    assert gov.room == 0 and gov.refusal() is not None


def test_reports_queued_on_the_way_shed_load_even_while_the_worker_idles() -> None:
    lim = LoadLimits(smoothing=1.0, admit_delay_s=0.25, hold_delay_s=0.5, hold_step=0.1)
    gov = LoadGovernor(lim)
    gov.update(0.0)
    delays = np.full(100, 0.02)
    gov.note(0.1, commanded=100, delays_s=delays)
    gov.update(1.0)
    assert gov.delay_s == pytest.approx(0.02) and gov.refusal() is None
    # A few drones with wrong clocks (their reports look 3 s late) move nothing.
    gov.note(0.1, commanded=100, delays_s=np.r_[np.full(90, 0.02), np.full(10, 3.0)])
    gov.update(2.0)
    assert gov.delay_s == pytest.approx(0.02) and gov.refusal() is None
    # Most reports waited 0.4 s on the way: over the admission limit.
    gov.note(0.1, commanded=100, delays_s=np.r_[np.full(40, 0.02), np.full(60, 0.4)])
    gov.update(2.5 + 0.5)
    refusal = gov.refusal()
    assert refusal is not None and "400 ms on the way" in refusal[0]
    assert gov.hold_fraction == 0.0
    gov.note(0.1, commanded=100, delays_s=np.full(100, 0.8))
    gov.update(4.0)
    assert gov.hold_fraction == pytest.approx(0.1)  # past the hold limit: the newest held
    gov.note(0.1, commanded=100, delays_s=np.full(100, 0.01))
    gov.update(5.0)
    assert gov.hold_fraction == 0.0  # fast again: released
    gov.update(6.0)  # a second with no report keeps the last delay
    assert gov.delay_s == pytest.approx(0.01)


def test_the_gate_gives_each_reports_delay_beyond_its_drones_fastest() -> None:
    from aatc.nodes.gate import TelemetryGate
    from aatc.wire.guard import DroneGuard

    gate = TelemetryGate(DroneGuard(), "test", delays=True)
    assert gate.admit_register("d", 0.0, limit=False) is None and gate.track("d", 0.0)
    # Drone clock t, arrival now: the first came 0.1 s after t, the next 0.05 s (fastest),
    # the last 0.35 s: 0.3 s later than the fastest.
    for t, now in ((1.0, 1.1), (2.0, 2.05), (3.0, 3.35)):
        assert gate.accept("d", t, now, check_time=True) is None
    got = gate.take_delays()
    assert np.allclose(got, [0.0, 0.0, 0.3])
    assert len(gate.take_delays()) == 0
    plain = TelemetryGate(DroneGuard(), "test")
    assert plain.admit_register("d", 0.0, limit=False) is None and plain.track("d", 0.0)
    plain.accept("d", 1.0, 1.1, check_time=True)
    assert len(plain.take_delays()) == 0  # not kept unless asked for


def test_admissions_hold_the_newest_and_count_those_not_reporting_yet() -> None:
    from aatc.service.admission import Admissions

    gov = LoadGovernor()
    book = Admissions(gov)
    for uid in ("a", "b", "c", "d"):
        book.admit(uid)
    book.admit("e", waiting=False)  # handed over: it flies already
    assert len(book) == 5 and book.waiting == 4 and "e" in book
    book.reported(["a", "b"])
    assert book.waiting == 2
    assert set(book.newest_share(0.4)) == {"d", "e"}
    book.admit("a")  # a landed drone on its next flight is the newest again
    assert "a" in set(book.newest_share(0.2)) and book.waiting == 3
    book.forget("a")
    assert "a" not in book and book.waiting == 2
    assert book.newest_share(0.0) == ()
    book.clear()
    assert len(book) == 0 and book.waiting == 0 and book.newest_share(0.5) == ()
