"""The real-time clock's scheduling: which report is due a command, for which tick."""

from __future__ import annotations

import numpy as np

from aatc.nodes.service import ServiceNode


def _node() -> ServiceNode:
    # Only the scheduling state: no Zenoh session is needed to decide who is due.
    node = ServiceNode.__new__(ServiceNode)
    node._rt_phase, node._rt_label, node._rt_label_arr, node._rt_due = {}, {}, {}, {}
    return node


def _due(node: ServiceNode, uid: str, arr_s: float) -> int | None:
    node._rt_due.clear()
    node._rt_mark_due(uid, arr_s)
    return node._rt_due.get(uid)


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


def test_a_worker_behind_skips_reports_that_newer_ones_replace(monkeypatch) -> None:
    import queue
    import time
    from collections import Counter

    node = _node()
    node._inbox = queue.SimpleQueue()
    node._clock, node.served, node.errors = "realtime", Counter(), Counter()
    node._next_rt_tick = float("inf")
    node._t0 = time.monotonic()
    handled: list[tuple] = []
    monkeypatch.setattr(node, "_handle", handled.append)
    old = time.monotonic() - 2.0
    first = ("tel", "aatc/drone/a/telemetry", b"a1", old)
    assert node._rt_behind(first) and not node._rt_behind(("tel", "k", b"", time.monotonic()))
    rest = [
        ("tel", "aatc/drone/b/telemetry", b"b1", old),
        ("q", "register", "a query"),
        ("tel", "aatc/drone/a/telemetry", b"a2", old + 1.0),
    ]
    for item in rest:
        node._inbox.put(item)
    node._rt_catch_up(first)
    assert handled == rest  # a1 replaced by a2; the query keeps its place
    assert node.served["superseded"] == 1 and node._inbox.empty()
