"""Scenarios for a region: the long-range planner as a scenario's route planner.

A region scenario (``settings.region``, ``docs/scenario-format.md``) may span more than
the grid planner's 40 km area.  Its drones are then routed the way ``aatc route`` routes
London to Oxford: A* over the patch-edge cost matrices of a store, finished by the exact
planner in the first and last patch (``aatc.planning.longrange``).  This module holds what
ties that planner to a scenario:

* ``LongRangeRoutePlanner``: the long-range planner behind the interface the service core
  plans legs with (``LegPlanner``, as ``RoutePlanner``): metres in the scenario's one frame
  in and out, lng/lat in between.  Its failures are statuses with their reasons (a start
  outside the stored patches is ``outside_grid``, naming the patch), so the service tells
  that drone to HOLD and says why; the other drones fly on.
* ``region_bbox``, ``scenario_zones``, ``region_params`` and ``build_region_store``: the
  store a scenario is flown over when none is given, precomputed from the scenario's own
  zones over the box of its waypoints plus ``STORE_PADDING_M``.
* ``served_region_issues``: a scenario checked against the region a store serves (every
  drone waypoint and ``move`` target in a stored patch, every zone among the store's, the
  store's margin at least the scenario's), each problem a ``ScenarioIssue`` naming the JSON
  path and the drone, as the scenario loader's own.

Pure apart from the store (read by the planner and the check, written by the build).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from typing import TextIO

import numpy as np
import shapely

from aatc.geo.frame import LocalFrame
from aatc.planning.longrange import LongRangePlanner
from aatc.planning.patches import DEFAULT_PRECISION, DEFAULT_SPACING_M, PatchId, PatchParams
from aatc.planning.precompute import PrecomputeResult, precompute
from aatc.planning.result import PlanResult, PlanStatus, as_point, failure, polyline_length
from aatc.planning.store import PatchStore, StoreError
from aatc.scenario.io import ScenarioIssue
from aatc.scenario.model import Scenario, Waypoint

__all__ = [
    "STORE_PADDING_M",
    "LongRangeRoutePlanner",
    "build_region_store",
    "region_bbox",
    "region_params",
    "scenario_zones",
    "served_region_issues",
]

#: Room round a scenario's waypoints that a store built for it covers (the grid planner's
#: padding is 1 km; patches are whole cells round the box besides).
STORE_PADDING_M = 2_000.0
#: Metres per degree of latitude, rounded down: a padding in degrees is never too small.
_M_PER_DEG = 110_000.0
#: A scenario zone counts as one of the store's when it lies within this of their union
#: (degrees: about 1 cm; GeoJSON round trips move coordinates by far less).
_ZONE_TOLERANCE_DEG = 1e-7


class LongRangeRoutePlanner:
    """Plans one leg at a time over a patch store, in a scenario's frame (metres).

    ``plan(start_xy, goal_xy, alt_m)`` is ``RoutePlanner.plan``'s interface, so the service
    core (``aatc.service.area.Area``) takes it in place of the grid planner.  The store's
    matrices ignore altitude bands (every zone is avoided at every height: the safe side), so
    ``alt_m`` is accepted and not used.  Single-threaded, as the service core is.
    """

    def __init__(self, planner: LongRangePlanner, frame: LocalFrame) -> None:
        self.planner = planner
        self.frame = frame
        self.algorithm = "long-range"
        #: The patches the store holds: the region it serves.  A leg with an end outside
        #: them gets no route, even one short enough to plan directly: the store's zones
        #: are known only there.
        self.served = frozenset(planner.store.geohashes())

    def plan(
        self,
        start_xy: object,
        goal_xy: object,
        alt_m: tuple[float, float] | float | None = None,
    ) -> PlanResult:
        s = as_point(start_xy, "start")
        g = as_point(goal_xy, "goal")
        ends = self.frame.to_lnglatalt(np.stack([s, g]))[:, :2]
        for what, p in (("start", ends[0]), ("goal", ends[1])):
            pid = PatchId.containing(float(p[0]), float(p[1]), self.planner.params)
            if pid.geohash not in self.served:
                return failure(
                    PlanStatus.OUTSIDE_GRID,
                    f"outside the region the store serves: {what} ({p[0]:.6f}, {p[1]:.6f}) "
                    f"lies in patch {pid.geohash}, which is not in the store "
                    f"{self.planner.store.path}",
                )
        try:
            res = self.planner.route(ends[0], ends[1])
        except StoreError as exc:  # a damaged patch: this drone holds, the message says why
            return failure(PlanStatus.UNREACHABLE, f"the patch store cannot be read: {exc}")
        if not res.ok:
            message = res.message
            if res.status is PlanStatus.OUTSIDE_GRID:
                message = f"outside the region the store serves: {message}"
            return failure(res.status, message, res.expanded)
        xy = self.frame.xy(res.route[:, 0], res.route[:, 1]).reshape(-1, 2)
        xy[0], xy[-1] = s, g  # the exact ends, not their lng/lat round trip
        return PlanResult(
            PlanStatus.OK,
            xy,
            polyline_length(xy),
            res.expanded,
            0,
            f"long-range ({res.method}, {len(res.patches)} patch(es))",
        )


# --- the store a scenario is flown over ---------------------------------------------------


def _drone_points(scenario: Scenario) -> Iterator[tuple[int, str, Waypoint]]:
    """(drone index, JSON path below the drone, waypoint) of every waypoint and target."""
    for i, d in enumerate(scenario.drones):
        for j, w in enumerate(d.waypoints):
            yield i, f"waypoints[{j}]", w
        for j, a in enumerate(d.actions):
            if a.target is not None:
                yield i, f"actions[{j}].target", a.target


def region_bbox(
    scenario: Scenario, padding_m: float = STORE_PADDING_M
) -> tuple[float, float, float, float]:
    """(west, south, east, north): the box of the drones' waypoints and ``move`` targets,
    grown by ``padding_m`` on every side (at least that much: degrees of longitude are
    taken at the box's latitude farthest from the equator)."""
    pts = np.array([(w.lng, w.lat) for _, _, w in _drone_points(scenario)], dtype=np.float64)
    if not len(pts):
        raise ValueError(f"scenario {scenario.name!r} has no drones: no region to cover")
    w, s = pts.min(axis=0)
    e, n = pts.max(axis=0)
    dlat = padding_m / _M_PER_DEG
    lat = min(max(abs(s), abs(n)) + dlat, 89.0)
    dlng = padding_m / (_M_PER_DEG * math.cos(math.radians(lat)))
    return (
        float(max(w - dlng, -180.0)),
        float(max(s - dlat, -90.0)),
        float(min(e + dlng, 180.0)),
        float(min(n + dlat, 90.0)),
    )


def scenario_zones(scenario: Scenario) -> list[shapely.Polygon]:
    """The scenario's no-fly zones as lng/lat polygons (altitude bands dropped: a store
    avoids every zone at every height)."""
    return [shapely.Polygon(z.exterior, z.holes) for z in scenario.no_fly_zones]


def region_params(
    scenario: Scenario, precision: int = DEFAULT_PRECISION, spacing_m: float = DEFAULT_SPACING_M
) -> PatchParams:
    """The patch parameters of a store built for ``scenario``: its NFZ margin."""
    return PatchParams(precision, spacing_m, scenario.settings.nfz_margin_m)


def build_region_store(
    store_dir: str,
    scenario: Scenario,
    params: PatchParams,
    workers: int = 1,
    progress: TextIO | None = sys.stderr,
) -> PrecomputeResult:
    """Precompute the patches of ``region_bbox(scenario)`` from the scenario's zones into
    ``store_dir`` (``aatc.planning.precompute``: progress on ``progress``, resumable)."""
    return precompute(
        store_dir,
        region_bbox(scenario),
        scenario_zones(scenario),
        params,
        workers=workers,
        progress=progress,
    )


# --- a scenario against the region a store serves -----------------------------------------


def _zone_paths(scenario: Scenario, prefix: str) -> list[str]:
    """The file's JSON path of each zone (a MultiPolygon's parts share their feature's)."""
    out: list[str] = []
    feature = -1
    for z in scenario.no_fly_zones:
        part = z.properties.get("multiPolygonPart")
        if not (isinstance(part, int) and part > 1 and "multiPolygonParts" in z.properties):
            feature += 1
        out.append(f"{prefix}noFlyZones[{feature}]")
    return out


def _served_text(names: list[str], params: PatchParams) -> str:
    b = np.array([PatchId.from_geohash(g).bounds(params) for g in names])
    return (
        f"{len(names)} patch(es) over lng {b[:, 0].min():.4f}..{b[:, 2].max():.4f}, "
        f"lat {b[:, 1].min():.4f}..{b[:, 3].max():.4f}"
    )


def served_region_issues(
    scenario: Scenario, store: PatchStore, prefix: str = ""
) -> list[ScenarioIssue]:
    """Every way ``scenario`` does not fit the region ``store`` serves (empty: it fits).

    ``prefix`` starts every path (``"[2]."`` for the third scenario of an array file).
    """
    params = store.params
    names = store.geohashes()
    stored = set(names)
    where = (
        f"the region the store {store.path} serves ({_served_text(names, params)})"
        if names
        else f"the store {store.path}, which holds no patches"
    )
    issues: list[ScenarioIssue] = []
    for i, below, w in _drone_points(scenario):
        pid = PatchId.containing(w.lng, w.lat, params)
        if pid.geohash not in stored:
            issues.append(
                ScenarioIssue(
                    f"{prefix}drones[{i}].{below}",
                    f"drone {scenario.drones[i].uid!r}: lies in patch {pid.geohash}, outside "
                    f"{where}",
                )
            )
    margin = scenario.settings.nfz_margin_m
    if params.margin_m < margin:
        issues.append(
            ScenarioIssue(
                f"{prefix}settings.nfzMarginM",
                f"the store {store.path} keeps routes {params.margin_m:g} m from the zones, "
                f"less than this scenario's margin of {margin:g} m",
            )
        )
    zones = scenario_zones(scenario)
    if zones:
        theirs = store.nfz()
        union = shapely.union_all(list(theirs)).buffer(_ZONE_TOLERANCE_DEG) if theirs else None
        for path, z, spec in zip(
            _zone_paths(scenario, prefix), zones, scenario.no_fly_zones, strict=True
        ):
            if union is None or not union.covers(z):
                name = f" {spec.name!r}" if spec.name else ""
                issues.append(
                    ScenarioIssue(
                        path,
                        f"zone{name} is not among the zones of the store {store.path}: its "
                        "routes would not avoid it (a store holds one NFZ set; fly this "
                        "scenario over a store built from its own zones)",
                    )
                )
    return issues
