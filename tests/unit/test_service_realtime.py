"""The real-time clock's scheduling (``aatc.service.schedule``): which report is due a
command, for which tick; and the dev node's pull of waiting reports."""

from __future__ import annotations

import numpy as np

from aatc.nodes.service import ServiceNode
from aatc.service.schedule import RealtimeSchedule
from aatc.wire import keys


def _node() -> RealtimeSchedule:
    return RealtimeSchedule()


def _due(node: RealtimeSchedule, uid: str, arr_s: float) -> int | None:
    node.take_due()
    got = node.report(uid, arr_s)
    due = node.take_due()
    assert due.get(uid) == got  # what it answers is what the next batch takes
    return got


def test_a_1hz_drone_gets_one_command_per_report_with_consecutive_ticks_despite_jitter() -> None:
    node = _node()
    rng = np.random.default_rng(1)
    for phase in (0.02, 0.49, 0.51, 0.98):
        uid = f"d{phase}"
        arrivals = 10.0 + phase + np.arange(30) + rng.uniform(-0.3, 0.3, 30)
        ticks = [_due(node, uid, float(a)) for a in arrivals]
        assert None not in ticks
        assert np.array_equal(np.diff(ticks), np.ones(29))
        # Each tick is a whole second within a second of the report.
        assert (np.abs(np.array(ticks) - arrivals) <= 1.0).all()


def test_a_fast_reporter_is_answered_once_per_tick_period() -> None:
    node = _node()
    arrivals = 3.3 + 0.2 * np.arange(25)  # 5 Hz for 5 s
    ticks = [_due(node, "fast", float(a)) for a in arrivals]
    answered = [t for t in ticks if t is not None]
    when = arrivals[[t is not None for t in ticks]]
    # One command per tick: ticks 3..8 over these 4.8 s, never two for one tick.
    assert answered == [3, 4, 5, 6, 7, 8]
    assert (np.diff(when) > 0.5).all() and np.allclose(np.diff(when)[1:], 1.0)


def test_a_drifting_drone_is_re_anchored_not_skipped() -> None:
    node = _node()
    # Its reports come 1.02 s apart: its phase drifts through the half second.
    arrivals = 5.0 + 1.02 * np.arange(60)
    ticks = [_due(node, "slow", float(a)) for a in arrivals]
    assert None not in ticks and (np.diff(ticks) >= 1).all()


class _Ring:
    """A telemetry subscriber's ring with these samples waiting."""

    def __init__(self, samples: list) -> None:
        self.samples = list(samples)

    def try_recv(self):
        return self.samples.pop(0) if self.samples else None


class _Sample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self.payload, self._data = key, self, payload

    def to_bytes(self) -> bytes:
        return self._data


def _pulled(clock: str, waiting: list, monkeypatch) -> tuple[ServiceNode, list]:
    from collections import Counter

    node = ServiceNode.__new__(ServiceNode)  # only the pull: no Zenoh session needed
    node._clock, node.served, node.errors, node._area = clock, Counter(), Counter(), None
    node._telemetry = _Ring(waiting)
    handled: list[tuple] = []
    monkeypatch.setattr(
        node, "_take_reports", lambda items, _t: handled.extend((u, p) for u, _c, p in items)
    )
    assert node._pull_telemetry() == len(waiting)
    return node, handled


def test_of_a_drones_waiting_reports_real_time_decodes_only_the_newest(monkeypatch) -> None:
    a, b = keys.drone_telemetry("a", "gcpvj0"), keys.drone_telemetry("b", "gcpvj1")
    waiting = [_Sample(a, b"a1"), _Sample(b, b"b1"), _Sample(a, b"a2"), _Sample(a, b"a3")]
    node, handled = _pulled("realtime", waiting, monkeypatch)
    # Handled by the uid their key names, parsed once.
    assert handled == [("a", b"a3"), ("b", b"b1")]
    assert node.served["superseded"] == 2
    # Lockstep keeps every report: the bench's ingest waits for exact seqs.
    node, handled = _pulled("lockstep", waiting, monkeypatch)
    assert [p for _, p in handled] == [b"a1", b"b1", b"a2", b"a3"]
    assert node.served["superseded"] == 0


def test_a_forgotten_drone_starts_on_a_new_phase_and_nothing_of_it_is_kept() -> None:
    sched = RealtimeSchedule()
    assert sched.report("a", 10.3) == 10
    assert sched.report("a", 10.5) is None  # tick 10 answered already
    sched.forget("a")
    assert sched.sizes() == {"rt_phase": 0, "rt_due": 0}
    assert sched.report("a", 10.6) == 11  # a new first report: its own phase again
    sched.clear()
    assert sched.take_due() == {} and sched.sizes() == {"rt_phase": 0, "rt_due": 0}
