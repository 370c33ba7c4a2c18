"""Motion along time-stamped polylines: the manned aircraft model.

A manned aircraft flies its vertices in order and leaves the airspace at the
last one.  Each vertex has a time: either given (an ADS-B track, the
``times`` of a ``mannedAviation`` entry) or derived from one constant speed
along the polyline (the 2017 model: ``startTime`` plus distance / ``speed``).
Between two vertices the aircraft moves in a straight line at constant
velocity, so a constant-speed track and a time-stamped one are the same
model.  The bench uses this as the truth; the service uses the same tracks
(they are part of the environment it is given) to predict where each
aircraft will be, so both agree by construction.  Everything is vectorised
over aircraft and times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["PolylineTracks"]


@dataclass(frozen=True)
class PolylineTracks:
    """Several time-stamped polyline tracks, flattened into arrays.

    ``points_m`` holds every track's vertices back to back; track ``k`` owns
    ``points_m[start[k]:start[k] + count[k]]`` and ``times_s`` (absolute,
    strictly increasing within a track) gives when it is at each.
    """

    uids: tuple[str, ...]
    points_m: np.ndarray  # (P, 3) local metres
    start: np.ndarray  # (K,) int index of each track's first vertex
    count: np.ndarray  # (K,) int vertices per track
    cum_m: np.ndarray  # (P,) distance along its own track at each vertex
    times_s: np.ndarray  # (P,) absolute time at each vertex

    @classmethod
    def build(
        cls,
        uids: list[str],
        tracks_m: list[np.ndarray],
        start_time_s: list[float],
        speed_mps: list[float],
        offsets_s: Sequence[Sequence[float] | None] | None = None,
    ) -> PolylineTracks:
        """Tracks from vertices; ``offsets_s[k]`` (seconds after the start, one per vertex)
        time-stamps track ``k``, else it flies at ``speed_mps[k]``."""
        if not tracks_m:
            z = np.zeros(0)
            return cls((), np.zeros((0, 3)), z.astype(int), z.astype(int), z, z)
        count = np.array([len(t) for t in tracks_m], dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        pts = np.concatenate([np.asarray(t, dtype=np.float64) for t in tracks_m])
        cums = [
            np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(t, axis=0), axis=1))])
            for t in tracks_m
        ]
        times = []
        for k, cum in enumerate(cums):
            off = offsets_s[k] if offsets_s is not None else None
            if off is not None:
                rel = np.asarray(off, dtype=np.float64)
                if rel.shape != cum.shape or np.any(np.diff(rel) <= 0):
                    raise ValueError(
                        f"track {uids[k]!r}: times must be one per vertex, strictly increasing"
                    )
            else:
                rel = cum / float(speed_mps[k])
            times.append(float(start_time_s[k]) + rel - (rel[0] if off is not None else 0.0))
        return cls(tuple(uids), pts, start, count, np.concatenate(cums), np.concatenate(times))

    def __len__(self) -> int:
        return len(self.uids)

    @property
    def length_m(self) -> np.ndarray:
        return self.cum_m[self.start + self.count - 1] if len(self) else np.zeros(0)

    @property
    def start_time_s(self) -> np.ndarray:
        return self.times_s[self.start] if len(self) else np.zeros(0)

    @property
    def end_time_s(self) -> np.ndarray:
        """When each aircraft reaches its last waypoint and leaves."""
        return self.times_s[self.start + self.count - 1] if len(self) else np.zeros(0)

    def state_at(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and airborne flags of every track at time(s) ``t_s``.

        ``t_s`` is a scalar or an array broadcastable to ``(..., K)``; results
        have shape ``(..., K, 3)`` and ``(..., K)``.  Outside its flight time an
        aircraft is not airborne and its position is its nearest end point.
        """
        t = np.broadcast_to(
            np.asarray(t_s, dtype=np.float64)[..., None], (*np.shape(t_s), len(self))
        )
        airborne = (t >= self.start_time_s) & (t <= self.end_time_s)
        pos = np.empty((*t.shape, 3))
        vel = np.zeros((*t.shape, 3))
        # Per track a searchsorted over its own vertex times; K is small
        # (aircraft in one area), the time axis is what gets vectorised.
        for j in range(len(self)):
            a, n = self.start[j], self.count[j]
            tt = self.times_s[a : a + n]
            pts = self.points_m[a : a + n]
            tj = np.clip(t[..., j], tt[0], tt[-1])
            seg = np.clip(np.searchsorted(tt, tj, side="right") - 1, 0, n - 2)
            dt = tt[seg + 1] - tt[seg]
            frac = (tj - tt[seg]) / dt
            d = pts[seg + 1] - pts[seg]
            pos[..., j, :] = pts[seg] + frac[..., None] * d
            vel[..., j, :] = d / dt[..., None]
        vel[~airborne] = 0.0
        return pos, vel, airborne
