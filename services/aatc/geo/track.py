"""Constant-speed motion along a polyline: the manned aircraft model.

A manned aircraft flies its waypoints in order at a constant speed from its
start time and leaves the airspace at the last one.  The bench uses this as
the truth; the service uses the same track (it is part of the environment the
service is given) to predict where each aircraft will be, so both agree by
construction.  Everything is vectorised over aircraft and times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PolylineTracks"]


@dataclass(frozen=True)
class PolylineTracks:
    """Several constant-speed polyline tracks, flattened into arrays.

    ``points_m`` holds every track's vertices back to back; track ``k`` owns
    ``points_m[start[k]:start[k] + count[k]]``.
    """

    uids: tuple[str, ...]
    points_m: np.ndarray  # (P, 3) local metres
    start: np.ndarray  # (K,) int index of each track's first vertex
    count: np.ndarray  # (K,) int vertices per track
    cum_m: np.ndarray  # (P,) distance along its own track at each vertex
    start_time_s: np.ndarray  # (K,)
    speed_mps: np.ndarray  # (K,)

    @classmethod
    def build(
        cls,
        uids: list[str],
        tracks_m: list[np.ndarray],
        start_time_s: list[float],
        speed_mps: list[float],
    ) -> PolylineTracks:
        if not tracks_m:
            z = np.zeros(0)
            return cls((), np.zeros((0, 3)), z.astype(int), z.astype(int), z, z, z)
        count = np.array([len(t) for t in tracks_m], dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        pts = np.concatenate([np.asarray(t, dtype=np.float64) for t in tracks_m])
        cum = np.concatenate(
            [
                np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(t, axis=0), axis=1))])
                for t in tracks_m
            ]
        )
        return cls(
            tuple(uids),
            pts,
            start,
            count,
            cum,
            np.asarray(start_time_s, dtype=np.float64),
            np.asarray(speed_mps, dtype=np.float64),
        )

    def __len__(self) -> int:
        return len(self.uids)

    @property
    def length_m(self) -> np.ndarray:
        return self.cum_m[self.start + self.count - 1] if len(self) else np.zeros(0)

    @property
    def end_time_s(self) -> np.ndarray:
        """When each aircraft reaches its last waypoint and leaves."""
        return self.start_time_s + self.length_m / self.speed_mps

    def state_at(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and airborne flags of every track at time(s) ``t_s``.

        ``t_s`` is a scalar or an array broadcastable to ``(..., K)``; results
        have shape ``(..., K, 3)`` and ``(..., K)``.  Outside its flight time an
        aircraft is not airborne and its position is its nearest end point.
        """
        t = np.asarray(t_s, dtype=np.float64)[..., None]
        s = (t - self.start_time_s) * self.speed_mps
        airborne = (s >= 0.0) & (s <= self.length_m)
        s = np.clip(s, 0.0, self.length_m)
        pos = np.empty((*s.shape, 3))
        vel = np.zeros((*s.shape, 3))
        # Per track a searchsorted over its own vertices; K is small (aircraft
        # in one area), the time axis is what gets vectorised.
        for j in range(len(self)):
            a, n = self.start[j], self.count[j]
            cum = self.cum_m[a : a + n]
            pts = self.points_m[a : a + n]
            sj = s[..., j]
            seg = np.clip(np.searchsorted(cum, sj, side="right") - 1, 0, n - 2)
            seg_len = cum[seg + 1] - cum[seg]
            frac = np.where(seg_len > 0, (sj - cum[seg]) / np.where(seg_len > 0, seg_len, 1), 0.0)
            d = pts[seg + 1] - pts[seg]
            pos[..., j, :] = pts[seg] + frac[..., None] * d
            unit = d / np.where(seg_len > 0, seg_len, 1.0)[..., None]
            vel[..., j, :] = unit * self.speed_mps[j]
        vel[~airborne] = 0.0
        return pos, vel, airborne
