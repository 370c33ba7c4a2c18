"""The service's CPU per drone-second: the figure that compares the dev node and a cluster."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aatc.loadgen.cpu import ClusterStateError, cluster_processes, service_cpu_us_per_drone_s
from aatc.loadgen.engine import ramp_sustained
from aatc.loadgen.report import format_summary


def _sec(t: int, sent: int, **cpu_pct: float) -> dict:
    return {
        "t": t,
        "sent": sent,
        "procs": {k: {"cpu_pct": v, "rss_mb": 1.0} for k, v in cpu_pct.items()},
    }


def test_the_service_is_every_watched_process_but_the_generator_s_own() -> None:
    # 1,000 reports in a second; two frontends at 25 % and a backend at 10 % of a core are
    # 600,000 us of CPU: 600 us per drone-second.  The generator's 80 % is not the service's.
    secs = [
        _sec(t, 1000, fe1=25.0, fe2=25.0, a1=10.0, loadgen=80.0, registrar=40.0) for t in range(5)
    ]
    assert service_cpu_us_per_drone_s(secs) == 600.0
    # The dev node alone, at half the drones' cost: the same unit.
    assert service_cpu_us_per_drone_s([_sec(0, 2000, devnode=60.0, loadgen=90.0)]) == 300.0


def test_the_median_over_a_window_and_seconds_that_say_nothing_left_out() -> None:
    secs = [_sec(t, 100, devnode=float(t)) for t in range(10)]  # t % of a core: 100 t us
    secs.append(_sec(10, 0, devnode=50.0))  # nothing sent: no cost to divide
    secs.append(_sec(11, 100, loadgen=50.0))  # no service process sampled
    assert service_cpu_us_per_drone_s(secs, 2, 5) == 300.0  # seconds 2, 3, 4
    assert service_cpu_us_per_drone_s(secs) == 450.0  # median of 0..900
    assert service_cpu_us_per_drone_s(secs, 10, 12) is None
    assert service_cpu_us_per_drone_s([]) is None


def test_ramp_sustained_is_the_largest_passing_step() -> None:
    steps = [
        {"drones": 2000, "ok": True},
        {"drones": 4000, "ok": True},
        {"drones": 6000, "ok": False},
    ]
    assert ramp_sustained(steps) == 4000
    assert ramp_sustained([{"drones": 2000, "ok": False}]) == 0
    assert ramp_sustained([]) == 0


def test_a_cluster_s_processes_come_from_its_state_file(tmp_path: Path) -> None:
    state = [{"name": "router-1", "role": "router", "argv": [], "pid": 11},
             {"name": "a1-a", "role": "backend", "argv": [], "pid": 12}]  # fmt: skip
    (tmp_path / "cluster.json").write_text(json.dumps(state))
    assert cluster_processes(tmp_path) == {"router-1": 11, "a1-a": 12}
    with pytest.raises(ClusterStateError, match="no cluster state"):
        cluster_processes(tmp_path / "nowhere")
    (tmp_path / "cluster.json").write_text("{not json")
    with pytest.raises(ClusterStateError, match="not a cluster state file"):
        cluster_processes(tmp_path)
    (tmp_path / "cluster.json").write_text(json.dumps([{"name": "loadgen", "pid": 3}]))
    with pytest.raises(ClusterStateError, match="generator"):
        cluster_processes(tmp_path)


def test_the_summary_says_the_service_s_cost_and_the_ramp_s() -> None:
    summary = {
        "service": "s", "missions": "m", "drones": 10, "duration_s": 3, "registration_s": 1,
        "registrations_per_s": 10, "telemetry_sent": 30, "commands_received": 30,
        "p50_ms": 1, "p95_ms": 1, "p99_ms": 1, "max_ms": 1, "within_1s": 1.0, "late": 0,
        "missed": 0, "losses_of_separation": 0, "min_separation_m": 50, "landed": 0,
        "renewed": 0, "svc_compute_ms_per_s_median": 1, "svc_batch_mean_ms_median": 1,
        "svc_batch_max_ms": 1, "loop_lag_max_ms": 1,
        "processes": {"loadgen": {"cpu_pct_median": 50, "cpu_pct_max": 60, "rss_mb_max": 9},
                      "fe-1": {"cpu_pct_median": 20, "cpu_pct_max": 30, "rss_mb_max": 9}},
        "cluster_cpu_us_per_drone_s": 271.5,
        "ramp_steps": [{"drones": 4000, "flying": 3900, "ok": True, "cpu_us_per_drone_s": 268.0},
                       {"drones": 6000, "flying": 5800, "ok": False, "within_1s": 0.94}],
        "ramp_verdict": {"drones": 6000, "ok": False, "within_1s": 0.94},
    }  # fmt: skip
    text = format_summary({"summary": summary})
    assert "service CPU per drone-second  271.5 us" in text and "1 process: fe-1)" in text
    assert "sustained 4,000 drones (3,900 flying; service 268 us CPU per drone-second)" in text
