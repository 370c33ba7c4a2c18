"""The drone model, in one place: limits, motion, link loss, closest approach, energy.

Every part of AATC that simulates, predicts or draws a drone uses this module:
the bench (``aatc.bench.sim``), the load generator (``aatc.loadgen.sim``), the
service's dead reckoning and rogue check (``aatc.service.area``), the reactive
layer's final speed cap (``aatc.reactive.apf``) and the visualiser, whose
JavaScript reads the numbers of :data:`MODEL` from ``/api/drone-model.js``
(``aatc.viz.server``) instead of spelling them again.  A second copy of any of
these rules would let two sides of the system disagree about where a drone can
be; ``tests/unit/test_drone.py`` fails if one appears in ``services/aatc``.

The model (``docs/architecture.md``, "The drone model"):

* a drone is a sphere of ``radius_m``; its speed is at most ``max_speed_mps``
  and its acceleration at most ``max_accel_mps2`` (the numbers come from
  ``aatc.constants``, where the physical constants of the system live);
* it tracks its commanded velocity as fast as the acceleration limit allows
  (:func:`step`);
* link loss: with no new command for ``link_loss_hold_s`` it stops flying the
  last one and brakes to a hover (:func:`link_loss_target`); the service
  predicts a silent drone by the same rule (:func:`dead_reckon`);
* its battery draws :func:`power_w`, a small multirotor's figures.

Everything is vectorised over drones (rows); nothing here loops over drones.
Only numpy and ``aatc.constants`` are imported: this is the bottom layer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aatc.constants import DRONE_RADIUS_M, LINK_LOSS_HOLD_S, MAX_ACCEL_MPS2, MAX_SPEED_MPS

__all__ = [
    "MODEL",
    "DroneModel",
    "clip_norm",
    "clip_speed",
    "closest_approach",
    "dead_reckon",
    "link_loss_target",
    "nearest_on_segments",
    "power_w",
    "step",
    "track_velocity",
]

#: Below this a norm counts as zero (a division guard, far below any real speed).
_TINY = 1e-12


@dataclass(frozen=True)
class DroneModel:
    """The numbers of the drone model; :data:`MODEL` is the one the system flies.

    Energy: electrical power drawn, in watts, for velocity ``v`` and
    acceleration ``a`` is

        P = hover_power_w + drag_w_per_mps3 * |v|^3
            + (mass_kg * gravity_mps2 * max(v_z, 0) + mass_kg * max(a . v, 0)) / drive_efficiency

    ``hover_power_w`` keeps a 2 kg multirotor aloft (induced power at zero
    speed); the cube term is parasitic drag; the last two pay, through the
    drive efficiency, for climbing and speeding up (braking and descending
    recover nothing).  The figures are typical of a 2 kg delivery quadcopter:
    they make energies comparable between runs and planners, they do not
    predict a particular airframe.
    """

    radius_m: float = DRONE_RADIUS_M
    max_speed_mps: float = MAX_SPEED_MPS
    max_accel_mps2: float = MAX_ACCEL_MPS2
    link_loss_hold_s: float = LINK_LOSS_HOLD_S
    mass_kg: float = 2.0
    gravity_mps2: float = 9.81
    hover_power_w: float = 180.0
    drag_w_per_mps3: float = 0.6
    drive_efficiency: float = 0.7


#: The drone model of AATC.
MODEL = DroneModel()


# --- limits and motion -----------------------------------------------------------


def clip_norm(v: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """Scale each row (last axis) of ``v`` down to at most ``limit`` in norm.

    Direction is kept; rows already within the limit are returned unchanged.
    ``limit`` is a number or one per row (shape ``v.shape[:-1]``).
    """
    v = np.asarray(v, dtype=np.float64)
    lim = np.asarray(limit, dtype=np.float64)
    if lim.ndim:
        lim = lim[..., None]
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > lim, v * (lim / np.maximum(norm, _TINY)), v)


def clip_speed(vel_mps: np.ndarray, max_speed_mps: float = MODEL.max_speed_mps) -> np.ndarray:
    """A velocity (or rows of them) capped at the speed limit: what a drone will fly."""
    return clip_norm(vel_mps, max_speed_mps)


def track_velocity(
    vel_mps: np.ndarray,
    target_mps: np.ndarray,
    dt_s: float,
    max_accel_mps2: float = MODEL.max_accel_mps2,
) -> np.ndarray:
    """Velocity after ``dt_s`` of tracking ``target_mps`` at the acceleration limit."""
    return vel_mps + _velocity_change(vel_mps, target_mps, dt_s, max_accel_mps2)


def _velocity_change(
    vel_mps: np.ndarray, target_mps: np.ndarray, dt_s: float, max_accel_mps2: float
) -> np.ndarray:
    return clip_norm(target_mps - vel_mps, max_accel_mps2 * dt_s)


def step(
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    desired_mps: np.ndarray,
    dt_s: float,
    max_speed_mps: float = MODEL.max_speed_mps,
    max_accel_mps2: float = MODEL.max_accel_mps2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance every drone by ``dt_s``: new position, velocity and acceleration.

    The desired velocity is clipped to the speed limit; the change of velocity
    to the acceleration limit.  Because both the old velocity and the clipped
    target lie in the speed ball, so does every point between them: the speed
    limit holds without a second clip.  The position integrates the velocity
    exactly for constant acceleration over the step.
    """
    # The change is kept as clipped (not recomputed as new - old) so that the
    # acceleration returned is exactly within the limit, bit for bit.
    dv = _velocity_change(vel_mps, clip_speed(desired_mps, max_speed_mps), dt_s, max_accel_mps2)
    new_vel = vel_mps + dv
    new_pos = pos_m + 0.5 * (vel_mps + new_vel) * dt_s
    return new_pos, new_vel, dv / dt_s


