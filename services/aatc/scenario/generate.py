"""City scenarios from real airspace: delivery missions out of depots.

``generate_city`` builds a scenario of ``drones`` delivery missions in a
bounding box, reproducibly from ``seed`` (numpy's PCG64):

1. **Depots**: ``depots`` points drawn uniformly in the box (1 km inside its
   edges), at least ``2 * max_trip_m / 3`` apart, clear of every zone.
2. **Pads**: each depot's drones start from their own pad, on a square grid
   ``pad_spacing_m`` (60 m) apart round the depot (the suite's rule: no two
   starts within 60 m).
3. **Customers**: for each drone a point at a uniform distance in
   ``[min_trip_m, max_trip_m]`` and a uniform bearing from its pad, inside the
   box, at least ``clearance_m`` from every zone that applies in the altitude
   band and 40 m from every pad and other customer, and **reachable**: the
   planner the caller passes (``build_planner``: the commands pass the
   production one, ``aatc.planning.exact.ExactPlanner.build``, with the
   scenario's 30 m margin and the altitude rule of ``aatc.geo.bands``) finds a
   route there and back.  A
   draw that fails is redrawn (up to 200 times, then the drone is an error).
4. **Missions**: pad -> customer -> pad (``round_trip``) or pad -> customer, at
   one cruise altitude drawn uniformly in ``altitude_band_m``.
5. **Start times**: uniform over ``[1, 1 + window_s]`` seconds.
6. **Time limit**: the latest ``start + 2 x route / 5 m/s + 120 s``.

Manned aircraft (``aatc import adsb`` entries) are kept if they fly during
the run, after shifting them by ``manned_shift_s``.  Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import shapely

from aatc.constants import MAX_AREA_SIDE_M, MAX_SPEED_MPS
from aatc.geo.bands import bands_meet
from aatc.geo.frame import LocalFrame
from aatc.scenario.io import parse_scenario
from aatc.scenario.model import ScenarioSettings

__all__ = ["CityOptions", "GenerateError", "PlannerFactory", "generate_city"]


class _Plan(Protocol):
    ok: bool
    length_m: float


class _Planner(Protocol):
    def plan(self, start: np.ndarray, goal: np.ndarray) -> _Plan: ...


#: Builds the planner that checks every mission can be flown: ``(zones as local shapely
#: polygons, margin in metres, (xmin, ymin, xmax, ymax) bounds)`` -> an object whose
#: ``plan(start, goal)`` answers with ``ok`` and ``length_m`` (``ExactPlanner.build``).
PlannerFactory = Callable[[Sequence[Any], float, tuple[float, float, float, float]], _Planner]


class GenerateError(ValueError):
    """The options cannot give a valid scenario (box too big, no room for depots...)."""


@dataclass(frozen=True)
class CityOptions:
    drones: int
    seed: int
    bbox: tuple[float, float, float, float]  # W, S, E, N degrees
    altitude_band_m: tuple[float, float] = (30.0, 120.0)
    depots: int | None = None  # default: one per 40 drones
    min_trip_m: float = 600.0
    max_trip_m: float = 2500.0
    window_s: float = 900.0
    round_trip: bool = True
    pad_spacing_m: float = 60.0
    clearance_m: float = 60.0
    manned_shift_s: float = 0.0
    name: str = "Generated city scenario"


def _band_zones(features: list[dict[str, Any]], band: tuple[float, float]) -> list[int]:
    """Indices of the features that apply somewhere in the altitude band."""
    out = []
    for i, f in enumerate(features):
        p = f.get("properties") or {}
        lo = p.get("lowerM")
        hi = p.get("upperM")
        lo_a = np.array([-np.inf if lo is None else float(lo)])
        hi_a = np.array([np.inf if hi is None else float(hi)])
        if bands_meet(lo_a, hi_a, band[0], band[1])[0]:
            out.append(i)
    return out


def _local_polygons(frame: LocalFrame, features: list[dict[str, Any]]) -> list[shapely.Polygon]:
    polys = []
    for f in features:
        rings = f["geometry"]["coordinates"]
        ext = np.asarray(rings[0], dtype=np.float64)[:, :2]
        holes = [np.asarray(h, dtype=np.float64)[:, :2] for h in rings[1:]]
        polys.append(
            shapely.Polygon(
                frame.xy(ext[:, 0], ext[:, 1]), [frame.xy(h[:, 0], h[:, 1]) for h in holes]
            )
        )
    return polys


def generate_city(
    opts: CityOptions,
    nfz_features: list[dict[str, Any]],
    manned_entries: list[dict[str, Any]] | None = None,
    *,
    build_planner: PlannerFactory,
) -> tuple[dict[str, Any], list[str]]:
    """(scenario JSON object, notes) for ``opts``; see the module docstring."""
    if opts.drones < 1:
        raise GenerateError("--drones must be at least 1")
    w, s, e, n = opts.bbox
    if not (w < e and s < n):
        raise GenerateError(f"bad bounding box {opts.bbox}: want W < E and S < N")
    lo_alt, hi_alt = opts.altitude_band_m
    if not (0.0 <= lo_alt <= hi_alt <= 1000.0):
        raise GenerateError(
            f"bad altitude band {opts.altitude_band_m}: want 0 <= low <= high <= 1000"
        )
    rng = np.random.default_rng(opts.seed)
    frame = LocalFrame.around((w + e) / 2.0, (s + n) / 2.0)
    corners = frame.xy(np.array([w, e, e, w]), np.array([s, s, n, n]))
    x0, y0 = corners.min(axis=0)
    x1, y1 = corners.max(axis=0)
    if max(x1 - x0, y1 - y0) > MAX_AREA_SIDE_M:
        raise GenerateError(
            f"the box is {(x1 - x0) / 1000:.1f} km x {(y1 - y0) / 1000:.1f} km: at most "
            f"{MAX_AREA_SIDE_M / 1000:g} km a side"
        )
    settings = ScenarioSettings()
    zones_i = _band_zones(nfz_features, opts.altitude_band_m)
    polys = _local_polygons(frame, [nfz_features[i] for i in zones_i])
    bounds = (x0 - 1000.0, y0 - 1000.0, x1 + 1000.0, y1 + 1000.0)
    planner = build_planner(polys, settings.nfz_margin_m, bounds)
    forbidden = shapely.union_all([p.buffer(opts.clearance_m) for p in polys]) if polys else None
    if forbidden is not None:
        shapely.prepare(forbidden)

    def clear_of_zones(p: np.ndarray, extra_m: float = 0.0) -> bool:
        if forbidden is None:
            return True
        pt = shapely.Point(p)
        return not (forbidden.intersects(pt) or (extra_m and forbidden.distance(pt) < extra_m))

    k = opts.depots or max(1, math.ceil(opts.drones / 40))
    per = [opts.drones // k + (1 if i < opts.drones % k else 0) for i in range(k)]
    inset = 1000.0
    depots: list[np.ndarray] = []
    min_apart = 2.0 * opts.max_trip_m / 3.0
    for _ in range(20000):
        if len(depots) == k:
            break
        need = per[len(depots)]
        ring_m = opts.pad_spacing_m * (math.ceil(math.sqrt(need)) / 2.0 + 1.0)
        p = np.array([rng.uniform(x0 + inset, x1 - inset), rng.uniform(y0 + inset, y1 - inset)])
        far = all(np.hypot(*(p - d)) >= min_apart for d in depots)
        if far and clear_of_zones(p, ring_m * 1.5):
            depots.append(p)
    if len(depots) < k:
        raise GenerateError(f"no room for {k} depots {min_apart:.0f} m apart clear of the zones")

    pads: list[np.ndarray] = []
    depot_of: list[int] = []
    for di, d in enumerate(depots):
        side = math.ceil(math.sqrt(per[di]))
        offs = (np.arange(side) - (side - 1) / 2.0) * opts.pad_spacing_m
        grid = np.array([(a, b) for b in offs for a in offs])
        order = np.argsort(np.hypot(grid[:, 0], grid[:, 1]), kind="stable")
        for g in grid[order][: per[di]]:
            pads.append(d + g)
            depot_of.append(di)
    pads_a = np.array(pads)
    order = rng.permutation(len(pads_a))  # interleave depots in uid order
    pads_a = pads_a[order]
    depot_of = [depot_of[i] for i in order]

    alts = np.round(rng.uniform(lo_alt, hi_alt, opts.drones), 1)
    starts = np.round(1.0 + rng.uniform(0.0, opts.window_s, opts.drones))
    customers: list[np.ndarray] = []
    lengths: list[float] = []
    notes: list[str] = []
    for i in range(opts.drones):
        pad = pads_a[i]
        for _attempt in range(200):
            r = rng.uniform(opts.min_trip_m, opts.max_trip_m)
            a = rng.uniform(0.0, 2.0 * math.pi)
            c = pad + r * np.array([math.cos(a), math.sin(a)])
            if not (x0 <= c[0] <= x1 and y0 <= c[1] <= y1) or not clear_of_zones(c):
                continue
            if np.min(np.hypot(*(pads_a - c).T)) < 40.0:
                continue
            if customers and np.min(np.hypot(*(np.array(customers) - c).T)) < 40.0:
                continue
            out = planner.plan(pad, c)
            if not out.ok:
                continue
            length = out.length_m
            if opts.round_trip:
                back = planner.plan(c, pad)
                if not back.ok:
                    continue
                length += back.length_m
            customers.append(c)
            lengths.append(length)
            break
        else:
            raise GenerateError(f"drone {i}: no reachable customer found in 200 draws")

    drones = []
    width = len(str(opts.drones))
    for i in range(opts.drones):
        pts = [pads_a[i], customers[i]] + ([pads_a[i]] if opts.round_trip else [])
        xyz = np.array([[p[0], p[1], alts[i]] for p in pts])
        lla = frame.to_lnglatalt(xyz)
        drones.append(
            {
                "uid": f"dep{depot_of[i] + 1}-{i + 1:0{width}d}",
                "startTime": float(starts[i]),
                "waypoints": [
                    {
                        "lng": round(float(q[0]), 7),
                        "lat": round(float(q[1]), 7),
                        "alt": float(alts[i]),
                    }
                    for q in lla
                ],
            }
        )
    limit = float(
        math.ceil(
            max(
                st + 2.0 * ln / MAX_SPEED_MPS + 120.0
                for st, ln in zip(starts, lengths, strict=True)
            )
            / 10.0
        )
        * 10.0
    )
    manned = []
    for m in manned_entries or []:
        t0 = float(m["startTime"]) + opts.manned_shift_s
        dur = float(m["times"][-1]) if m.get("times") else 0.0
        if t0 < 0.0 or t0 > limit or (t0 + dur) < 0.0:
            notes.append(
                f"manned {m.get('uid')!r}: starts at {t0:.0f} s, outside 0..{limit:.0f} s: left out"
            )
            continue
        manned.append({**m, "startTime": round(t0, 3)})
    doc: dict[str, Any] = {
        "name": opts.name,
        "description": (
            f"{opts.drones} delivery drones from {k} depots (seed {opts.seed}), "
            f"{'round trips' if opts.round_trip else 'one way'} of "
            f"{opts.min_trip_m:.0f}-{opts.max_trip_m:.0f} m, starts over {opts.window_s:.0f} s, "
            f"cruise {lo_alt:g}-{hi_alt:g} m; {len(nfz_features)} no-fly zone(s), "
            f"{len(manned)} manned track(s)"
        ),
        "timeLimit": limit,
        "drones": drones,
        "noFlyZones": nfz_features,
        "mannedAviation": manned,
    }
    # The generator's output must be a valid scenario: check it as the loader would.
    parse_scenario(doc, "<generated>")
    return doc, notes
