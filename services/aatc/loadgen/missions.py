"""Where the load generator's drones fly: pluggable mission sources.

A source gives the service's environment (a scenario document: its no-fly
zones and the area the route planner covers) and one mission per drone
(waypoints, lng/lat/alt, start first).  Two sources:

* ``RandomCityMissions``: straight missions in a box over London, origins and
  destinations clear of every no-fly zone of the scenario suite (by
  ``clearance_m`` beyond the planner's margin), no two origins (and no two
  destinations) within ``spacing_m`` of each other, each at one cruise
  altitude; reproducible from the seed.
* ``ScenarioMissions``: the drones of a scenario file, e.g. one written by
  ``aatc scenario generate`` (the file is also the environment); every drone
  flies from the start, whatever its ``startTime``.

A drone that lands is given its next mission by ``renew``.  Pure: no I/O
beyond reading the files named.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy.spatial import cKDTree

from aatc.geo import LocalFrame
from aatc.scenario.io import ScenarioError, load_scenario, parse_scenario, scenario_to_json
from aatc.service.environment import Environment

__all__ = [
    "MissionError",
    "MissionSource",
    "RandomCityMissions",
    "ScenarioMissions",
    "suite_zones",
]

#: The scenario suite's city: central London.
LONDON = (-0.1500, 51.5050)
#: Zones of the suite this far (m) from the box centre are left out (other cities).
_ZONE_REACH_M = 30_000.0


class MissionError(ValueError):
    """The options cannot give the missions asked for; the message says why."""


class MissionSource(Protocol):
    """What the engine needs of a mission source."""

    #: A short description for the report.
    description: str

    def environment(self) -> dict[str, Any]:
        """The scenario document the service's environment is loaded from."""
        ...

    def missions(self, n: int) -> list[np.ndarray]:
        """``n`` missions, each (K >= 2, 3) lng/lat/alt, start first."""
        ...

    def renew(self, index: int, pos_lla: np.ndarray) -> np.ndarray:
        """Drone ``index`` landed at ``pos_lla``: its next mission, starting there."""
        ...


def suite_zones(folder: str | Path, centre: tuple[float, float] = LONDON) -> list[dict[str, Any]]:
    """The no-fly zones of every scenario in ``folder`` near ``centre``, once each."""
    frame = LocalFrame.around(*centre)
    seen: set[str] = set()
    zones: list[dict[str, Any]] = []
    for path in sorted(Path(folder).glob("*.json")):
        try:
            sc = load_scenario(path)
        except ScenarioError:
            continue  # a broken or multi-scenario file is not a source of zones
        doc = scenario_to_json(sc)
        for z in doc.get("noFlyZones", []):
            ring = np.asarray(z["geometry"]["coordinates"][0], dtype=np.float64)
            far = np.abs(frame.xy(ring[:, 0], ring[:, 1])).max()
            key = json.dumps(z["geometry"], sort_keys=True)
            if key in seen or far > _ZONE_REACH_M:
                continue
            seen.add(key)
            zones.append(z)
    return zones


def _spread(
    rng: np.random.Generator,
    n: int,
    sample: Any,
    ok: Any,
    spacing_m: float,
    what: str,
    rounds: int = 60,
) -> np.ndarray:
    """``n`` points from ``sample(k)`` that pass ``ok`` and keep ``spacing_m`` apart."""
    chosen = np.zeros((0, 2))
    for _ in range(rounds):
        need = n - len(chosen)
        if need <= 0:
            break
        cand = sample(2 * need + 16)
        cand = cand[ok(cand)]
        if len(chosen) and len(cand):
            d, _ = cKDTree(chosen).query(cand, distance_upper_bound=spacing_m)
            cand = cand[~np.isfinite(d)]
        # Among themselves: keep the first of every close pair.
        if len(cand) > 1:
            pairs = cKDTree(cand).query_pairs(spacing_m, output_type="ndarray")
            drop = np.zeros(len(cand), bool)
            for a, b in pairs:  # candidates of one round, not drones per tick
                if not drop[a]:
                    drop[b] = True
            cand = cand[~drop]
        chosen = np.vstack([chosen, cand[:need]])
    if len(chosen) < n:
        raise MissionError(
            f"cannot place {n} {what} {spacing_m:g} m apart clear of the zones "
            f"(placed {len(chosen)}): use a bigger box or fewer drones"
        )
    return chosen


