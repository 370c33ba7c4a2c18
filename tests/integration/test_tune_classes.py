"""``aatc tune --drone-class``: tune one drone class's constants, fly them.

Two small scenarios with two classes each: a head-on pair of ``heavy``
drones and, 2 km away (beyond every influence distance), a head-on pair of
unclassed drones.  A short run (population 4, 2 generations) tunes the
heavy set; the test checks that the cost counts the heavy drones only, that
the output is a constants book which ``aatc run --constants`` loads, and
that the service, in process and over Zenoh, flies the heavy drones with the
tuned set and the others with the default one (a deliberately different
heavy set changes the heavy drones' flights only).
"""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

import pytest
from zenoh_proc import without_wall_time

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import BenchConfig
from aatc.cli import main
from aatc.geo import LocalFrame
from aatc.harness.lockstep import fly_zenoh
from aatc.nodes.devnode import DevNode
from aatc.reactive.constants import APFConstants, ConstantsBook
from aatc.scenario.io import load_scenario
from aatc.tune.ga import GENES, run_cost

FRAME = LocalFrame.around(-0.1276, 51.5072)
FAST = BenchConfig(record_frames=False)
HEAVY = {"h1", "h2"}


def _wp(x: float, y: float) -> dict[str, float]:
    lng, lat, alt = FRAME.to_lnglatalt([x, y, 60.0])
    return {"lng": float(lng), "lat": float(lat), "alt": float(alt)}


def _drone(uid: str, a: tuple[float, float], b: tuple[float, float], cls: str | None):
    d: dict[str, Any] = {"uid": uid, "startTime": 1, "waypoints": [_wp(*a), _wp(*b)]}
    if cls:
        d["droneClass"] = cls
    return d


def _scenario(name: str, second: tuple[tuple[float, float], tuple[float, float]]) -> dict:
    """A heavy pair and an unclassed pair, the second drone of each on ``second``."""
    drones = []
    for y, cls, (u1, u2) in ((0.0, "heavy", ("h1", "h2")), (2000.0, None, ("d1", "d2"))):
        (ax, ay), (bx, by) = second
        drones.append(_drone(u1, (0, y), (400, y), cls))
        drones.append(_drone(u2, (ax, ay + y), (bx, by + y), cls))
    return {"name": name, "timeLimit": 300, "drones": drones}


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("tune_classes")
    train, validate = base / "train.json", base / "validate.json"
    # Training: head-on (slightly offset); validation: crossing.
    train.write_text(json.dumps(_scenario("classes_head_on", ((400, 4), (0, 4)))))
    validate.write_text(json.dumps(_scenario("classes_crossing", ((200, -200), (200, 200)))))
    out = base / "out"
    code = main(
        ["tune", "--train", str(train), "--validate", str(validate), "--population", "4",
         "--elites", "2", "--generations", "2", "--workers", "1", "--seed", "3",
         "--drone-class", "heavy", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    return {
        "base": base,
        "out": out,
        "train": load_scenario(train),
        "train_path": train,
        "history": json.loads((out / "history.json").read_text()),
    }


def _costs(report: dict[str, Any], uids: set[str]) -> float:
    return run_cost((d["reached"], d["energy_j"]) for d in report["drones"] if d["uid"] in uids)


def test_the_cost_counts_the_class_drones_only(tuned: dict[str, Any]) -> None:
    hist = tuned["history"]
    assert hist["drone_class"] == "heavy"
    untuned = fly_inproc(tuned["train"], ConstantsBook(), FAST).report
    assert hist["baseline"]["train_cost"] == _costs(untuned, HEAVY)
    everyone = _costs(untuned, {d["uid"] for d in untuned["drones"]})
    assert everyone > hist["baseline"]["train_cost"] > 0


def test_output_is_a_book_the_service_flies_the_class_with(tuned: dict[str, Any]) -> None:
    path = tuned["out"] / "best_constants.json"
    book = ConstantsBook.load(path)
    assert book.names == ("heavy",) and book.default == APFConstants()
    best = tuned["history"]["best"]
    assert {g: getattr(book.for_class("heavy"), g) for g in GENES} == {g: best[g] for g in GENES}
    # The service flies the heavy drones with the tuned set: they cost what the tuner measured.
    flown = fly_inproc(tuned["train"], book, FAST).report
    assert _costs(flown, HEAVY) == min(g["best_cost"] for g in tuned["history"]["generations"])

    # A deliberately different heavy set changes the heavy drones' flights only.
    heavy = book.for_class("heavy")
    other = book.with_set("heavy", replace(heavy, repulsion=heavy.repulsion * 4, circulation=2.0))
    changed = fly_inproc(tuned["train"], other, FAST).report
    by_uid = {d["uid"]: d for d in without_wall_time(flown)["drones"]}
    by_uid_changed = {d["uid"]: d for d in without_wall_time(changed)["drones"]}
    for uid in ("d1", "d2"):
        assert by_uid[uid] == by_uid_changed[uid], uid
    assert any(by_uid[u]["energy_j"] != by_uid_changed[u]["energy_j"] for u in HEAVY)


def test_aatc_run_loads_the_book_and_zenoh_flies_it_alike(tuned: dict[str, Any]) -> None:
    path = tuned["out"] / "best_constants.json"
    run_out = tuned["base"] / "run"
    code = main(
        ["run", "--inproc", "--quiet", "--constants", str(path), "--out", str(run_out),
         str(tuned["train_path"])]
    )  # fmt: skip
    assert code == 0
    book = ConstantsBook.load(path)
    inproc = fly_inproc(tuned["train"], book, FAST)
    # Over Zenoh the book travels in the environment request and the class in
    # each drone's registration: the same flight as in process.
    with DevNode.local() as node:
        zenoh = fly_zenoh(tuned["train"], node.endpoints, book, config=FAST)
    assert without_wall_time(zenoh.report) == without_wall_time(inproc.report)
    assert zenoh.report["missed_commands"] == 0


def test_a_class_no_drone_has_is_a_clear_error(tuned: dict[str, Any], capsys) -> None:
    path = str(tuned["train_path"])
    code = main(
        ["tune", "--train", path, "--validate", path.replace("train", "validate"),
         "--population", "2", "--elites", "0", "--generations", "1", "--drone-class", "light",
         "--out", str(tuned["base"] / "none")]
    )  # fmt: skip
    assert code == 2
    assert "no drone of class 'light'" in capsys.readouterr().err
    code = main(
        ["tune", "--train", path, "--validate", path, "--drone-class", "a b",
         "--out", str(tuned["base"] / "bad")]
    )  # fmt: skip
    assert code == 2
    assert "--drone-class: must be 1..32 characters" in capsys.readouterr().err
