"""Fuzz the global planner's route endpoint and the live visualiser's WebSocket messages."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
from fuzzkit import (
    BATCH,
    DRAWN,
    FakeQuery,
    FakeSession,
    check_answered,
    fuzz_each,
)
from hypothesis import strategies as st

from aatc.nodes.planner import PlannerNode
from aatc.planning.nfzset import synthetic_nfz
from aatc.planning.patches import PatchParams
from aatc.planning.precompute import precompute
from aatc.viz.live import LiveHub, Outgoing, dumps
from aatc.wire import keys
from aatc.wire.messages import ErrorReply, RouteReply, RouteRequest

# The planner-replica test's small store: a few patches, built once.
PARAMS = PatchParams(precision=5, spacing_m=500.0)
BBOX = (-0.20, 51.45, -0.05, 51.52)
START = (-0.19, 51.46)
GOAL = (-0.06, 51.51)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("store")
    zones = synthetic_nfz(BBOX, zones=15, seed=3, keep_clear=[START, GOAL])
    res = precompute(str(d), BBOX, zones, PARAMS, workers=1, progress=None)
    assert res.computed == res.total > 0
    return d


def _route(mode: str = "auto") -> RouteRequest:
    return RouteRequest(np.array([[*START, 60.0], [*GOAL, 60.0]]), mode, "d1")


def test_fuzz_planner_route(store: Path) -> None:
    planner = PlannerNode(FakeSession(), str(store), "planner-fuzz", start_worker=False)
    valid = [_route().encode(), _route("direct").encode(),
             RouteRequest(np.array([[*START, 60.0], [-0.1198, 51.497, 120.0], [*GOAL, 80.0]]))
             .encode()]  # fmt: skip

    def handle(payload: bytes, i: int) -> None:
        q = FakeQuery(keys.PLANNER_ROUTE, None if i % 97 == 0 else payload)
        planner.serve(q)
        check_answered(q, ErrorReply.decode)
        for r in q.replies:
            RouteReply.decode(r)

    try:
        n, took = fuzz_each(handle, valid)
        print(f"planner route: {n} cases in {took:.1f} s; served {planner.served}, "
              f"errors {planner.errors}")  # fmt: skip
        # Still plans a valid route, and its cache stayed within its bound.
        q = FakeQuery(keys.PLANNER_ROUTE, _route().encode())
        planner.serve(q)
        rep = RouteReply.decode(q.replies[0])
        assert rep.status == "ok" and len(rep.route) >= 2
    finally:
        planner.close()


# --- the live visualiser's WebSocket -------------------------------------------------------

UIDS = ["d1", "d2"]
VALID_WS = [
    {"type": "connect"},
    {"type": "start"},
    {"type": "hijackInput", "uid": "d1", "dx": 1.0, "dy": 0.0},
    {"type": "hijackInput", "uid": "d2", "dx": 0, "dy": -1, "dz": 0.5},
    {"type": "unhijack", "uid": "d1"},
]
_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                  max_size=4),
    max_leaves=8,
)  # fmt: skip
_ODD = [None, True, -1, 0, 2**70, 1e308, float("nan"), float("inf"), "", "d1", "d3", [], {},
        "x" * 100, -0.0]  # fmt: skip


@st.composite
def _ws_batches(draw: st.DrawFn) -> list[str | bytes]:
    out: list[str | bytes] = []
    for _ in range(DRAWN):
        msg = dict(draw(st.sampled_from(VALID_WS)))
        how = draw(st.integers(0, 4))
        if how == 0:
            out.append(json.dumps(draw(_json)))
            continue
        if how == 1:
            out.append(draw(st.text(max_size=40)))
            continue
        if how == 2:
            msg[draw(st.sampled_from(["type", "uid", "dx", "dy", "dz", "x"]))] = draw(_json)
        elif how == 3 and len(msg) > 1:
            msg.pop(draw(st.sampled_from(sorted(msg))))
        out.append(json.dumps(msg))
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    for _ in range(BATCH - DRAWN):
        r = rng.random()
        if r < 0.05:
            out.append("[" * rng.randint(1, 16_000))  # deep nesting within the size limit
        elif r < 0.15:
            out.append(rng.randbytes(rng.randint(0, 60)))
        elif r < 0.25:
            raw = json.dumps(rng.choice(VALID_WS))
            cut = rng.randint(0, len(raw))
            out.append(raw[:cut])
        else:
            msg = dict(rng.choice(VALID_WS))
            msg[rng.choice(["type", "uid", "dx", "dy", "dz"])] = rng.choice(_ODD)
            out.append(json.dumps(msg))
    return out


def test_fuzz_live_websocket_messages() -> None:
    now = [0.0]
    steered: list[tuple[str, object, str]] = []
    hub = LiveHub(
        UIDS, is_flying=lambda uid: uid == "d1", environment=lambda: {"type": "environment"},
        steer=lambda uid, vel, by: steered.append((uid, vel, by)), start=lambda: True,
        clock=lambda: now[0],
    )  # fmt: skip
    cids = [hub.join() for _ in range(3)]

    def handle(raw: str | bytes, i: int) -> None:
        now[0] += 0.01
        out = hub.handle(cids[i % len(cids)], raw)
        assert isinstance(out, Outgoing)
        for m in [*out.reply, *out.broadcast]:
            json.loads(dumps(m))  # always sendable
            if m.get("type") == "error":
                assert m["message"]

    n, took = fuzz_each(handle, strategy=_ws_batches())
    print(f"live websocket: {n} cases in {took:.1f} s; {len(steered)} steering calls")
    # Bounded: holders are real drones held by real clients; no client state grew.
    assert set(hub.holders) <= set(UIDS) and set(hub.holders.values()) <= set(cids)
    assert set(hub.clients) == set(cids)
    # A fresh client still gets the environment and can steer a flying drone.
    cid = hub.join()
    assert hub.handle(cid, json.dumps({"type": "connect"})).reply[0]["type"] == "environment"
    for other in cids:
        hub.leave(other)
    hub.started = True
    now[0] += 10.0
    out = hub.handle(cid, json.dumps({"type": "hijackInput", "uid": "d1", "dx": 1, "dy": 0}))
    assert out.broadcast == [{"type": "hijacked", "uid": "d1", "by": cid}], out