@dataclass
class RandomCityMissions:
    """Straight city missions over the suite's London zones (see the module docstring)."""

    zones: list[dict[str, Any]]
    seed: int = 1
    centre: tuple[float, float] = LONDON
    half_width_m: float = 8_000.0
    min_trip_m: float = 2_000.0
    max_trip_m: float = 6_000.0
    alt_band_m: tuple[float, float] = (40.0, 120.0)
    spacing_m: float = 40.0
    clearance_m: float = 40.0

    def __post_init__(self) -> None:
        self.description = (
            f"random London missions (seed {self.seed}, {len(self.zones)} zones, "
            f"{2 * self.half_width_m / 1000:g} km box, trips {self.min_trip_m / 1000:g}-"
            f"{self.max_trip_m / 1000:g} km)"
        )
        self.frame = LocalFrame.around(*self.centre)
        self._rng = np.random.default_rng(self.seed)
        self._doc = self._environment_doc()
        self._env = Environment.from_scenario(parse_scenario(self._doc, source="loadtest env"))
        self._clear_m = self._env.settings.nfz_margin_m + self.clearance_m
        self._alt: np.ndarray = np.zeros(0)

    def _environment_doc(self) -> dict[str, Any]:
        h = self.half_width_m
        # Two corner drones only set the planner's area (the service registers none).
        corners = self.frame.to_lnglatalt(np.array([[-h, -h, 60.0], [h, h, 60.0]]))
        drones = [
            {
                "uid": f"corner{i}",
                "startTime": 0,
                "waypoints": [
                    {"lng": float(p[0]), "lat": float(p[1]), "alt": 60.0}
                    for p in corners[[i, 1 - i]]
                ],
            }
            for i in range(2)
        ]
        return {
            "name": "loadtest: London",
            "timeLimit": 3600,
            "drones": drones,
            "noFlyZones": self.zones,
        }

    def environment(self) -> dict[str, Any]:
        return self._doc

    def _free(self, xy: np.ndarray) -> np.ndarray:
        h = self.half_width_m
        inside = (np.abs(xy) <= h).all(axis=1)
        d = self._env.grid.distance_to_nfz(xy)
        return inside & (d >= self._clear_m)

    def _sample_box(self, k: int) -> np.ndarray:
        return self._rng.uniform(-self.half_width_m, self.half_width_m, (k, 2))

    def _goals_from(self, start: np.ndarray) -> np.ndarray:
        """One goal per start at a uniform distance and bearing, clear and spaced."""
        out = np.full_like(start, np.nan)
        todo = np.arange(len(start))
        placed = np.zeros((0, 2))
        for _ in range(60):
            if not len(todo):
                break
            r = self._rng.uniform(self.min_trip_m, self.max_trip_m, len(todo))
            a = self._rng.uniform(0.0, 2 * np.pi, len(todo))
            cand = start[todo] + np.column_stack([r * np.cos(a), r * np.sin(a)])
            good = self._free(cand)
            if len(placed) and good.any():
                d, _ = cKDTree(placed).query(cand, distance_upper_bound=self.spacing_m)
                good &= ~np.isfinite(d)
            # Keep only one of several new goals that land close together.
            if good.sum() > 1:
                g = np.nonzero(good)[0]
                for _a, b_ in cKDTree(cand[g]).query_pairs(self.spacing_m, output_type="ndarray"):
                    good[g[b_]] = False
            out[todo[good]] = cand[good]
            placed = np.vstack([placed, cand[good]])
            todo = todo[~good]
        if len(todo):
            raise MissionError(
                f"no clear goal {self.min_trip_m:g}-{self.max_trip_m:g} m away for "
                f"{len(todo)} drones: use a bigger box or shorter trips"
            )
        return out

    def missions(self, n: int) -> list[np.ndarray]:
        if n < 1:
            raise MissionError("the number of drones must be at least 1")
        start = _spread(
            self._rng, n, self._sample_box, self._free, self.spacing_m, "origins", rounds=80
        )
        goal = self._goals_from(start)
        self._alt = self._rng.uniform(*self.alt_band_m, n)
        a = self.frame.to_lnglatalt(np.column_stack([start, self._alt]))
        b = self.frame.to_lnglatalt(np.column_stack([goal, self._alt]))
        return [np.vstack([a[i], b[i]]) for i in range(n)]

    def renew(self, index: int, pos_lla: np.ndarray) -> np.ndarray:
        p = np.asarray(pos_lla, dtype=np.float64).reshape(3)
        start = self.frame.xy(np.array([p[0]]), np.array([p[1]]))
        goal = self._goals_from(start)
        b = self.frame.to_lnglatalt(np.array([[goal[0, 0], goal[0, 1], p[2]]]))[0]
        return np.vstack([p, b])


@dataclass
class ScenarioMissions:
    """The drones of a scenario file (see the module docstring)."""

    path: str

    def __post_init__(self) -> None:
        try:
            sc = load_scenario(self.path)
        except ScenarioError as exc:
            raise MissionError(str(exc)) from None
        self._doc = scenario_to_json(sc)
        self._wps = [
            np.array([[w.lng, w.lat, w.alt] for w in d.waypoints], dtype=np.float64)
            for d in sc.drones
        ]
        self.description = f"the {len(self._wps)} drones of {self.path} ({sc.name})"

    def environment(self) -> dict[str, Any]:
        return self._doc

    def missions(self, n: int) -> list[np.ndarray]:
        if n > len(self._wps):
            raise MissionError(
                f"{self.path}: has {len(self._wps)} drones, {n} asked for "
                "(generate a bigger scenario, or ask for fewer drones)"
            )
        return [w.copy() for w in self._wps[:n]]

    def renew(self, index: int, pos_lla: np.ndarray) -> np.ndarray:
        # Back the way it came: its goals in reverse, ending at its start.
        back = self._wps[index][::-1]
        return np.vstack([np.asarray(pos_lla, dtype=np.float64).reshape(1, 3), back[1:]])
