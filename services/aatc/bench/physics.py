"""The drone model of the bench: a 1 m sphere, |v| <= 5 m/s, |a| <= 2 m/s^2.

A drone tracks its desired velocity as fast as its acceleration limit
allows.  Vectorised over drones; the bench sub-steps it between the 1 Hz
commands so that separation is checked along the way, not only at ticks.
"""

from __future__ import annotations

import numpy as np

from aatc.constants import MAX_ACCEL_MPS2, MAX_SPEED_MPS

__all__ = ["clip_norm", "step"]


def clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of ``v`` down to at most ``limit`` in norm."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > limit, v * (limit / np.maximum(norm, 1e-12)), v)


def step(
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    desired_mps: np.ndarray,
    dt_s: float,
    max_speed_mps: float = MAX_SPEED_MPS,
    max_accel_mps2: float = MAX_ACCEL_MPS2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance every drone by ``dt_s``: new position, velocity and acceleration.

    The desired velocity is clipped to the speed limit; the change of
    velocity to the acceleration limit.  Because both the old velocity and
    the clipped target lie in the speed ball, so does every point between
    them: the speed limit holds without a second clip.  The position
    integrates the velocity exactly for constant acceleration.
    """
    target = clip_norm(desired_mps, max_speed_mps)
    dv = clip_norm(target - vel_mps, max_accel_mps2 * dt_s)
    new_vel = vel_mps + dv
    new_pos = pos_m + 0.5 * (vel_mps + new_vel) * dt_s
    return new_pos, new_vel, dv / dt_s
