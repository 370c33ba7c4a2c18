"""The scenario suite's conflicts are real, and the ``aatc run`` command.

The engine's acceptance test (every scenario flies with zero losses of separation and
zero NFZ intrusions, every reachable drone lands, the unreachable goal is reported) is
``test_zenoh_service.py::test_the_suite_flies_safely_in_process_and_the_same_over_zenoh``:
it flies each scenario once in process for both checks (``acceptance.py``).  Here: with
the reactive layer's obstacle terms off, every conflict scenario loses separation.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import BenchConfig
from aatc.reactive.constants import APFConstants
from aatc.scenario.io import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SUITE = sorted((ROOT / "scenarios").glob("*.json"))
#: Scenarios whose point is not a conflict between aircraft.
NO_CONFLICT = {"unreachable_goal.json"}
#: Every obstacle term off: drones fly their routes blind to each other.
BLIND = APFConstants(
    repulsion=0.0, safe_distance_m=0.0, influence_m=0.01, circulation=0.0,
    manned_repulsion=0.0, manned_safe_distance_m=0.0, manned_influence_m=0.01,
)  # fmt: skip


def test_the_suite_is_large_enough() -> None:
    assert len(SUITE) >= 12


@pytest.mark.parametrize(
    "path", [p for p in SUITE if p.name not in NO_CONFLICT], ids=lambda p: p.stem
)
def test_the_conflicts_are_real(path: Path) -> None:
    rep = fly_inproc(load_scenario(path), BLIND, BenchConfig(record_frames=False)).report
    assert rep["losses_of_separation"] >= 1


def _aatc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "aatc.cli", *args], cwd=cwd, capture_output=True, text=True
    )


def test_cli_run_writes_report_and_event_log(tmp_path: Path) -> None:
    proc = _aatc("run", str(ROOT / "scenarios" / "demo.json"), "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "efficiency" in proc.stdout and "losses of separation 0" in proc.stdout
    report = json.loads((tmp_path / "report.json").read_text())
    sc = report["scenarios"][0]
    for key in (
        "name", "losses_of_separation", "nfz_intrusions", "drones_landed", "drones_dead",
        "drones_stuck", "mean_path_efficiency", "drones",
    ):  # fmt: skip
        assert key in sc
    for key in (
        "uid", "reached", "dead_reason", "flight_time_s", "distance_m", "route_length_m",
        "energy_j", "min_separation_m",
    ):  # fmt: skip
        assert key in sc["drones"][0]
    assert sc["drones_landed"] == sc["drones_total"]
    log = json.loads((tmp_path / "events.json").read_text())
    assert log["scenarios"][0]["frames"] and log["scenarios"][0]["events"]


def test_cli_run_of_several_scenarios_makes_one_log(tmp_path: Path) -> None:
    files = [str(ROOT / "scenarios" / n) for n in ("head_on.json", "crossing.json")]
    proc = _aatc("run", *files, "--out", str(tmp_path), "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    log = json.loads((tmp_path / "events.json").read_text())
    assert [s["name"] for s in log["scenarios"]] == [load_scenario(f).name for f in files]


def test_cli_exits_1_when_a_drone_dies(tmp_path: Path) -> None:
    blind = tmp_path / "blind.json"
    blind.write_text(json.dumps(BLIND.to_dict()))
    head_on = str(ROOT / "scenarios" / "head_on.json")
    proc = _aatc("run", head_on, "--constants", str(blind), "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 1
    assert "separation" in proc.stdout


def test_cli_bad_input_is_a_clear_error_not_a_traceback(tmp_path: Path) -> None:
    doc = json.loads((ROOT / "scenarios" / "head_on.json").read_text())
    doc["drones"][1]["waypoints"][0]["lat"] = "north"
    doc["drones"][0]["speedy"] = True
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    for cmd in ("run", "validate"):
        proc = (
            _aatc(cmd, str(bad), "--out", str(tmp_path), cwd=tmp_path)
            if cmd == "run"
            else _aatc(cmd, str(bad), cwd=tmp_path)
        )
        out = proc.stdout + proc.stderr
        assert proc.returncode == 2, out
        assert "Traceback" not in out
        assert "drones[1].waypoints[0].lat" in out and "speedy" in out and "bad.json" in out
    constants = tmp_path / "c.json"
    constants.write_text('{"repulsion": -3}')
    proc = _aatc(
        "run", str(ROOT / "scenarios" / "head_on.json"), "--constants", str(constants), cwd=tmp_path
    )
    assert proc.returncode == 2 and "repulsion" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_an_unexpected_unreachable_goal_exits_3_naming_the_drone(tmp_path: Path) -> None:
    doc = json.loads((ROOT / "scenarios" / "unreachable_goal.json").read_text())
    for d in doc["drones"]:
        d.pop("expectUnreachable", None)
    path = tmp_path / "unreachable.json"
    path.write_text(json.dumps(doc))
    proc = _aatc("run", str(path), "--out", str(tmp_path), "--quiet", cwd=tmp_path)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "drone d3: unreachable" in proc.stderr
