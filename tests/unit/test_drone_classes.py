"""APF constants per drone class: the format, the loader, the wire field, the Area.

A drone may name a class (scenario ``droneClass``, ``Registration.drone_class``,
wire ``register.cls``); a constants file may hold a default set and sets per
class (``ConstantsBook``); the ``Area`` flies each drone with its class's set.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from builders import drone, scenario, wp

from aatc.reactive.constants import APFConstants, ConstantsBook, ConstantsError
from aatc.scenario.io import ScenarioError, parse_scenario, scenario_to_json
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.types import CommandKind, Registration, TelemetryBatch
from aatc.tune.evaluate import counted_uids, entity_book
from aatc.wire.messages import RegisterRequest, WireError

# --- scenario format ---------------------------------------------------------------


def _doc(**drone_extra) -> dict:
    return {
        "name": "classes",
        "timeLimit": 100,
        "drones": [
            drone("a", (0, 0), (300, 0), **drone_extra),
            drone("b", (0, 100), (300, 100)),
        ],
    }


def test_drone_class_parses_and_round_trips() -> None:
    sc = parse_scenario(_doc(droneClass="heavy-2.x_1"))
    assert sc.drones[0].drone_class == "heavy-2.x_1"
    assert sc.drones[1].drone_class is None
    out = scenario_to_json(sc)
    assert out["drones"][0]["droneClass"] == "heavy-2.x_1"
    assert "droneClass" not in out["drones"][1]
    assert parse_scenario(out) == sc


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("two words", "1..32 characters"),
        ("", "1..32 characters"),
        ("x" * 33, "1..32 characters"),
        ("-lead", "1..32 characters"),
        (7, "must be a string"),
        (None, "omit the key"),
    ],
)
def test_bad_drone_class_is_an_error_naming_its_path(value, words: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_doc(droneClass=value), source="f.json")
    text = str(err.value)
    assert "f.json: drones[0].droneClass: " in text and words in text


# --- the constants book -------------------------------------------------------------


def _write(tmp_path: Path, doc) -> Path:
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc, encoding="utf-8")
    return p


def test_a_single_set_file_loads_unchanged(tmp_path: Path) -> None:
    single = replace(APFConstants(), repulsion=222.0)
    p = tmp_path / "one.json"
    single.save(p)
    assert APFConstants.load(p) == single
    book = ConstantsBook.load(p)
    assert book.default == single and book.names == ()
    assert book.for_class("heavy") == single
    # A book without classes is written as the single set of before.
    assert book.to_dict() == single.to_dict()


def test_a_book_holds_a_default_and_classes_over_it(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        {"default": {"repulsion": 200}, "classes": {"heavy": {"attraction": 0.9}, "light": {}}},
    )
    book = ConstantsBook.load(p)
    assert book.names == ("heavy", "light")
    assert book.default == replace(APFConstants(), repulsion=200.0)
    # A class lists what differs from the default set; the rest is the default's.
    assert book.for_class("heavy") == replace(book.default, attraction=0.9)
    assert book.for_class("light") == book.default
    assert book.for_class(None) == book.default and book.for_class("other") == book.default
    assert book.knows("heavy") and not book.knows("other") and not book.knows(None)
    again = tmp_path / "again.json"
    book.save(again)
    assert ConstantsBook.load(again) == book
    # Without "default" the default set is the built-in one.
    only = ConstantsBook.from_dict({"classes": {"heavy": {"repulsion": 400}}})
    assert only.default == APFConstants() and only.for_class("heavy").repulsion == 400.0


@pytest.mark.parametrize(
    ("doc", "words"),
    [
        ({"default": {}, "clases": {}}, "unknown key(s) clases"),
        ({"classes": []}, "classes: expected an object"),
        ({"classes": {"bad name": {}}}, "classes: class name must be"),
        ({"classes": {"heavy": {"repulsion": -1}}}, "classes.heavy: repulsion: must be finite"),
        ({"classes": {"heavy": {"repulsio": 1}}}, "classes.heavy: unknown constant(s) repulsio"),
        ({"classes": {"heavy": 3}}, "classes.heavy: expected an object"),
        ({"default": {"influence_m": 5.0}}, "default: influence_m: must exceed"),
        ({"repulsion": "big"}, "repulsion: expected a number"),
        ([1, 2], "expected an object of constants"),
        ("{not json", "invalid JSON at line 1"),
    ],
)
def test_loader_errors_name_the_file_and_field(tmp_path: Path, doc, words: str) -> None:
    p = _write(tmp_path, doc)
    with pytest.raises(ConstantsError) as err:
        ConstantsBook.load(p)
    assert str(err.value).startswith(f"{p}: ") and words in str(err.value)


def test_single_set_loader_refuses_a_book_clearly(tmp_path: Path) -> None:
    p = _write(tmp_path, {"classes": {"heavy": {}}})
    with pytest.raises(ConstantsError, match="per drone class"):
        APFConstants.load(p)
    with pytest.raises(ConstantsError, match="cannot read"):
        ConstantsBook.load(tmp_path / "missing.json")


def test_tuner_entity_is_the_class_set_over_the_base() -> None:
    base = ConstantsBook(replace(APFConstants(), repulsion=250.0))
    genes = (0.9, 400.0, 0.5, 350.0)
    book = entity_book(genes, base, "heavy")
    heavy = book.for_class("heavy")
    assert book.default == base.default  # the other drones fly the base's set
    assert (heavy.attraction, heavy.repulsion, heavy.return_gain, heavy.influence_m) == genes
    assert replace(heavy, attraction=0.0, repulsion=0.0, return_gain=0.0, influence_m=0.0) == (
        replace(base.default, attraction=0.0, repulsion=0.0, return_gain=0.0, influence_m=0.0)
    )
    plain = entity_book(genes, base, None)
    assert plain.names == () and plain.default.repulsion == 400.0
    sc = parse_scenario(_doc(droneClass="heavy"))
    assert counted_uids(sc, "heavy") == {"a"}
    assert counted_uids(sc, None) == {"a", "b"}
    assert counted_uids(sc, "light") == frozenset()


# --- the wire field ----------------------------------------------------------------------


def test_register_carries_the_class_on_the_wire() -> None:
    wps = np.array([[-0.12, 51.5, 60.0], [-0.11, 51.5, 60.0]])
    req = RegisterRequest("d1", wps, 3.0, drone_class="heavy")
    back = RegisterRequest.decode(req.encode())
    assert back.drone_class == "heavy" and back.uid == "d1" and back.t == 3.0
    assert RegisterRequest.decode(RegisterRequest("d1", wps).encode()).drone_class is None
    for bad in ("no spaces", "x" * 33, 5, ["heavy"]):
        with pytest.raises(WireError) as err:
            RegisterRequest.decode(RegisterRequest("d1", wps, drone_class=bad).encode())
        assert err.value.code == "invalid" and "register.cls: must be a drone class name" in str(
            err.value
        )


# --- the Area picks the set per drone ------------------------------------------------------

#: The same situation twice, 3 km apart (beyond every influence distance): a
#: drone flying east with another hovering just ahead and to its left.
PAIRS = {"a": 0.0, "b": 3000.0}
HEAVY = replace(APFConstants(), repulsion=3000.0, circulation=1.5, attraction=0.8)


def _lla(x: float, y: float) -> tuple[float, float, float]:
    p = wp(x, y)
    return (p["lng"], p["lat"], p["alt"])


def _area_with(classes: dict[str, str | None], book: ConstantsBook) -> tuple[Area, list]:
    drones = []
    for uid, y in PAIRS.items():
        drones += [drone(uid, (0, y), (1000, y)), drone(f"o{uid}", (60, y + 8), (60, y + 400))]
    env = Environment.from_scenario(scenario(drones))
    area = Area(env, constants=book)
    results = []
    for uid, y in PAIRS.items():
        start = np.array([_lla(0, y), _lla(1000, y)])
        results.append(area.register(Registration(uid, start, 1.0, drone_class=classes.get(uid))))
        other = np.array([_lla(60, y + 8), _lla(60, y + 400)])
        area.register(Registration(f"o{uid}", other, 1.0))
    uids = [u for uid in PAIRS for u in (uid, f"o{uid}")]
    pos = [_lla(*xy) for y in PAIRS.values() for xy in ((0, y), (60, y + 8))]
    vel = [v for _ in PAIRS for v in ((4.0, 0.0, 0.0), (0.0, 0.0, 0.0))]
    area.ingest(TelemetryBatch(tuple(uids), np.full(len(uids), 1.0), np.array(pos), np.array(vel)))
    return area, results


def _commands(area: Area, t: float = 1.0) -> dict[str, np.ndarray]:
    cmds = area.tick(t)
    assert (cmds.kind == CommandKind.VELOCITY).all()
    return {u: cmds.vel_enu_mps[i] for i, u in enumerate(cmds.uids)}


def test_area_flies_each_drone_with_its_class_set() -> None:
    book = ConstantsBook(APFConstants(), {"heavy": HEAVY})
    same, _ = _area_with({}, book)
    cmd = _commands(same)
    # Same class, same situation: the same command (the frame's projection aside).
    assert np.allclose(cmd["a"], cmd["b"], atol=1e-6)
    mixed, _ = _area_with({"a": "heavy"}, book)
    cmd_mixed = _commands(mixed)
    # Different classes, same situation: different commands...
    assert np.linalg.norm(cmd_mixed["a"] - cmd_mixed["b"]) > 0.1
    # ...the default drone's is that of an area with the single default set...
    single, _ = _area_with({}, ConstantsBook())
    assert np.allclose(cmd_mixed["b"], _commands(single)["b"], atol=1e-9)
    # ...and the heavy drone's that of an area whose only set is the heavy one.
    heavy_only, _ = _area_with({}, ConstantsBook(HEAVY))
    assert np.allclose(cmd_mixed["a"], _commands(heavy_only)["a"], atol=1e-9)
    both, _ = _area_with({"a": "heavy", "b": "heavy"}, book)
    cmd_both = _commands(both)
    assert np.allclose(cmd_both["a"], cmd_both["b"], atol=1e-6)
    assert np.allclose(cmd_both["a"], cmd_mixed["a"], atol=1e-9)


def test_unknown_class_flies_the_default_set_and_says_so() -> None:
    book = ConstantsBook(APFConstants(), {"heavy": HEAVY})
    area, results = _area_with({"a": "nosuch"}, book)
    assert results[0].routed and "'nosuch' has no constants here" in results[0].message
    events = [e for e in area.drain_events() if e["type"] == "class_unknown"]
    assert events == [{"t": 1.0, "type": "class_unknown", "uid": "a", "drone_class": "nosuch"}]
    cmd = _commands(area)
    assert np.allclose(cmd["a"], cmd["b"], atol=1e-6)
    bad = area.register(Registration("c", np.array([_lla(0, 50), _lla(9, 50)]), 1.0, "a b"))
    assert not bad.accepted and "drone class must be" in bad.message


def test_class_survives_a_state_snapshot() -> None:
    book = ConstantsBook(APFConstants(), {"heavy": HEAVY})
    area, _ = _area_with({"a": "heavy"}, book)
    copy, _ = _area_with({}, book)
    copy.import_state(area.export_state())
    want, got = _commands(area), _commands(copy)
    assert want.keys() == got.keys()
    for uid in want:  # routes travel as lng/lat: equal to the projection's rounding
        assert np.allclose(want[uid], got[uid], atol=1e-6), uid
    assert np.linalg.norm(got["a"] - got["b"]) > 0.1  # "a" still flies the heavy set
