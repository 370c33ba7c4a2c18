"""The bench's own checks, against scripted services, and a full run."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from builders import drone, scenario, square_nfz, wp

from aatc.bench.inproc import fly_inproc
from aatc.bench.report import format_table
from aatc.bench.sim import BenchConfig, run_scenario
from aatc.constants import SEPARATION_M
from aatc.service.types import (
    CommandBatch,
    CommandKind,
    IngestReport,
    Registration,
    RegistrationResult,
    TelemetryBatch,
)


class ScriptedService:
    """Commands every drone a fixed velocity (or nothing); records what it hears."""

    def __init__(
        self, velocity: dict[str, tuple[float, float, float]] | None, kind=CommandKind.VELOCITY
    ):
        self.velocity = velocity
        self.kind = kind
        self.heard: list[tuple[float, str]] = []
        self._fresh: list[str] = []

    def register(self, reg: Registration) -> RegistrationResult:
        return RegistrationResult(reg.uid, True, "ok", "", reg.waypoints, 1000.0)

    def ingest(self, batch: TelemetryBatch) -> IngestReport:
        self._fresh = list(batch.uids)
        self.heard += [(float(t), u) for t, u in zip(batch.time_s, batch.uids, strict=True)]
        return IngestReport(len(batch))

    def tick(self, now_s: float) -> CommandBatch:
        if self.velocity is None:
            return CommandBatch.empty(now_s)
        uids = tuple(self._fresh)
        n = len(uids)
        vel = np.array([self.velocity.get(u, (0.0, 0.0, 0.0)) for u in uids], float).reshape(n, 3)
        nan = np.full((n, 3), np.nan)
        return CommandBatch(
            now_s, uids, np.full(n, self.kind, np.int8), vel, nan, np.zeros(n, int), ("",) * n
        )

    def drain_events(self) -> list[dict[str, Any]]:
        return []


def test_head_on_without_avoidance_is_a_loss_of_separation() -> None:
    sc = scenario([drone("a", (0, 0), (400, 0)), drone("b", (200, 0), (-200, 0))], time_limit=100)
    svc = ScriptedService({"a": (5.0, 0, 0), "b": (-5.0, 0, 0)})
    rep = run_scenario(sc, svc).report
    assert rep["losses_of_separation"] == 1 and rep["drones_dead"] == 2
    a, b = rep["drones"]
    assert a["dead_reason"] == "separation" and a["dead_with"] == "b" and b["dead_with"] == "a"
    assert a["min_separation_m"] < SEPARATION_M
    # They close at up to 10 m/s from 200 m apart: death near t = 20 s, not at a tick boundary
    assert 18.0 < a["flight_time_s"] < 23.0


def test_parallel_drones_at_eleven_metres_are_fine() -> None:
    sc = scenario([drone("a", (0, 0), (400, 0)), drone("b", (0, 11), (400, 11))], time_limit=30)
    rep = run_scenario(sc, ScriptedService({"a": (5.0, 0, 0), "b": (5.0, 0, 0)})).report
    assert rep["losses_of_separation"] == 0
    assert abs(rep["drones"][0]["min_separation_m"] - 11.0) < 1e-6


def test_entering_an_nfz_is_an_intrusion_and_kills_the_drone() -> None:
    """As in 2017: a drone that enters a zone is dead (reason ``nfz``, the zone named)."""
    sc = scenario(
        [drone("a", (0, 0), (1000, 0)), drone("b", (0, 200), (1000, 200))],
        [square_nfz(200, -50, 300, 50, "box")],
        time_limit=60,
    )
    run = run_scenario(sc, ScriptedService({"a": (5.0, 0, 0), "b": (5.0, 0, 0)}))
    rep = run.report
    assert rep["nfz_intrusions"] == 1 and rep["drones_dead"] == 1
    a, b = rep["drones"]
    assert a["nfz_intrusions"] == 1 and a["state"] == "dead" and not a["reached"]
    assert a["dead_reason"] == "nfz" and a["dead_with"] == "box"
    # Its body (1 m) touches the zone at x = 199 m, 5 m/s from x = 0: about t = 40 s, at the
    # sub-step, not at the tick, and it flies no further.
    assert 38.0 < a["flight_time_s"] < 42.0
    assert a["distance_m"] == pytest.approx(199.0, abs=1.0)
    kinds = [e["type"] for e in run.events if e.get("uid") == "a"]
    assert kinds.index("nfz_intrusion") < kinds.index("dead")
    # The other drone, clear of the zone, flies on to the end.
    assert b["state"] != "dead" and b["nfz_intrusions"] == 0 and b["dead_reason"] is None


def test_a_hovering_drone_is_stuck_after_the_timeout() -> None:
    sc = scenario([drone("a", (0, 0), (1000, 0))], time_limit=300, settings={"stuckTimeoutS": 30})
    rep = run_scenario(sc, ScriptedService({"a": (0.0, 0, 0)})).report
    assert rep["drones_stuck"] == 1
    assert 29 <= rep["drones"][0]["flight_time_s"] <= 31


def test_no_command_counts_as_missed_and_the_drone_hovers() -> None:
    sc = scenario([drone("a", (0, 0), (1000, 0))], time_limit=10)
    rep = run_scenario(sc, ScriptedService(None)).report
    assert rep["missed_commands"] == 10
    assert rep["drones"][0]["distance_m"] == 0.0


def test_rogue_move_and_silence_actions() -> None:
    target = wp(0, 200)
    sc = scenario(
        [
            drone(
                "r",
                (0, 0),
                (1000, 0),
                actions=[{"action": "move", "target": target, "startTime": 1, "ttl": 60}],
            ),
            drone(
                "q",
                (0, 500),
                (1000, 500),
                actions=[{"action": "silence", "startTime": 3, "ttl": 5}],
            ),
        ],
        time_limit=60,
    )
    svc = ScriptedService({"r": (5.0, 0, 0), "q": (5.0, 0, 0)})
    run = run_scenario(sc, svc)
    r = run.log["frames"][-1]["drones"][0]
    # r ignored its eastward commands and hovers at its move target.
    assert abs(r[0] - target["lng"]) < 1e-6 and abs(r[1] - target["lat"]) < 1e-6
    heard_q = sorted(t for t, u in svc.heard if u == "q")
    assert 3.0 not in heard_q and 7.0 not in heard_q and 2.0 in heard_q and 8.0 in heard_q
    kinds = [e["type"] for e in run.events]
    assert {"move_start", "silence_start", "silence_end"} <= set(kinds)


def test_small_scenario_end_to_end_with_the_real_service() -> None:
    sc = scenario(
        [
            drone("a", (0, 0), (1000, 0)),
            drone("b", (1000, 40), (0, 40)),
            drone("c", (500, -400), (500, 400), start=20),
        ],
        [square_nfz(400, -120, 600, -60, "box")],
        time_limit=600,
    )
    run = fly_inproc(sc)
    rep = run.report
    assert rep["losses_of_separation"] == 0 and rep["nfz_intrusions"] == 0
    assert rep["drones_landed"] == 3 and rep["drones_reached"] == 3
    straight = {"a": 1000.0, "b": 1000.0, "c": 800.0}
    for d in rep["drones"]:
        assert d["min_separation_m"] >= SEPARATION_M
        assert 0.8 < d["path_efficiency"] <= 1.01
        assert d["energy_j"] > 0 and d["distance_m"] >= 0.99 * straight[d["uid"]]
    log = run.log
    assert len(log["frames"]) == rep["duration_s"] + 1
    assert [d["uid"] for d in log["drones"]] == ["a", "b", "c"]
    assert all(len(f["drones"]) == 3 for f in log["frames"])


def test_bench_without_frames_gives_the_same_report() -> None:
    sc = scenario([drone("a", (0, 0), (300, 0)), drone("b", (300, 5), (0, 5))], time_limit=300)
    with_frames = fly_inproc(sc).report
    without = fly_inproc(sc, config=BenchConfig(record_frames=False)).report
    for r in (with_frames, without):
        r.pop("wall_time_s")
    assert with_frames == without


def test_a_region_scenarios_report_states_its_frames_scale_distortion() -> None:
    drones = [drone("a", (0, 0), (200, 0)), drone("b", (200, 30), (0, 30))]
    plain = fly_inproc(scenario(drones, time_limit=200)).report
    assert "frame" not in plain  # a 40 km scenario's report is as it always was
    sc = scenario(drones, time_limit=200, settings={"region": True})
    rep = fly_inproc(sc).report
    assert rep["drones_reached"] == 2
    frame = rep["frame"]
    assert frame["projection"] == "utm" and frame["utm_zone"] == "30N"
    assert 0 < frame["extent_m"][0] < 250 and frame["extent_m"][1] < 50
    # Central London is 2.87 degrees east of zone 30's central meridian: k about 1.0000.
    assert frame["scale_factor_min"] <= frame["scale_factor_max"]
    k = frame["scale_factor_max"]
    assert frame["max_scale_distortion"] == pytest.approx(abs(k - 1.0), rel=1e-2, abs=1e-9)
    assert frame["max_scale_distortion"] < 1e-4
    assert "frame: UTM 30N" in format_table(rep)
    assert {k: v for k, v in rep.items() if k not in ("frame", "wall_time_s", "name")} == {
        k: v for k, v in plain.items() if k not in ("wall_time_s", "name")
    }
