"""The dev node's worker: queries waiting behind each other are not starved by telemetry.

One query per round of the worker let registrations through at about 25 a
second while 10,000 drones reported (the load test's ramp never reached the
drones it asked for); a round now takes every waiting query within a budget.
"""

from __future__ import annotations

import pytest
from fuzzkit import FakeQuery
from nodes import WPS, service_node

from aatc.nodes import service
from aatc.wire import keys
from aatc.wire.messages import ErrorReply, RegisterReply, RegisterRequest


def _registrations(n: int) -> list[FakeQuery]:
    start, goal = WPS["d1"]
    return [
        FakeQuery(
            keys.drone_register(f"r{i}"),
            RegisterRequest(f"r{i}", [start, goal], 0.0).encode(),
        )
        for i in range(n)
    ]


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_round_answers_every_waiting_registration(clock: str, monkeypatch) -> None:
    node, _ = service_node(clock)
    node._next_rt_tick = float("inf")  # no batch due: nothing ends the round early
    # Eight routes planned on a busy machine can outlast the real budget; the budget's
    # own rule is the next test's.
    monkeypatch.setattr(service, "QUERY_BUDGET_S", 60.0)
    first, *rest = qs = _registrations(8)
    for q in rest:
        node._inbox.put(("q", "register", q))
    node._handle_waiting(("q", "register", first))
    assert all(q.replies for q in qs), [ErrorReply.decode(e) for q in qs for e in q.errors]
    assert [RegisterReply.decode(q.replies[0]).uid for q in qs] == [f"r{i}" for i in range(8)]
    assert node._inbox.empty()


def test_a_round_stops_at_its_budget_and_when_a_batch_is_due(monkeypatch) -> None:
    node, _ = service_node("realtime")
    node._next_rt_tick = float("inf")
    monkeypatch.setattr(service, "QUERY_BUDGET_S", 0.0)
    first, *rest = qs = _registrations(3)
    for q in rest:
        node._inbox.put(("q", "register", q))
    node._handle_waiting(("q", "register", first))
    assert [bool(q.replies) for q in qs] == [True, False, False]
    # With time to spare, a real-time batch that is due ends the round too.
    monkeypatch.setattr(service, "QUERY_BUDGET_S", 60.0)
    node._next_rt_tick = node._now()
    node._handle_waiting(node._inbox.get_nowait())
    assert [bool(q.replies) for q in qs] == [True, True, False]
    assert node._inbox.qsize() == 1
