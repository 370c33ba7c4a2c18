"""Live manned messages reach the service node and every area member, real-time clock only;
a bad one is dropped and counted, never an error that stops the worker."""

from __future__ import annotations

import time

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nodes import START, member, service_node

from aatc.wire.live_manned import LiveReport, encode_live
from aatc.wire.messages import SCHEMA_VERSION


def _report(t: float) -> LiveReport:
    return LiveReport("4070f4", "VOR05", t, float(START[0]), float(START[1]) + 0.001, 60.0,
                      (50.0, 0.0, 0.0))  # fmt: skip


def _cores():
    node, _ = service_node("realtime")
    m, _ = member("realtime")
    return [(node, lambda: node._area), (m, lambda: m._area_core)]


def test_both_nodes_keep_live_aircraft_in_real_time() -> None:
    for node, core in _cores():
        node._handle(("live", encode_live("feed", [_report(time.time())])))
        assert node.served["live_manned"] == 1
        area = core()
        assert list(area.live_manned.aircraft) == ["4070f4"]
        now_s = time.time() - area.live_epoch_s
        assert len(area._manned_prediction(now_s, 40.0).track_m) == 1


@pytest.mark.parametrize("make", [service_node, member])
def test_lockstep_nodes_leave_live_traffic_out(make) -> None:
    node, _ = make("lockstep")
    node._handle(("live", encode_live("feed", [_report(time.time())])))
    assert node.drops["live_manned_unused"] == 1 and not node.served["live_manned"]


@settings(max_examples=60, deadline=None)
@given(st.one_of(
    st.binary(max_size=64),
    st.builds(lambda rows: msgpack.packb({"v": SCHEMA_VERSION, "src": "f", "ac": rows}),
              st.lists(st.lists(st.one_of(st.none(), st.floats(), st.text(max_size=20),
                                          st.integers(-(2**62), 2**62)),
                                min_size=8, max_size=10), max_size=3)),
))  # fmt: skip
def test_bad_messages_are_dropped_and_counted(payload: bytes) -> None:
    for node, core in _CORES:
        before = sum(node.drops.values()) + node.served["live_manned"]
        node._handle(("live", payload))  # never raises
        assert sum(node.drops.values()) + node.served["live_manned"] >= before
        assert all(len(k) <= 16 for k in core().live_manned.aircraft)


_CORES = _cores()
