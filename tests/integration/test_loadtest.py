"""Smoke test of the real-time load test: 500 drones for 20 s against a dev node.

Bounded (about 40 s with registration); asserts that every report got its
command and no two drones lost separation; and 200 drones for 16 s with a live
zone added 6 s in (as the operator, ``--zone-at``): every drone it concerned is
steered round it or held, and none but those too near to be told flies in.
Speed is not asserted: the machine may be shared.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_500_drones_for_20_s_miss_no_command(tmp_path: Path) -> None:
    out = tmp_path / "lt"
    proc = subprocess.run(
        [sys.executable, "-m", "loadtest", "-n", "500", "--duration", "20", "--seed", "2",
         "--box-km", "6", "--out", str(out), "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "command latency" in proc.stdout and "within 1 s" in proc.stdout
    result = json.loads((out / "loadtest.json").read_text())
    s = result["summary"]
    assert s["drones"] == 500 and s["registration_failures"] == {}
    assert s["telemetry_sent"] >= 500 * 15
    assert s["missed"] == 0
    assert s["commands_answered"] == s["telemetry_sent"]
    assert s["unmatched_commands"] == 0 and not s["client_drops"]
    assert s["losses_of_separation"] == 0
    assert {"loadgen", "devnode"} <= set(s["processes"])
    # The service's cost is the dev node's CPU alone, per report sent.
    cost = s["cluster_cpu_us_per_drone_s"]
    assert cost is not None and cost > 0
    assert "service CPU per drone-second" in proc.stdout
    assert s["memory"]["drones_tracked"] == 500
    per = result["per_second"]
    assert len(per) >= 19 and sum(r["sent"] for r in per) == s["telemetry_sent"]
    assert (out / "loadtest.png").stat().st_size > 10_000


def test_a_live_zone_added_mid_flight_is_flown_round(tmp_path: Path) -> None:
    out = tmp_path / "zone"
    proc = subprocess.run(
        [sys.executable, "-m", "loadtest", "-n", "200", "--duration", "16", "--seed", "3",
         "--box-km", "4", "--zone-at", "6", "--zone-km", "1.2", "--out", str(out), "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "live zone added" in proc.stdout
    s = json.loads((out / "loadtest.json").read_text())["summary"]
    zone = s["zone"]
    assert zone["reply_error"] == "" and zone["reply_s"] > zone["sent_s"] >= 6.0
    assert zone["affected"] > 0, zone
    assert zone["commanded_round"] == zone["affected"], zone
    assert zone["intrusions"] == 0, zone
    assert s["missed"] == 0 and s["losses_of_separation"] == 0


def test_aatc_loadtest_rejects_bad_options_clearly(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "loadtest", "--drones", "0"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--drones" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "loadtest", "--keep-env"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--connect" in proc.stderr
    # A step shorter than its settling time would be judged on no report at all.
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "loadtest", "--ramp", "--ramp-step-s", "6"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--ramp-step-s" in proc.stderr, proc.stderr
    # A cluster to watch is found by its state file, named in the error when it is absent.
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "loadtest", "--watch-cluster", "nowhere"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--connect" in proc.stderr, proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "loadtest", "--connect", "tcp/127.0.0.1:9",
         "--watch-cluster", "nowhere"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "nowhere/cluster.json" in proc.stderr, proc.stderr


def test_the_message_path_benchmark_runs_every_message_through() -> None:
    # It exits with a message if any report or command failed to cross the link.
    proc = subprocess.run(
        [sys.executable, "loadtest/message_path.py", "--drones", "60", "--rounds", "2"],
        cwd=ROOT, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = dict(
        line.split(None, 1) for line in proc.stdout.splitlines()[1:] if line.startswith("  svc")
    )
    assert {"svc_ingest", "svc_tick", "svc_publish"} <= set(lines)
    assert all(float(v) > 0 for v in lines.values()), proc.stdout
    assert "one core serves" in proc.stdout