# --- link loss -------------------------------------------------------------------


def link_loss_target(
    cmd_vel_mps: np.ndarray,
    cmd_time_s: np.ndarray,
    now_s: float,
    hold_s: float = MODEL.link_loss_hold_s,
) -> np.ndarray:
    """What each drone flies at ``now_s`` under the link-loss rule.

    Its last commanded velocity while that command is at most ``hold_s`` old,
    else zero (brake to a hover; :func:`step` applies the acceleration limit).
    A drone never commanded (time NaN or -inf) hovers too.
    """
    in_force = (now_s - np.asarray(cmd_time_s, dtype=np.float64)) <= hold_s
    return np.where(in_force[:, None], cmd_vel_mps, 0.0)


def dead_reckon(
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    silent_for_s: np.ndarray,
    max_accel_mps2: float = MODEL.max_accel_mps2,
    hold_s: float = MODEL.link_loss_hold_s,
) -> tuple[np.ndarray, np.ndarray]:
    """Where a drone keeping the link-loss rule is, and its velocity, after a silence.

    ``vel_mps`` is what it flies when the silence starts (its last command),
    ``silent_for_s`` how long ago that was (one per row).  It flies on for up
    to ``hold_s``; past the hold it brakes to a hover at the acceleration
    limit, and the prediction is its stopping point (``|v|^2 / 2a`` further
    along ``v``) with zero velocity: once the hold is over an observer cannot
    tell how far into the braking it is, and the stopping point is where it
    ends up.
    """
    dt = np.maximum(np.asarray(silent_for_s, dtype=np.float64), 0.0)
    past = (dt > hold_s)[:, None]
    speed = np.linalg.norm(vel_mps, axis=1, keepdims=True)
    brake = np.where(past, vel_mps * speed / (2.0 * max_accel_mps2), 0.0)
    pos = pos_m + vel_mps * np.minimum(dt, hold_s)[:, None] + brake
    return pos, np.where(past, 0.0, vel_mps)


# --- closest approach ------------------------------------------------------------


def _closest(r0: np.ndarray, dr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative position ``r0 + s dr`` nearest zero over s in [0, 1]: (s, distance)."""
    dd = np.einsum("...j,...j->...", dr, dr)
    s = np.clip(-np.einsum("...j,...j->...", r0, dr) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return s, np.linalg.norm(r0 + s[..., None] * dr, axis=-1)


def closest_approach(
    a0: np.ndarray,
    a1: np.ndarray,
    b0: np.ndarray,
    b1: np.ndarray,
    dt_s: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Closest approach of points moving linearly from ``a0`` to ``a1`` and ``b0`` to ``b1``.

    Both move over the same interval of ``dt_s``.  Returns the time of closest
    approach from the start of the interval (in [0, dt_s]; with the default
    ``dt_s=1`` the fraction of the interval) and the distance then, exact in
    closed form, so a pass that dips close between two samples is seen.
    Broadcasts over leading axes (pairs, sub-steps, ...); the last is space.
    """
    s, dist = _closest(a0 - b0, (a1 - a0) - (b1 - b0))
    return s * dt_s, dist


def nearest_on_segments(
    p: np.ndarray, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest point of segments ``a``-``b`` to points ``p``: (fraction along, distance).

    The closest approach of a fixed point and one moving from ``a`` to ``b``;
    the nearest point itself is ``a + s * (b - a)``.  Broadcasts like
    :func:`closest_approach`.
    """
    return _closest(a - p, b - a)


# --- energy ----------------------------------------------------------------------


def power_w(vel_mps: np.ndarray, accel_mps2: np.ndarray, model: DroneModel = MODEL) -> np.ndarray:
    """Power drawn by each drone, (N,) watts, for (N, 3) velocity and acceleration."""
    speed = np.linalg.norm(vel_mps, axis=1)
    climb = np.maximum(vel_mps[:, 2], 0.0)
    speeding_up = np.maximum(np.einsum("ij,ij->i", accel_mps2, vel_mps), 0.0)
    return (
        model.hover_power_w
        + model.drag_w_per_mps3 * speed**3
        + (model.mass_kg * model.gravity_mps2 * climb + model.mass_kg * speeding_up)
        / model.drive_efficiency
    )
