"""An area's share of a deployment airspace: what a member of a region cluster plans by.

A region cluster's config names one airspace file for the whole region (GeoJSON as
``aatc import airspace`` writes it: zones with their altitude bands; ``docs/cluster.md``,
"A region").  No member holds all of it.  Each keeps the zones that meet its own cells'
box grown by a margin (the halo, where it steers its neighbours' drones, plus the grid's
padding, where its routes may detour), and plans in a frame of its own, centred on the
area but in the region's UTM zone: every area's east and north are then the same
directions, so a velocity or a heading means the same in all of them.

Round the whole region the areas add a **fence** (``region_fence``): four zones just
outside its cells, at every height, so that no route an area or a planner replica plans
detours out of the served region, where no area would own the drone.

The two members of a pair read the same file against the same assignment table, so they
build the same state; a restarted member builds it again from the files.  A scenario
posted to such a cluster brings its drones (and the manned traffic) but not its airspace:
its zones must be zones of the deployment airspace (the bench checks intrusions against
the scenario's zones, so a zone only the scenario had would be a zone no area avoids).

Public names:

* :class:`DeploymentAirspace`: the parsed airspace file, its zones and the box it covers;
* :func:`area_airspace` -> :class:`AreaAirspace`: one area's share, frame and planning box;
* :func:`region_fence`: the zones round the region that keep every route inside it;
* :func:`zone_key`: a zone's identity (its rings and band), to match a scenario's zones;
* :class:`AirspaceError`: what is wrong, naming the file, the zone or the area.

Pure: the node reads the file and passes the decoded document.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import shapely

from aatc.geo.areas import AssignmentTable
from aatc.geo.frame import LocalFrame
from aatc.geo.geohash import cell_bounds
from aatc.scenario.io import ScenarioError, parse_no_fly_zones
from aatc.scenario.local import nfz_to_local
from aatc.scenario.model import NoFlyZone, Scenario

__all__ = [
    "AirspaceError",
    "AreaAirspace",
    "DeploymentAirspace",
    "area_airspace",
    "region_fence",
    "zone_key",
]

#: Decimal places of the lng/lat a zone's identity is taken at (about 1 cm).
_KEY_DECIMALS = 7
#: How far beyond the region's cells the fence round it reaches.
FENCE_WIDTH_M = 5_000.0
#: The name every fence zone's starts with (in logs and HOLD reasons).
FENCE_NAME = "outside the served region"


class AirspaceError(ValueError):
    """A deployment airspace that cannot serve: a bad file, a region it does not cover,
    an area too large to plan, or a scenario zone the airspace lacks."""


@dataclass(frozen=True)
class DeploymentAirspace:
    """Every zone of the region, as read from the airspace file ``source``."""

    source: str
    zones: tuple[NoFlyZone, ...]
    #: The lng/lat box (W, S, E, N) the file says it holds every zone of (its
    #: ``coverage`` member, written by ``aatc import airspace --bbox``); None: unknown.
    coverage: tuple[float, float, float, float] | None = None
    _keys: frozenset[str] = field(default=frozenset(), repr=False, compare=False)

    @classmethod
    def parse(cls, doc: Any, source: str) -> DeploymentAirspace:
        """A GeoJSON FeatureCollection of zones, each checked by the scenario format's rules."""
        if not isinstance(doc, Mapping) or doc.get("type") != "FeatureCollection":
            raise AirspaceError(f"{source}: an airspace file must be a GeoJSON FeatureCollection")
        try:
            zones = parse_no_fly_zones(doc.get("features"), source)
        except ScenarioError as exc:
            raise AirspaceError(str(exc)) from None
        coverage = doc.get("coverage")
        box: tuple[float, float, float, float] | None = None
        if coverage is not None:
            ok = (
                isinstance(coverage, list)
                and len(coverage) == 4
                and all(isinstance(v, int | float) and math.isfinite(v) for v in coverage)
            )
            if not ok or not (coverage[0] < coverage[2] and coverage[1] < coverage[3]):
                raise AirspaceError(
                    f"{source}: coverage must be [west, south, east, north] in degrees, "
                    f"got {coverage!r}"
                )
            box = (float(coverage[0]), float(coverage[1]), float(coverage[2]), float(coverage[3]))
        return cls(source, zones, box, frozenset(zone_key(z) for z in zones))

    def check_covers(self, bbox: tuple[float, float, float, float]) -> None:
        """Raise unless the file says it holds every zone of the region ``bbox`` (a file
        that does not say what it covers is taken as all there is)."""
        if self.coverage is None:
            return
        w, s, e, n = self.coverage
        if not (w <= bbox[0] and s <= bbox[1] and e >= bbox[2] and n >= bbox[3]):
            raise AirspaceError(
                f"{self.source}: covers [{w:g}, {s:g}, {e:g}, {n:g}], not the whole region "
                f"[{', '.join(f'{v:g}' for v in bbox)}]: import it again with "
                "aatc import airspace --bbox over the region"
            )

    @property
    def keys(self) -> frozenset[str]:
        """Every zone's identity (``zone_key``)."""
        return self._keys


