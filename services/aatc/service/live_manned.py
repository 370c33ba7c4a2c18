"""Manned aircraft heard live (an ADS-B feed), as the obstacles the reactive layer avoids.

Each aircraft is its last report: a position and a velocity at a time.
Between reports it is extrapolated in a straight line at that velocity, the
same motion model as a scenario's manned tracks between two vertices, and
its predicted track over the horizon goes to the APF next to theirs
(``Area._manned_prediction``).  The velocity is the one between the
aircraft's last two positions (at least ``MIN_DIFF_S`` apart); the reported
velocity (ground speed, track, vertical rate) is used only for an aircraft's
first position: positions are what separation is measured against, and a
reported track can disagree with them (the real flight in the feed's test
reports a track of 13 degrees while flying west).

An aircraft not heard for ``stale_after_s`` (:data:`STALE_AFTER_S`, 15 s by
default) is dropped: ADS-B positions come about twice a second, so 15 s
means the receiver lost it (out of range, landed, transponder off), and a
straight line that long from an aircraft that may be turning is no better
than a guess.  Times are Unix epoch seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aatc.geo.frame import LocalFrame
from aatc.reactive.apf import MannedObstacles
from aatc.wire.live_manned import LiveReport

__all__ = ["STALE_AFTER_S", "LiveManned"]

STALE_AFTER_S = 15.0
#: Two positions at least this far apart in time give the velocity (see the docstring).
MIN_DIFF_S = 0.2


@dataclass
class _Aircraft:
    t_s: float
    pos_m: np.ndarray  # (3,)
    vel_mps: np.ndarray  # (3,)


@dataclass
class LiveManned:
    frame: LocalFrame
    stale_after_s: float = STALE_AFTER_S
    aircraft: dict[str, _Aircraft] = field(default_factory=dict)
    #: Reports taken, and reports older than the aircraft's last (out of order), ignored.
    taken: int = 0
    old: int = 0

    def update(self, reports: list[LiveReport]) -> None:
        for r in reports:
            pos = self.frame.to_local(r.lng, r.lat, r.alt_m).reshape(3)
            prev = self.aircraft.get(r.icao24)
            if prev is not None and r.t_s <= prev.t_s:
                self.old += 1
                continue
            dt = r.t_s - prev.t_s if prev is not None else np.inf
            if prev is not None and MIN_DIFF_S <= dt <= self.stale_after_s:
                vel = (pos - prev.pos_m) / dt
            elif r.vel_enu is not None:
                vel = np.array(r.vel_enu, dtype=np.float64)
            elif prev is not None and dt <= self.stale_after_s:
                vel = prev.vel_mps
            else:
                vel = np.zeros(3)
            self.aircraft[r.icao24] = _Aircraft(r.t_s, pos, vel)
            self.taken += 1

    def expire(self, now_s: float) -> list[str]:
        """Drop the aircraft not heard for ``stale_after_s``, and those whose report is
        that far in the future (a feed whose clock is wrong: ``--stamp arrival``); ids."""
        gone = [k for k, a in self.aircraft.items() if abs(now_s - a.t_s) > self.stale_after_s]
        for k in gone:
            del self.aircraft[k]
        return gone

    def positions(self, now_s: float) -> dict[str, np.ndarray]:
        """Where each fresh aircraft is now (local metres), extrapolated."""
        self.expire(now_s)
        return {k: a.pos_m + a.vel_mps * (now_s - a.t_s) for k, a in self.aircraft.items()}

    def prediction(self, now_s: float, horizon_s: float, step_s: float = 2.0) -> MannedObstacles:
        """Predicted tracks from now over the horizon, as ``MannedObstacles``."""
        self.expire(now_s)
        if not self.aircraft:
            return MannedObstacles.empty()
        acs = list(self.aircraft.values())
        t = now_s + np.arange(0.0, horizon_s + step_s / 2, step_s)  # (S,)
        t_rep = np.array([a.t_s for a in acs])
        pos = np.array([a.pos_m for a in acs])
        vel = np.array([a.vel_mps for a in acs])
        track = pos[:, None, :] + vel[:, None, :] * (t[None, :, None] - t_rep[:, None, None])
        return MannedObstacles(track, vel)
