"""``aatc tune`` end to end: a short tuning run on real scenarios.

Population 6, 2 generations, one training and one validation scenario, so
that the whole file takes seconds.  It checks what issue 11 asks: elitism
keeps the best, a run resumed after generation 1 equals an uninterrupted one
(history, population, generator state and best constants), the output loads
as ``APFConstants`` and really costs what the history says; and that bad
input is one clear error with exit code 2.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import BenchConfig
from aatc.cli import main
from aatc.reactive.constants import APFConstants
from aatc.scenario.io import load_scenario
from aatc.tune.evaluate import Evaluator
from aatc.tune.ga import GENES, run_cost

ROOT = Path(__file__).resolve().parents[2]
TRAIN = str(ROOT / "scenarios" / "head_on.json")
VALIDATE = str(ROOT / "scenarios" / "crossing.json")
SMALL = ["--population", "6", "--elites", "2", "--seed", "5"]


def _tune(out: Path, *extra: str) -> int:
    return main(
        ["tune", "--train", TRAIN, "--validate", VALIDATE, *SMALL, "--out", str(out), *extra]
    )


def _json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("tune")
    whole, resumed = base / "whole", base / "resumed"
    # Different worker counts on purpose: results must not depend on them.
    assert _tune(whole, "--generations", "2", "--workers", "2") == 0
    assert _tune(resumed, "--generations", "1", "--workers", "1") == 0
    after_one = base / "after_one"
    shutil.copytree(resumed, after_one)
    assert _tune(resumed, "--generations", "2", "--workers", "2", "--resume") == 0
    return {"whole": whole, "resumed": resumed, "after_one": after_one}


def test_outputs_are_written(runs: dict[str, Path]) -> None:
    for name in ("checkpoint.json", "best_constants.json", "history.json", "history.png"):
        assert (runs["whole"] / name).stat().st_size > 0, name
    assert (runs["whole"] / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    hist = _json(runs["whole"] / "history.json")
    assert [g["generation"] for g in hist["generations"]] == [1, 2]
    assert [g["evaluated"] for g in hist["generations"]] == [6, 4]  # elites are not re-flown
    assert set(hist["baseline"]) == {"train_cost", "validation_cost"}
    for g in hist["generations"]:
        assert g["best_cost"] <= g["mean_cost"]
        assert g["validation_cost"] > 0 and not g["failed"]


def test_elitism_keeps_the_best(runs: dict[str, Path]) -> None:
    first_ckpt = _json(runs["after_one"] / "checkpoint.json")
    ckpt = _json(runs["whole"] / "checkpoint.json")
    g1, g2 = _json(runs["whole"] / "history.json")["generations"]
    assert g2["best_cost"] <= g1["best_cost"]
    # The two cheapest of generation 1 open generation 2, unchanged, with their costs.
    order = np.argsort(first_ckpt["costs"], kind="stable")[:2]
    pop1 = np.array(first_ckpt["population"])
    assert np.array_equal(np.array(ckpt["population"][:2]), pop1[order])
    assert ckpt["costs"][:2] == [first_ckpt["costs"][i] for i in order]
    assert ckpt["costs"][0] == g1["best_cost"]
    assert [g1["best"][g] for g in GENES] == ckpt["population"][0]


def test_resume_equals_an_uninterrupted_run(runs: dict[str, Path]) -> None:
    a, b = runs["whole"], runs["resumed"]
    assert _json(a / "history.json")["generations"] == _json(b / "history.json")["generations"]
    ca, cb = _json(a / "checkpoint.json"), _json(b / "checkpoint.json")
    for key in ("population", "costs", "rng_state", "history", "baseline"):
        assert ca[key] == cb[key], key
    assert (a / "best_constants.json").read_text() == (b / "best_constants.json").read_text()
    # And the interrupted run really stopped after generation 1.
    assert len(_json(runs["after_one"] / "history.json")["generations"]) == 1


def test_best_constants_load_and_cost_what_the_history_says(runs: dict[str, Path]) -> None:
    best = APFConstants.load(runs["whole"] / "best_constants.json")
    hist = _json(runs["whole"] / "history.json")
    top = min(hist["generations"], key=lambda g: g["best_cost"])
    assert {g: getattr(best, g) for g in GENES} == top["best"]
    untuned = APFConstants()
    tuned = best.to_dict()
    for field, value in untuned.to_dict().items():  # file keys (``returnMode``)
        if field not in GENES:
            assert tuned[field] == value, field
    cfg = BenchConfig(record_frames=False)
    report = fly_inproc(load_scenario(TRAIN), best, cfg).report
    assert run_cost((d["reached"], d["energy_j"]) for d in report["drones"]) == top["best_cost"]
    report = fly_inproc(load_scenario(VALIDATE), best, cfg).report
    assert run_cost((d["reached"], d["energy_j"]) for d in report["drones"]) == pytest.approx(
        top["validation_cost"]
    )


def test_a_finished_run_resumed_again_changes_nothing(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "again"
    shutil.copytree(runs["whole"], out)
    assert _tune(out, "--generations", "2", "--resume", "--workers", "1") == 0
    assert _json(out / "checkpoint.json") == _json(runs["whole"] / "checkpoint.json")


def test_progress_bar_and_summary(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "p"
    small = ("--population", "2", "--elites", "1")  # the later options win
    assert _tune(out, "--generations", "1", "--workers", "1", *small) == 0
    cap = capsys.readouterr()
    assert "generation 1/1 [" in cap.err and "2/2 entities" in cap.err
    assert "generation 1/1: best " in cap.out and "validation cost" in cap.out


def test_costs_do_not_depend_on_worker_count_or_order() -> None:
    genes = np.array([[0.8, 100.0, 0.1, 300.0], [1.1, 500.0, 0.7, 600.0], [1.0, 300.0, 0.3, 400.0]])
    suite = [load_scenario(TRAIN)]
    with Evaluator(suite, workers=1) as one, Evaluator(suite, workers=2) as two:
        a = [r.cost for r in one.evaluate(genes)]
        b = [r.cost for r in two.evaluate(genes[::-1])][::-1]
        c = [r.cost for r in two.evaluate(genes)]
    assert a == b == c
    assert len(set(a)) > 1  # the constants do change the cost


# --- bad input: one clear error, exit code 2 ---------------------------------------


def _fails(capsys: pytest.CaptureFixture[str], argv: list[str], *expect: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    for text in expect:
        assert text in err, err
    assert "Traceback" not in err


def test_no_file_matches(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    argv = ["tune", "--train", str(tmp_path / "nothing*.json"), "--validate", VALIDATE]
    _fails(capsys, [*argv, "--out", str(tmp_path / "o")], "--train: no file matches")


def test_invalid_scenario(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    doc = json.loads(Path(TRAIN).read_text())
    doc["drones"][0]["waypoints"][0]["lat"] = "north"
    bad.write_text(json.dumps(doc))
    argv = ["tune", "--train", TRAIN, "--validate", str(bad), "--out", str(tmp_path / "o")]
    _fails(capsys, argv, "--validate: invalid scenario", "drones[0].waypoints[0].lat")


def test_train_and_validate_must_differ(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    argv = ["tune", "--train", TRAIN, "--validate", TRAIN, "--out", str(tmp_path / "o")]
    _fails(capsys, argv, "in both --train and --validate")


@pytest.mark.parametrize(
    ("damage", "expect"),
    [
        (lambda doc: "{not json", "invalid JSON"),
        (lambda doc: json.dumps({**doc, "format": "other"}), "not a tuning checkpoint"),
        (lambda doc: json.dumps({**doc, "population": doc["population"][:3]}), "shapes"),
        (lambda doc: json.dumps({**doc, "rng_state": {"bit_generator": "MT"}}), "rng_state"),
        (lambda doc: json.dumps({**doc, "history": []}), "empty history"),
    ],
)
def test_corrupt_checkpoint(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path, damage, expect: str
) -> None:
    out = tmp_path / "c"
    shutil.copytree(runs["after_one"], out)
    ckpt = out / "checkpoint.json"
    ckpt.write_text(damage(_json(ckpt)))
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, *SMALL, "--out", str(out)]
    _fails(capsys, [*argv, "--generations", "2", "--resume"], "corrupt checkpoint", expect)


@pytest.mark.parametrize(
    ("change", "expect"),
    [
        (["--population", "8"], "population: 6 in the checkpoint, 8 now"),
        (["--mutation", "0.1"], "mutation"),
        (["--seed", "6"], "seed"),
        (["--train", str(ROOT / "scenarios" / "overtaking.json")], "--train scenarios differ"),
    ],
)
def test_resume_with_other_settings(
    capsys: pytest.CaptureFixture[str],
    runs: dict[str, Path],
    tmp_path: Path,
    change: list[str],
    expect: str,
) -> None:
    out = tmp_path / "s"
    shutil.copytree(runs["after_one"], out)
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, *SMALL, "--out", str(out)]
    _fails(capsys, [*argv, "--generations", "2", "--resume", *change], expect)


def test_resume_refuses_a_checkpoint_the_bench_no_longer_reproduces(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    # As if the simulation had changed since: every recorded cost is off.
    out = tmp_path / "r"
    shutil.copytree(runs["after_one"], out)
    ckpt = out / "checkpoint.json"
    doc = _json(ckpt)
    doc["costs"] = [c * 1.01 for c in doc["costs"]]
    ckpt.write_text(json.dumps(doc))
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, *SMALL, "--out", str(out)]
    _fails(
        capsys, [*argv, "--generations", "2", "--resume", "--workers", "1"], "simulation changed"
    )


def test_resume_without_checkpoint_and_fresh_run_over_one(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    none = str(tmp_path / "none")
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, "--out", none, "--resume"]
    _fails(capsys, argv, "no checkpoint")
    out = tmp_path / "f"
    shutil.copytree(runs["after_one"], out)
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, *SMALL, "--out", str(out)]
    _fails(capsys, argv, "pass --resume")


@pytest.mark.parametrize(
    ("extra", "expect"),
    [
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--population", "1"], "population must be at least 2"),
        (["--elites", "6"], "elites must be at least 0 and below the population (6)"),
        (["--workers", "0"], "--workers must be at least 1"),
        (["--generations", "0"], "--generations must be at least 1"),
        (["--mutation", "-0.5"], "mutation must be finite and >= 0"),
    ],
)
def test_bad_sizes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, extra: list[str], expect: str
) -> None:
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, *SMALL, "--out", str(tmp_path)]
    _fails(capsys, [*argv, *extra], expect)
    assert not (tmp_path / "checkpoint.json").exists()


def test_bad_untuned_constants(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    argv = ["tune", "--train", TRAIN, "--validate", VALIDATE, "--out", str(tmp_path / "o")]
    broken = tmp_path / "broken.json"
    broken.write_text('{"repulsion": "strong"}')
    _fails(capsys, [*argv, "--constants", str(broken)], "repulsion: expected a number")
    # Valid constants, but a safe distance beyond the grid's 300 m influence.
    wide = tmp_path / "wide.json"
    APFConstants(safe_distance_m=350.0, influence_m=400.0).save(wide)
    _fails(capsys, [*argv, "--constants", str(wide)], "initial grid is invalid")
