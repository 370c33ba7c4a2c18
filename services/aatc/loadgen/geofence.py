"""A zone added in the middle of a load test: who it concerns, how fast they are steered
round it, and whether anyone flies in.

The load generator adds one live zone (``aatc airspace``'s message, as an operator) while
its drones fly in real time, and ``ZoneProbe`` judges what follows from the drones' side:

* **Affected**: a drone flying, outside the zone, whose commanded leg (its position to the
  waypoint its last command steered to) crosses the zone when the zone is sent.
* **Commanded round it**: the first command after that whose waypoint is another than
  before and whose leg (from where the drone is then) no longer crosses the zone, or
  that holds the drone where it is (HOLD: a drone whose goal is in the zone has no way
  round it); the time from sending the zone to that command's arrival is the drone's
  answer time.
* **Intrusions**: a drone outside the zone when it was sent that is later inside it,
  counted apart for drones that were within ``near_m`` of it then (20 m: two seconds at
  full speed, about what the answer takes; one that close may be in before any command
  can reach it) and for the others, which no answer excuses.

Pure (numpy and shapely over local metres); the engine feeds it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

__all__ = ["ZoneProbe"]

#: A waypoint closer than this to the old one is the same waypoint (m).
_SAME_WP_M = 1.0


class ZoneProbe:
    """One zone, in the load test's local frame; ``arm`` when it is sent."""

    def __init__(self, polygon_m: shapely.Polygon, near_m: float = 20.0) -> None:
        self.polygon = polygon_m
        self.near_m = near_m
        self._near = np.zeros(0, bool)
        shapely.prepare(self.polygon)
        self.sent_s: float | None = None
        self.reply_s: float | None = None
        self.reply_error = ""
        self._affected = np.zeros(0, bool)
        self._outside = np.zeros(0, bool)
        self._old_wp = np.zeros((0, 3))
        self._answer_s = np.zeros(0)
        self._intruded = np.zeros(0, bool)
        self._held = np.zeros(0, bool)

    def _crosses(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """(K,) bool: the segments a -> b ((K, 3) metres) cross the zone (in 2-D)."""
        if not len(a_m):
            return np.zeros(0, bool)
        lines = shapely.linestrings(np.stack([a_m[:, :2], b_m[:, :2]], axis=1))
        return shapely.intersects(self.polygon, lines)

    def arm(self, t_s: float, pos_m: np.ndarray, airborne: np.ndarray, wp_m: np.ndarray) -> None:
        """The zone is sent at ``t_s``: note who it concerns."""
        n = len(pos_m)
        self.sent_s = t_s
        self._outside = ~shapely.contains_xy(self.polygon, pos_m[:, 0], pos_m[:, 1])
        pts = shapely.points(pos_m[:, :2])
        self._near = self._outside & (shapely.distance(self.polygon, pts) <= self.near_m)
        has_wp = np.isfinite(wp_m).all(axis=1)
        cand = np.flatnonzero(airborne & self._outside & has_wp)
        self._affected = np.zeros(n, bool)
        self._affected[cand[self._crosses(pos_m[cand], wp_m[cand])]] = True
        self._old_wp = wp_m.copy()
        self._answer_s = np.full(n, np.nan)
        self._intruded = np.zeros(n, bool)
        self._held = np.zeros(n, bool)

    def commands(
        self,
        t_s: float,
        index: np.ndarray,
        wp_m: np.ndarray,
        pos_m: np.ndarray,
        hold: np.ndarray | None = None,
    ) -> None:
        """Commands for drones ``index`` arrived at ``t_s``: their waypoints ``wp_m`` and
        the drones' positions ``pos_m`` ((K, 3) each, row for row with ``index``), and
        which of them are HOLD (``hold``, (K,) bool)."""
        if self.sent_s is None or not len(index):
            return
        open_ = self._affected[index] & np.isnan(self._answer_s[index])
        if not open_.any():
            return
        i = index[open_]
        wp = wp_m[open_]
        at = pos_m[open_]
        moved = np.linalg.norm(wp[:, :2] - self._old_wp[i, :2], axis=1) > _SAME_WP_M
        ok = np.isfinite(wp).all(axis=1) & moved
        ok[ok] = ~self._crosses(at[ok], wp[ok])
        held = np.zeros(len(i), bool) if hold is None else hold[open_] & ~ok
        self._held[i[held]] = True
        ok |= held
        self._answer_s[i[ok]] = t_s - self.sent_s

    def check(self, pos_m: np.ndarray, airborne: np.ndarray) -> None:
        """Note the drones that were outside and are inside now."""
        if self.sent_s is None:
            return
        inside = shapely.contains_xy(self.polygon, pos_m[:, 0], pos_m[:, 1])
        self._intruded |= inside & airborne & self._outside

    def result(self, within_s: float = 2.0) -> dict[str, Any]:
        """The figures: affected drones, their answer times, intrusions."""
        ans = self._answer_s[self._affected]
        got = ans[np.isfinite(ans)]

        def pct(q: float) -> float | None:
            return round(float(np.percentile(got, q)) * 1000.0, 1) if len(got) else None

        return {
            "sent_s": None if self.sent_s is None else round(self.sent_s, 3),
            "reply_s": None if self.reply_s is None else round(self.reply_s, 3),
            "reply_error": self.reply_error,
            "area_m2": round(float(self.polygon.area), 1),
            "affected": int(self._affected.sum()),
            "commanded_round": len(got),
            "of_them_held": int(self._held[self._affected].sum()),
            "within_s": within_s,
            "commanded_within": int((got <= within_s).sum()),
            "answer_p50_ms": pct(50),
            "answer_p99_ms": pct(99),
            "answer_max_ms": round(float(got.max()) * 1000.0, 1) if len(got) else None,
            "intrusions": int((self._intruded & ~self._near).sum()),
            "near_m": self.near_m,
            "intrusions_from_near": int((self._intruded & self._near).sum()),
        }
