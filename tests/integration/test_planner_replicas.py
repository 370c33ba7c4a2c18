"""Planner replicas over Zenoh: separate processes sharing one store; kill one, another answers.

A router process, two ``aatc planner`` processes on one precomputed store (small patches so
that the test is quick), and a client: a long-range route comes back from one replica with
its patches; after that replica is SIGKILLed, the next query is answered by the other one,
with the same route.  A malformed request gets an error reply naming the field.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from zenoh_proc import ROOT, Serve

from aatc.client import connect
from aatc.client.core import ServiceError, ServiceUnavailableError
from aatc.client.planner import request_route
from aatc.planning.nfzset import synthetic_nfz
from aatc.planning.patches import PatchParams
from aatc.planning.precompute import precompute
from aatc.wire import keys
from aatc.wire.messages import pack

PARAMS = PatchParams(precision=5, spacing_m=500.0)
BBOX = (-0.20, 51.45, -0.05, 51.52)
START = (-0.19, 51.46)
GOAL = (-0.06, 51.51)
MID = (-0.1198, 51.497, 120.0)  # clear of the zones: a goal on the way


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("store")
    zones = synthetic_nfz(BBOX, zones=15, seed=3, keep_clear=[START, GOAL])
    res = precompute(str(d), BBOX, zones, PARAMS, workers=1, progress=None)
    assert res.computed == res.total > 0
    return d


def _planner(router: Serve, store: Path, name: str) -> Serve:
    return Serve(
        command=[sys.executable, "-m", "aatc.cli", "planner", "--connect", router.endpoint,
                 "--store", str(store), "--node", name],
        ready="ready",
    )  # fmt: skip


def _route(client, mode: str = "patches"):
    wps = [(*START, 50.0), (*GOAL, 80.0)]
    # A replica that has just died may still be in the router's table for a moment: retry
    # (bounded) until a live one answers.
    deadline = time.monotonic() + 20.0
    while True:
        try:
            return request_route(client, wps, mode=mode, timeout_s=10.0)
        except ServiceUnavailableError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def test_two_replicas_one_dies_the_other_answers(store: Path) -> None:
    router_cmd = [sys.executable, "-m", "aatc.nodes.router", "--listen", "{endpoint}"]
    with Serve(command=router_cmd, ready="listening") as router:
        p1 = _planner(router, store, "planner-a")
        p2 = _planner(router, store, "planner-b")
        procs = {"planner-a": p1, "planner-b": p2}
        try:
            with connect([router.endpoint]) as client:
                first = _route(client)
                assert first.status == "ok", first.message
                assert first.node in procs
                assert len(first.patches) >= 3
                assert first.method == "patches"
                assert first.route.shape[1] == 3
                assert first.route[0, 2] == pytest.approx(50.0)
                assert first.route[-1, 2] == pytest.approx(80.0)
                assert np.allclose(first.route[0, :2], START)
                assert np.allclose(first.route[-1, :2], GOAL)
                procs[first.node].signal(signal.SIGKILL)
                procs[first.node].proc.wait(10)
                second = _route(client)
                assert second.status == "ok", second.message
                assert second.node != first.node
                assert second.length_m == pytest.approx(first.length_m, rel=1e-9)
                assert second.patches == first.patches
                # Bad input: an error reply naming the field, and the replica keeps serving.
                bad = pack({"v": 2, "wps": [[0.0, 51.0, 1.0], [0.0, 95.0, 1.0]]})
                with pytest.raises(ServiceError, match=r"route\.wps\[1\]\[1\]"):
                    client.query(keys.PLANNER_ROUTE, bad, 10.0)
                assert _route(client, mode="auto").status == "ok"
                # Several legs: the route passes each goal at its altitude.
                mid = MID
                legs = request_route(client, [(*START, 50.0), mid, (*GOAL, 80.0)], uid="d7")
                assert legs.status == "ok", legs.message
                at = np.flatnonzero(np.all(np.isclose(legs.route[:, :2], mid[:2]), axis=1))
                assert len(at) == 1 and legs.route[at[0], 2] == pytest.approx(120.0)
                assert np.all(np.diff(legs.route[: at[0] + 1, 2]) >= 0)
                assert legs.length_m > second.length_m
        finally:
            p1.stop()
            p2.stop()


def test_planner_without_store_is_a_clear_error(tmp_path: Path) -> None:
    import subprocess

    out = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "planner", "--store", str(tmp_path / "none")],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    assert "no patch store here" in out.stderr


def test_a_replica_without_a_store_refuses_with_a_reason() -> None:
    router_cmd = [sys.executable, "-m", "aatc.nodes.router", "--listen", "{endpoint}"]
    with Serve(command=router_cmd, ready="listening") as router:
        cmd = [sys.executable, "-m", "aatc.cli", "planner", "--connect", router.endpoint,
               "--node", "planner-bare"]  # fmt: skip
        with Serve(command=cmd, ready="ready"), connect([router.endpoint]) as client:
            deadline = time.monotonic() + 20.0
            while True:
                try:
                    request_route(client, [(*START, 50.0), (*GOAL, 50.0)], timeout_s=10.0)
                except ServiceUnavailableError:
                    assert time.monotonic() < deadline
                    time.sleep(0.2)
                    continue
                except ServiceError as exc:
                    assert exc.code == "no_store"
                    assert "planner-bare has no patch store" in exc.message
                    break
                raise AssertionError("a replica without a store answered a route")
