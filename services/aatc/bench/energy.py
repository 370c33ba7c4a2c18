"""The battery model behind the report's ``energy_j``: a small multirotor.

Electrical power drawn, in watts, for velocity ``v`` and acceleration ``a``:

    P = P_hover + k_drag * |v|^3 + m * g * max(v_z, 0) / eta + m * max(a . v, 0) / eta

``P_hover`` keeps a 2 kg multirotor aloft (induced power at zero speed);
``k_drag |v|^3`` is parasitic drag; the last two terms pay, through the
drive efficiency ``eta``, for climbing and for speeding up (braking and
descending recover nothing).  The figures are typical of a 2 kg delivery
quadcopter; they make energies comparable between runs and planners, not
a prediction for a particular airframe.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DRAG_W_PER_MPS3",
    "DRIVE_EFFICIENCY",
    "GRAVITY_MPS2",
    "HOVER_POWER_W",
    "MASS_KG",
    "power_w",
]

MASS_KG = 2.0
GRAVITY_MPS2 = 9.81
HOVER_POWER_W = 180.0
DRAG_W_PER_MPS3 = 0.6
DRIVE_EFFICIENCY = 0.7


def power_w(vel_mps: np.ndarray, accel_mps2: np.ndarray) -> np.ndarray:
    """Power drawn by each drone, (N,) watts, for (N, 3) velocity and acceleration."""
    speed = np.linalg.norm(vel_mps, axis=1)
    climb = np.maximum(vel_mps[:, 2], 0.0)
    speeding_up = np.maximum(np.einsum("ij,ij->i", accel_mps2, vel_mps), 0.0)
    return (
        HOVER_POWER_W
        + DRAG_W_PER_MPS3 * speed**3
        + (MASS_KG * GRAVITY_MPS2 * climb + MASS_KG * speeding_up) / DRIVE_EFFICIENCY
    )
