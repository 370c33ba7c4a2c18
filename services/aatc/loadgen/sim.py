"""The load generator's drones: vectorised physics and the separation check.

Every drone flies the drone model of ``aatc.drone``: its last command (velocity,
at most ``max_accel_mps2`` of change), the link-loss rule (no new command for
``link_loss_hold_s``: brake and hover), hovers until its first command, and
lands (stops, leaves the airspace) on LAND.  Positions are local metres.

The separation check is exact for straight motion between two checks: the
candidate pairs within ``SEPARATION_M`` plus the distance both can close in
one interval come from one k-d tree, and each candidate's closest approach
over the interval is computed in closed form (``aatc.drone.closest_approach``,
as the bench does), so a pass that dips below 10 m between two checks is
still seen.  A loss is counted once per pair each time the pair comes closer
than ``SEPARATION_M``.  Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from aatc.constants import SEPARATION_M
from aatc.drone import clip_speed, closest_approach, link_loss_target, step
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
        self.cmd_vel_mps[index] = clip_speed(v)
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
        # Link-loss rule; never commanded (NaN) also means hover.
        target = link_loss_target(self.cmd_vel_mps[a], self.cmd_t_s[a], now_s)
        self.pos_m[a], self.vel_mps[a], _ = step(self.pos_m[a], self.vel_mps[a], target, dt_s)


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
        # Both drones of a pair move in a straight line between the two checks.
        _, closest = closest_approach(p0[i], p1[i], p0[j], p1[j])
        self.min_distance_m = min(self.min_distance_m, float(closest.min()))
        close = closest < self.separation_m
        gi, gj = both[i[close]], both[j[close]]
        now_inside = set(zip(gi.tolist(), gj.tolist(), strict=True))
        new = len(now_inside - self._inside)
        self._inside = now_inside
        self.losses += new
        return new
