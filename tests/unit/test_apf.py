"""The reactive layer: exact gradient, obstacle search, and the velocity rules."""

from __future__ import annotations

import numpy as np
import shapely

from aatc.constants import MAX_SPEED_MPS, SEPARATION_M
from aatc.reactive.apf import (
    DroneObstacles,
    Guidance,
    MannedObstacles,
    NFZObstacles,
    ObstacleTerms,
    command_velocities,
    find_obstacles,
    potential,
    potential_gradient,
)
from aatc.reactive.constants import APFConstants

C = APFConstants()


def _guidance(pos, target, last=None, goal_dist=None, rows=None) -> Guidance:
    pos = np.asarray(pos, float)
    target = np.asarray(target, float)
    last = pos.copy() if last is None else np.asarray(last, float)
    gd = np.linalg.norm(target - pos, axis=1) if goal_dist is None else np.asarray(goal_dist)
    rows = np.arange(len(pos)) if rows is None else np.asarray(rows)
    return Guidance(pos, np.zeros_like(pos), target, last, gd, rows)


def _terms_for(g: Guidance, obstacles: DroneObstacles, manned=None, nfz=None) -> ObstacleTerms:
    return find_obstacles(
        g.pos_m, g.obstacle_row, obstacles, manned or MannedObstacles.empty(), nfz, C
    )


def test_gradient_matches_central_finite_differences() -> None:
    rng = np.random.default_rng(3)
    n = 40
    pos = rng.uniform(-200, 200, (n, 3))
    pos[:, 2] = rng.uniform(40, 120, n)
    target = pos + rng.normal(scale=300, size=(n, 3))
    last = pos - rng.normal(scale=100, size=(n, 3))
    g = _guidance(pos, target, last)
    obstacles = DroneObstacles(pos, np.zeros((n, 3)), rng.uniform(0, 5, n), np.ones(n, bool))
    track = np.array([[[-300.0, 0.0, 80.0], [0.0, 50.0, 80.0], [300.0, 60.0, 80.0]]])
    manned = MannedObstacles(track, np.array([[30.0, 0.0, 0.0]]))
    square = shapely.Polygon([(-50, -50), (50, -50), (50, 50), (-50, 50)])
    terms = _terms_for(g, obstacles, manned, NFZObstacles.build([square]))
    grad = potential_gradient(pos, g, terms, C)
    h = 1e-5
    fd = np.zeros_like(pos)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        fd[:, axis] = (potential(pos + step, g, terms, C) - potential(pos - step, g, terms, C)) / (
            2 * h
        )
    # Compare where the field is smooth: every active obstacle beyond d_safe
    # (inside it the potential is clamped flat while the force stays capped).
    d_nb = np.linalg.norm(pos[:, None] - terms.nb_pos_m, axis=2) - terms.nb_inflate_m
    d_mn = np.linalg.norm(pos[:, None] - terms.mn_point_m, axis=2)
    smooth = ~((d_nb - C.safe_distance_m < 0.6) & terms.nb_valid).any(axis=1)
    smooth &= ~((d_mn - C.manned_safe_distance_m < 0.6) & terms.mn_valid).any(axis=1)
    smooth &= ~terms.nfz_inside
    assert smooth.sum() > n // 2
    assert np.allclose(grad[smooth], fd[smooth], rtol=1e-4, atol=1e-6)


def test_neighbour_search_matches_brute_force() -> None:
    rng = np.random.default_rng(5)
    m = 800
    pos = rng.uniform(-1500, 1500, (m, 3))
    pos[:, 2] = 60
    obstacles = DroneObstacles(pos, np.zeros((m, 3)), np.zeros(m), np.ones(m, bool))
    g = _guidance(pos, pos + 100)
    terms = _terms_for(g, obstacles)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    np.fill_diagonal(d, np.inf)
    want = np.sort(d, axis=1)[:, : C.neighbours]
    got = np.where(terms.nb_valid, np.linalg.norm(pos[:, None] - terms.nb_pos_m, axis=2), np.inf)
    want = np.where(want < C.influence_m, want, np.inf)
    assert np.allclose(np.sort(got, axis=1), want)


