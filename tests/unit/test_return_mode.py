"""The return term's two forms: the 2017 one (repelled from the previous tick's
position) and the project's segment push, chosen by ``returnMode``."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from builders import drone, scenario, wp

from aatc.reactive.apf import (
    DroneObstacles,
    Guidance,
    MannedObstacles,
    command_velocities,
    find_obstacles,
    potential,
    potential_gradient,
)
from aatc.reactive.constants import RETURN_MODES, APFConstants, ConstantsBook, ConstantsError
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.types import Registration, TelemetryBatch

C2017 = APFConstants(return_mode="2017")
SEGMENT = APFConstants(return_mode="segment")


def _guidance(pos, target, last, prev) -> Guidance:
    pos = np.asarray(pos, float)
    target = np.asarray(target, float)
    gd = np.linalg.norm(target - pos, axis=1)
    n = len(pos)
    return Guidance(
        pos,
        np.zeros_like(pos),
        target,
        np.asarray(last, float),
        gd,
        np.full(n, -1),
        None if prev is None else np.asarray(prev, float),
    )


def _no_obstacles(g: Guidance, c: APFConstants):
    return find_obstacles(
        g.pos_m, g.obstacle_row, DroneObstacles.empty(), MannedObstacles.empty(), None, c
    )


def _return_force(g: Guidance, c: APFConstants) -> np.ndarray:
    """-grad of the return term alone: the whole gradient minus that with gain 0."""
    t = _no_obstacles(g, c)
    return -(
        potential_gradient(g.pos_m, g, t, c)
        - potential_gradient(g.pos_m, g, t, replace(c, return_gain=0.0))
    )


# --- the constants ---------------------------------------------------------------


def test_default_is_segment_and_both_modes_are_selectable() -> None:
    assert APFConstants().return_mode == "segment"
    assert RETURN_MODES == ("segment", "2017")
    for mode in RETURN_MODES:
        c = APFConstants.from_dict({"returnMode": mode})
        assert c.return_mode == mode
        assert c.to_dict()["returnMode"] == mode
        assert APFConstants.from_dict(c.to_dict()) == c
        assert "return_mode" not in c.to_dict()


def test_return_mode_round_trips_through_files(tmp_path) -> None:
    path = tmp_path / "c.json"
    C2017.save(path)
    assert json.loads(path.read_text())["returnMode"] == "2017"
    assert APFConstants.load(path) == C2017
    book_path = tmp_path / "book.json"
    book_path.write_text(
        json.dumps({"default": {"returnMode": "2017"}, "classes": {"heavy": {"repulsion": 400}}})
    )
    book = ConstantsBook.load(book_path)
    assert book.default.return_mode == "2017"
    assert book.for_class("heavy").return_mode == "2017"  # inherited from the default set
    book.save(tmp_path / "again.json")
    assert ConstantsBook.load(tmp_path / "again.json") == book


@pytest.mark.parametrize("bad", ["2016", "Segment", "", 2017, None, ["2017"]])
def test_bad_return_modes_are_refused_naming_key_and_values(bad) -> None:
    with pytest.raises(ConstantsError) as err:
        APFConstants.from_dict({"returnMode": bad}, source="c.json")
    msg = str(err.value)
    assert msg.startswith("c.json: returnMode: must be one of")
    assert '"segment"' in msg and '"2017"' in msg


def test_the_python_name_is_not_a_file_key() -> None:
    with pytest.raises(ConstantsError, match=r"unknown constant.*return_mode.*returnMode"):
        APFConstants.from_dict({"return_mode": "2017"})


# --- the potential ---------------------------------------------------------------


def test_2017_force_points_away_from_the_previous_position_with_gain_magnitude() -> None:
    rng = np.random.default_rng(11)
    n = 30
    pos = rng.uniform(-500, 500, (n, 3))
    prev = pos + rng.normal(scale=8.0, size=(n, 3))
    target = pos + rng.normal(scale=300, size=(n, 3))
    last = pos - rng.normal(scale=100, size=(n, 3))
    g = _guidance(pos, target, last, prev)
    f = _return_force(g, C2017)
    away = (pos - prev) / np.linalg.norm(pos - prev, axis=1, keepdims=True)
    # Magnitude rho_ret whatever the distance: U_ret = -rho_ret |p - p_prev| is linear.
    assert np.allclose(f, C2017.return_gain * away)
    # It scales with the gain, and does not depend on the route segment.
    g_far = _guidance(pos, target, last, pos + 5.0 * (prev - pos))
    assert np.allclose(_return_force(g_far, C2017), f)
    f2 = _return_force(g, replace(C2017, return_gain=0.7))
    assert np.allclose(f2, 0.7 * away)
    g_other_route = _guidance(pos, -target, pos + 40.0, prev)
    assert np.allclose(_return_force(g_other_route, C2017), f)


def test_segment_force_points_along_the_segment_whatever_the_previous_position() -> None:
    pos = np.array([[0.0, 0.0, 60.0]])
    g = _guidance(pos, [[100.0, 0.0, 60.0]], [[-100.0, 0.0, 60.0]], [[10.0, 0.0, 60.0]])
    assert np.allclose(_return_force(g, SEGMENT), [[SEGMENT.return_gain, 0.0, 0.0]])
    # The 2017 term pushes this drone (which came from +x) back toward -x.
    assert np.allclose(_return_force(g, C2017), [[-C2017.return_gain, 0.0, 0.0]])


def test_2017_term_is_off_without_a_previous_position() -> None:
    pos = np.array([[0.0, 0.0, 60.0], [5.0, 0.0, 60.0], [9.0, 9.0, 60.0]])
    prev = np.array([[np.nan] * 3, [5.0, 0.0, 60.0], [0.0, 9.0, 60.0]])  # none, not moved, moved
    g = _guidance(pos, pos + [300.0, 0, 0], pos - [50.0, 0, 0], prev)
    f = _return_force(g, C2017)
    assert np.allclose(f[:2], 0.0)
    assert np.allclose(f[2], [C2017.return_gain, 0.0, 0.0])
    none = _guidance(pos, pos + [300.0, 0, 0], pos - [50.0, 0, 0], None)
    assert np.allclose(_return_force(none, C2017), 0.0)
    t = _no_obstacles(g, C2017)
    assert np.isfinite(potential(pos, g, t, C2017)).all()
    assert np.isfinite(command_velocities(g, t, C2017)).all()


def test_2017_gradient_matches_central_finite_differences() -> None:
    rng = np.random.default_rng(17)
    n = 40
    pos = rng.uniform(-200, 200, (n, 3))
    pos[:, 2] = rng.uniform(40, 120, n)
    prev = pos - rng.normal(scale=6.0, size=(n, 3))
    g = _guidance(pos, pos + rng.normal(scale=300, size=(n, 3)), pos - 50.0, prev)
    c = replace(C2017, return_gain=0.5)
    t = _no_obstacles(g, c)
    grad = potential_gradient(pos, g, t, c)
    h = 1e-5
    fd = np.zeros_like(pos)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        fd[:, axis] = (potential(pos + step, g, t, c) - potential(pos - step, g, t, c)) / (2 * h)
    assert np.allclose(grad, fd, rtol=1e-4, atol=1e-6)


# --- the service keeps each drone's previous position -----------------------------


def _lla(x: float, y: float) -> tuple[float, float, float]:
    p = wp(x, y)
    return (p["lng"], p["lat"], p["alt"])


def test_area_remembers_each_drones_previous_steered_position() -> None:
    sc = scenario([drone("a", (0, 0), (1000, 0)), drone("b", (0, 300), (1000, 300))], [])
    area = Area(Environment.from_scenario(sc), constants=C2017)
    for uid, y in (("a", 0.0), ("b", 300.0)):
        assert area.register(Registration(uid, np.array([_lla(0, y), _lla(1000, y)]), 0.0)).routed
    local = area.env.frame.to_local

    def report(t: float, xs: dict[str, float]) -> None:
        uids = tuple(xs)
        pos = np.array([_lla(x, 0.0 if u == "a" else 300.0) for u, x in xs.items()])
        area.ingest(TelemetryBatch(uids, np.full(len(uids), t), pos, np.zeros((len(uids), 3))))

    report(1.0, {"a": 0.0, "b": 0.0})
    area.tick(1.0)
    g = area._guidance(np.array([0, 1]), np.array([0, 1]), None, 2.0)
    assert np.allclose(g.prev_m, local(*np.array([_lla(0, 0), _lla(0, 300)]).T), atol=1e-6)
    report(2.0, {"a": 8.0, "b": 5.0})
    area.tick(2.0)
    g = area._guidance(np.array([0, 1]), np.array([0, 1]), None, 3.0)
    want = local(*np.array([_lla(8, 0), _lla(5, 300)]).T)
    assert np.allclose(g.prev_m, want, atol=1e-6)
    # A drone not steered for longer than a step has no previous position.
    g = area._guidance(np.array([0, 1]), np.array([0, 1]), None, 10.0)
    assert np.isnan(g.prev_m).all()
    # The state snapshot carries it to a backup.
    backup = Area(area.env, constants=C2017)
    backup.import_state(area.export_state())
    backup._ensure_flat()
    g2 = backup._guidance(np.array([0, 1]), np.array([0, 1]), None, 3.0)
    assert np.allclose(
        g2.prev_m, area._guidance(np.array([0, 1]), np.array([0, 1]), None, 3.0).prev_m
    )
