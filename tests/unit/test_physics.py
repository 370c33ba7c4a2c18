"""The bench's drone model keeps the speed and acceleration limits."""

from __future__ import annotations

import numpy as np

from aatc.bench.energy import HOVER_POWER_W, power_w
from aatc.bench.physics import step
from aatc.constants import MAX_ACCEL_MPS2, MAX_SPEED_MPS


def test_limits_hold_for_random_demands() -> None:
    rng = np.random.default_rng(7)
    pos = np.zeros((1000, 3))
    vel = rng.normal(size=(1000, 3))
    vel *= np.minimum(1.0, MAX_SPEED_MPS / np.linalg.norm(vel, axis=1))[:, None]
    for _ in range(50):
        desired = rng.normal(scale=20.0, size=(1000, 3))
        new_pos, new_vel, acc = step(pos, vel, desired, 0.1)
        assert np.all(np.linalg.norm(new_vel, axis=1) <= MAX_SPEED_MPS + 1e-9)
        assert np.all(np.linalg.norm(acc, axis=1) <= MAX_ACCEL_MPS2 + 1e-9)
        assert np.allclose(new_pos, pos + 0.5 * (vel + new_vel) * 0.1)
        pos, vel = new_pos, new_vel


def test_reaching_full_speed_takes_two_and_a_half_seconds() -> None:
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    speeds = []
    for _ in range(40):
        pos, vel, _ = step(pos, vel, np.array([[10.0, 0.0, 0.0]]), 0.1)
        speeds.append(vel[0, 0])
    assert abs(speeds[24] - MAX_SPEED_MPS) < 1e-9  # after 25 steps of 0.1 s
    assert speeds[23] < MAX_SPEED_MPS
    # distance while accelerating: a t^2 / 2 = 6.25 m, then 5 m/s
    assert abs(pos[0, 0] - (6.25 + 5.0 * 1.5)) < 1e-9


def test_energy_model_hover_and_flight() -> None:
    zero = np.zeros((1, 3))
    assert power_w(zero, zero)[0] == HOVER_POWER_W
    fast = power_w(np.array([[5.0, 0, 0]]), zero)[0]
    climb = power_w(np.array([[0, 0, 2.0]]), zero)[0]
    assert fast > HOVER_POWER_W and climb > HOVER_POWER_W