def test_nearest_nfz_point_and_inside_flag() -> None:
    square = shapely.Polygon([(0, 0), (100, 0), (100, 100), (0, 100)])
    nfz = NFZObstacles.build([square])
    pos = np.array([[-10.0, 50.0, 60.0], [50.0, 110.0, 60.0], [50.0, 95.0, 60.0], [500, 0, 60]])
    g = _guidance(pos, pos + [1.0, 0, 0])
    terms = _terms_for(g, DroneObstacles.empty(), nfz=nfz)
    assert terms.nfz_valid.tolist() == [True, True, True, False]
    assert np.allclose(terms.nfz_point_m[0, :2], [0, 50])
    assert np.allclose(terms.nfz_point_m[1, :2], [50, 100])
    assert np.allclose(terms.nfz_point_m[2, :2], [50, 100])
    assert terms.nfz_inside.tolist() == [False, False, True, False]
    # Inside, the field pushes out through the nearest edge (+y here).
    v = command_velocities(g, terms, C)
    assert v[2, 1] > 0


def test_speed_is_min_of_max_speed_and_goal_distance() -> None:
    pos = np.zeros((3, 3))
    target = np.array([[1000.0, 0, 0], [3.0, 0, 0], [0.5, 0, 0]])
    g = _guidance(pos, target)
    v = command_velocities(g, _terms_for(g, DroneObstacles.empty()), C)
    speed = np.linalg.norm(v, axis=1)
    assert abs(speed[0] - MAX_SPEED_MPS) < 1e-9
    assert speed[1] <= 3.0 + 1e-9 and speed[1] > 2.0
    assert speed[2] <= 0.5 + 1e-9
    assert np.allclose(v[:, 1:], 0.0)


def test_head_on_drones_both_keep_right() -> None:
    # A flies east, B flies west, on one line: a pure potential field would
    # push them straight back; the circulation turns both to their right.
    pos = np.array([[0.0, 0.0, 60.0], [60.0, 0.0, 60.0]])
    target = np.array([[1000.0, 0.0, 60.0], [-1000.0, 0.0, 60.0]])
    g = _guidance(pos, target)
    obstacles = DroneObstacles(
        pos, np.array([[5.0, 0, 0], [-5.0, 0, 0]]), np.zeros(2), np.ones(2, bool)
    )
    v = command_velocities(g, _terms_for(g, obstacles), C)
    assert v[0, 1] < -0.1  # A (heading east) veers south: its right
    assert v[1, 1] > 0.1  # B (heading west) veers north: its right
    assert np.allclose(v[0], -v[1])  # symmetric


def test_approach_speed_is_capped_close_to_another_drone() -> None:
    gap = SEPARATION_M + 1.0
    pos = np.array([[0.0, 0.0, 60.0]])
    other = np.array([[gap, 0.0, 60.0]])
    g = Guidance(pos, np.zeros((1, 3)), other + [500, 0, 0], pos, np.array([500.0]), np.array([-1]))
    obstacles = DroneObstacles(other, np.zeros((1, 3)), np.zeros(1), np.ones(1, bool))
    v = command_velocities(g, _terms_for(g, obstacles), C)
    # Inside separation + brake buffer: no closing speed toward the obstacle at all.
    assert v[0, 0] <= 1e-9
    # A non-cooperative drone flying at us: we must move away.
    rogue = DroneObstacles(other, np.array([[-5.0, 0, 0]]), np.zeros(1), np.zeros(1, bool))
    v = command_velocities(g, _terms_for(g, rogue), C)
    assert v[0, 0] < -1.0


def test_silent_drone_uncertainty_widens_the_berth() -> None:
    pos = np.array([[0.0, 0.0, 60.0]])
    other = np.array([[40.0, 5.0, 60.0]])
    g = Guidance(
        pos, np.zeros((1, 3)), np.array([[1000.0, 0, 60]]), pos, np.array([1000.0]), np.array([-1])
    )
    sure = DroneObstacles(other, np.zeros((1, 3)), np.zeros(1), np.zeros(1, bool))
    vague = DroneObstacles(other, np.zeros((1, 3)), np.array([20.0]), np.zeros(1, bool))
    v_sure = command_velocities(g, _terms_for(g, sure), C)
    v_vague = command_velocities(g, _terms_for(g, vague), C)
    assert v_vague[0, 0] < v_sure[0, 0]
