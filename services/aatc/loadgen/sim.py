"""The load generator's drones: vectorised physics and the separation check.

Every drone flies its last command (velocity, at most ``MAX_ACCEL_MPS2`` of
change), keeps to the link-loss contract (no new command for
``LINK_LOSS_HOLD_S``: brake and hover), hovers until its first command, and
lands (stops, leaves the airspace) on LAND.  Positions are local metres.

The separation check is exact for straight motion between two checks: the
candidate pairs within ``SEPARATION_M`` plus the distance both can close in
one interval come from one k-d tree, and each candidate's closest approach
over the interval is computed in closed form, so a pass that dips below
10 m between two checks is still seen.  A loss is counted once per pair
each time the pair comes closer than ``SEPARATION_M``.  Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from aatc.constants import LINK_LOSS_HOLD_S, MAX_ACCEL_MPS2, MAX_SPEED_MPS, SEPARATION_M
from aatc.service.types import CommandKind

__all__ = ["DroneSim", "SeparationMonitor"]


class DroneSim:
    """N simulated drones; arrays indexed by drone."""

    def __init__(self, pos_m: np.ndarray) -> None:
        n = len(pos_m)
        self.pos_m = np.asarray(pos_m, dtype=np.float64).reshape(n, 3).copy()
        self.vel_mps = np.zeros((n, 3))
        self.cmd_vel_mps = np.zeros((n, 3))
        #: When each drone last took a command (NaN: never); local seconds.
        self.cmd_t_s = np.full(n, np.nan)
        #: Flying (False: landed, or not started yet).
        self.airborne = np.zeros(n, bool)

    def __len__(self) -> int:
        return len(self.pos_m)

    def grow(self, pos_m: np.ndarray) -> None:
        """Add drones (not yet airborne) at ``pos_m``."""
        k = len(pos_m)
        self.pos_m = np.vstack([self.pos_m, np.asarray(pos_m, dtype=np.float64).reshape(k, 3)])
        self.vel_mps = np.vstack([self.vel_mps, np.zeros((k, 3))])
        self.cmd_vel_mps = np.vstack([self.cmd_vel_mps, np.zeros((k, 3))])
        self.cmd_t_s = np.concatenate([self.cmd_t_s, np.full(k, np.nan)])
        self.airborne = np.concatenate([self.airborne, np.zeros(k, bool)])

    def take_commands(
        self, index: np.ndarray, kind: np.ndarray, vel_mps: np.ndarray, now_s: float
    ) -> np.ndarray:
        """Apply commands (later rows win); returns the indices told to LAND now."""
        if not len(index):
            return np.zeros(0, np.int64)
        v = np.where((kind == CommandKind.VELOCITY)[:, None], vel_mps, 0.0)
        # Never faster than the model allows, whatever a command says.
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        v = np.where(speed > MAX_SPEED_MPS, v * (MAX_SPEED_MPS / np.maximum(speed, 1e-12)), v)
        self.cmd_vel_mps[index] = v
        self.cmd_t_s[index] = now_s
        land = np.unique(index[(kind == CommandKind.LAND) & self.airborne[index]])
        self.airborne[land] = False
        self.vel_mps[land] = 0.0
        return land

    def step(self, dt_s: float, now_s: float) -> None:
        """Advance every airborne drone by ``dt_s``."""
        if dt_s <= 0:
            return
        a = self.airborne
        target = self.cmd_vel_mps[a]
        # Link-loss contract; never commanded (NaN) also means hover.
        quiet = ~(now_s - self.cmd_t_s[a] <= LINK_LOSS_HOLD_S)
        target[quiet] = 0.0
        v = self.vel_mps[a]
        dv = target - v
        n = np.linalg.norm(dv, axis=1, keepdims=True)
        reach = MAX_ACCEL_MPS2 * dt_s
        dv = np.where(n > reach, dv * (reach / np.maximum(n, 1e-12)), dv)
        v_new = v + dv
        self.pos_m[a] += 0.5 * (v + v_new) * dt_s
        self.vel_mps[a] = v_new


class SeparationMonitor:
    """Counts losses of separation among airborne drones (see the module docstring)."""

    def __init__(self, separation_m: float = SEPARATION_M) -> None:
        self.separation_m = separation_m
        self.losses = 0
        #: Closest centre-to-centre distance seen (m).
        self.min_distance_m = np.inf
        self._prev_pos: np.ndarray | None = None
        self._prev_air: np.ndarray | None = None
        self._inside: set[tuple[int, int]] = set()

    def check(self, pos_m: np.ndarray, airborne: np.ndarray) -> int:
        """Positions now; returns the losses that began since the last check."""
        pos_m = np.asarray(pos_m, dtype=np.float64)
        n = len(pos_m)
        prev = self._prev_pos
        if prev is None or len(prev) != n:
            prev = pos_m
            prev_air = airborne
        else:
            prev_air = self._prev_air if self._prev_air is not None else airborne
        self._prev_pos, self._prev_air = pos_m.copy(), airborne.copy()
        both = np.nonzero(airborne & prev_air)[0]
        if len(both) < 2:
            self._inside = set()
            return 0
        p1, p0 = pos_m[both], prev[both]
        moved = np.linalg.norm(p1 - p0, axis=1).max()
        tree = cKDTree(p1)
        pairs = tree.query_pairs(self.separation_m + 2 * moved, output_type="ndarray")
        if not len(pairs):
            self._inside = set()
            return 0
        i, j = pairs[:, 0], pairs[:, 1]
        # Relative motion is a straight segment from r0 to r1 over the interval.
        r0 = p0[i] - p0[j]
        r1 = p1[i] - p1[j]
        dr = r1 - r0
        dd = np.einsum("ij,ij->i", dr, dr)
        s = np.clip(-np.einsum("ij,ij->i", r0, dr) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        closest = np.linalg.norm(r0 + s[:, None] * dr, axis=1)
        self.min_distance_m = min(self.min_distance_m, float(closest.min()))
        close = closest < self.separation_m
        gi, gj = both[i[close]], both[j[close]]
        now_inside = set(zip(gi.tolist(), gj.tolist(), strict=True))
        new = len(now_inside - self._inside)
        self._inside = now_inside
        self.losses += new
        return new
