"""A frontend's admission by its areas' load reports (``AreaLoad``): no Zenoh needed."""

from __future__ import annotations

import threading
import time
from collections import Counter

import pytest

from aatc.nodes.frontend import LOAD_FRESH_S, Frontend
from aatc.wire.cluster import AreaLoad
from aatc.wire.messages import WireError


class _Table:
    areas = ("a1", "a2")


def _frontend(live_frontends: int) -> Frontend:
    fe = Frontend.__new__(Frontend)
    fe.node_id, fe.table, fe._clock = "fe-1", _Table(), "realtime"
    fe.drops = Counter()
    fe._view_lock = threading.Lock()
    fe._frontends = {f"fe-{i + 1}" for i in range(live_frontends)}
    fe._area_load, fe._area_room = {}, {}
    return fe


def _report(fe: Frontend, area: str = "a1", room: int = -1, refuse: str | None = None) -> None:
    fe._on_area_load(AreaLoad(area, f"{area}-a", 1, 0.5, 0, room, refuse, 5.0).encode())


def test_each_live_frontend_admits_its_share_of_an_areas_room_then_refuses() -> None:
    fe = _frontend(live_frontends=2)
    _report(fe, room=5)  # 5 drones of room, 2 frontends: this one may admit 2
    fe._check_area_load("d1", "a1")
    fe._check_area_load("d2", "a1")
    with pytest.raises(WireError) as exc:
        fe._check_area_load("d3", "a1")
    assert exc.value.code == "busy" and exc.value.retry_s == 5.0
    assert "'d3'" in exc.value.message and "area a1" in exc.value.message
    fe._check_area_load("d3", "a2")  # another area: no report, no limit
    _report(fe, room=-1)  # too few drones to know a cost: no limit from the count
    for i in range(100):
        fe._check_area_load(f"e{i}", "a1")


def test_an_area_that_says_no_is_refused_until_its_report_is_stale() -> None:
    fe = _frontend(live_frontends=1)
    _report(fe, room=100, refuse="the service is at capacity: retry in 5 s")
    with pytest.raises(WireError, match="at capacity"):
        fe._check_area_load("d1", "a1")
    msg, _ = fe._area_load["a1"]
    fe._area_load["a1"] = (msg, time.monotonic() - LOAD_FRESH_S - 0.1)  # its active went quiet
    fe._check_area_load("d1", "a1")  # failover, not load, decides now
    fe._clock = "lockstep"  # the bench waits for every tick: never shed
    fe._area_load["a1"] = (msg, time.monotonic())
    fe._check_area_load("d2", "a1")


def test_a_bad_or_unknown_area_load_report_is_dropped_and_counted() -> None:
    fe = _frontend(live_frontends=1)
    fe._on_area_load(b"\x81\xa1v\x02")
    assert fe.drops["invalid"] == 1
    _report(fe, area="nowhere")
    assert fe.drops["unknown_area"] == 1 and "nowhere" not in fe._area_load