@dataclass(frozen=True)
class AreaAirspace:
    """One area's share of the deployment airspace."""

    area: str
    source: str
    #: The area's own frame: centred on its cells, in the region's UTM zone.
    frame: LocalFrame
    #: The lng/lat box (W, S, E, N) of the area's cells.
    cells_box: tuple[float, float, float, float]
    #: The planning box in the frame (local metres): the cells' box grown by the margin.
    #: The area's grid covers it; a route that leaves it is asked of the planner replicas.
    bounds_m: tuple[float, float, float, float]
    #: The zones that meet the planning box.
    zones: tuple[NoFlyZone, ...]
    #: How many zones the whole airspace has (for the logs: the share is a part of it).
    total_zones: int
    #: The parts of the region's fence that meet the planning box (``region_fence``).
    fence: tuple[NoFlyZone, ...] = ()
    #: Every zone's identity (``zone_key``), to check a posted scenario's zones against;
    #: the zones themselves are not kept beyond the share.
    known: frozenset[str] = field(default=frozenset(), repr=False, compare=False)

    def scenario_for(self, scenario: Scenario) -> Scenario:
        """``scenario`` with this area's zones in place of its own: its zones must all be
        zones of the deployment airspace (the bench checks intrusions against them)."""
        foreign = [
            f"noFlyZones[{i}]" + (f" ({z.name!r})" if z.name else "")
            for i, z in enumerate(scenario.no_fly_zones)
            if zone_key(z) not in self.known
        ]
        if foreign:
            shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
            raise AirspaceError(
                f"scenario {scenario.name!r}: {len(foreign)} zone(s) are not in this cluster's "
                f"airspace {self.source}: {shown}; the cluster plans by its own airspace "
                "(add a temporary zone with aatc airspace add)"
            )
        return replace(scenario, no_fly_zones=(*self.zones, *self.fence))


def area_airspace(
    airspace: DeploymentAirspace,
    table: AssignmentTable,
    area: str,
    margin_m: float,
    max_side_m: float,
) -> AreaAirspace:
    """Area ``area``'s share: its frame, its planning box (its cells' box plus
    ``margin_m``, at most ``max_side_m`` a side: a grid must hold it) and its zones."""
    cells = [c for c, a in table.cells.items() if a == area]
    if not cells:
        raise AirspaceError(f"area {area!r} has no cells in the assignment table")
    b = np.array([cell_bounds(c) for c in cells])
    box = (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max()))
    rw, rs, re_, rn = table.bbox
    region_zone = LocalFrame.around((rw + re_) / 2.0, (rs + rn) / 2.0).zone_number
    frame = LocalFrame.around((box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0, region_zone)
    corners = frame.xy(
        np.array([box[0], box[2], box[2], box[0]]), np.array([box[1]] * 2 + [box[3]] * 2)
    )
    lo = corners.min(axis=0) - margin_m
    hi = corners.max(axis=0) + margin_m
    bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    side_m = max(bounds[2] - bounds[0], bounds[3] - bounds[1])
    if side_m > max_side_m:
        raise AirspaceError(
            f"area {area!r}: its cells and {margin_m / 1000:g} km round them span "
            f"{(bounds[2] - bounds[0]) / 1000:.1f} km x {(bounds[3] - bounds[1]) / 1000:.1f} km, "
            f"more than an area's grid holds ({max_side_m / 1000:g} km a side): give its cells "
            "to more areas, or make them contiguous"
        )
    plan_box = shapely.box(*bounds)
    shapely.prepare(plan_box)
    zones = tuple(
        z
        for z in _near(airspace.zones, box, margin_m)
        if plan_box.intersects(nfz_to_local(frame, z))
    )
    fence = tuple(z for z in region_fence(table) if plan_box.intersects(nfz_to_local(frame, z)))
    return AreaAirspace(
        area, airspace.source, frame, box, bounds, zones, len(airspace.zones), fence,
        airspace.keys,
    )  # fmt: skip


def region_fence(table: AssignmentTable, width_m: float = FENCE_WIDTH_M) -> tuple[NoFlyZone, ...]:
    """Four zones (south, north, west, east) just outside the box of the region's cells,
    ``width_m`` deep, at every height: what no route may cross.  (The cells of a region
    fill a lng/lat box: every cell of the bbox's precision that meets it.)"""
    b = np.array([cell_bounds(c) for c in table.cells])
    w, s, e, n = b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()
    dlat = width_m / 111_000.0
    dlng = dlat / max(math.cos(math.radians(max(abs(s), abs(n)))), 0.05)
    strips = {
        "south": (w - dlng, s - dlat, e + dlng, s),
        "north": (w - dlng, n, e + dlng, n + dlat),
        "west": (w - dlng, s, w, n),
        "east": (e, s, e + dlng, n),
    }
    return tuple(
        NoFlyZone(
            ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)),
            properties={"name": f"{FENCE_NAME} ({side})"},
        )
        for side, (x0, y0, x1, y1) in strips.items()
    )


def zone_key(zone: NoFlyZone) -> str:
    """A zone's identity: its rings (to about 1 cm) and its band, not its name."""
    h = hashlib.sha256()
    for ring in (zone.exterior, *zone.holes):
        a = np.round(np.asarray(ring, dtype=np.float64), _KEY_DECIMALS)
        h.update(len(a).to_bytes(4, "little"))
        h.update(a.tobytes())
    h.update(repr((zone.lower_m, zone.upper_m)).encode())
    return h.hexdigest()


def _near(
    zones: tuple[NoFlyZone, ...], box: tuple[float, float, float, float], margin_m: float
) -> list[NoFlyZone]:
    """The zones whose lng/lat bounds come within about ``margin_m`` of ``box``: a cheap
    first cut (degrees, generously converted) before the exact test in the frame."""
    if not zones:
        return []
    lat_mid = math.radians((box[1] + box[3]) / 2.0)
    pad_lat = 2.0 * margin_m / 111_000.0
    pad_lng = pad_lat / max(math.cos(lat_mid), 0.05)
    w, s, e, n = box[0] - pad_lng, box[1] - pad_lat, box[2] + pad_lng, box[3] + pad_lat
    out = []
    for z in zones:
        ring = np.asarray(z.exterior)
        if (
            ring[:, 0].max() >= w
            and ring[:, 0].min() <= e
            and ring[:, 1].max() >= s
            and ring[:, 1].min() <= n
        ):
            out.append(z)
    return out
