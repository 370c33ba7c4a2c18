"""Which area backend owns a position, and which areas' halos it lies in.

The cluster config (``deploy/cluster.*.json5``, ``docs/cluster.md``) splits
a served region, a lng/lat box, into geohash cells of one precision and
assigns every cell to exactly one named area.  A config may assign a whole
shorter prefix (``gcpv`` covers every precision-5 cell under it).  Loading
checks the two mistakes that would silently strand drones: a cell of the
region that no area owns, and a cell that two areas claim.

``AssignmentTable.owners`` and ``halo_areas`` are array work over all rows of
a telemetry batch: the frontend runs them for every batch it forwards.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from aatc.geo.geohash import cell_bounds, cell_indices, cell_size_deg, encode, is_geohash

__all__ = ["NO_AREA", "AssignmentError", "AssignmentTable", "block_areas"]

#: ``owners`` value of a position no area owns.
NO_AREA = ""
#: Metres per degree of latitude (and of longitude at the equator): the halo
#: test needs only a conservative conversion, not a projection.
_M_PER_DEG = 111_320.0
#: Regions larger than this many cells are refused (a typo in the precision).
MAX_CELLS = 200_000


class AssignmentError(ValueError):
    """A cluster assignment that would leave cells unowned or owned twice."""


@dataclass(frozen=True)
class AssignmentTable:
    """Cells of ``precision`` inside ``bbox`` (W, S, E, N) -> area names.

    ``version`` is a content hash: nodes compare it to know they agree.
    """

    precision: int
    bbox: tuple[float, float, float, float]
    cells: Mapping[str, str]  # every precision-``precision`` cell of the region -> area
    halo_m: float
    version: str = field(default="")

    @classmethod
    def build(
        cls,
        precision: int,
        bbox: Sequence[float],
        areas: Mapping[str, Sequence[str]],
        halo_m: float,
        where: str = "cluster config",
    ) -> AssignmentTable:
        """Expand prefixes to cells and check coverage; errors name the cell and areas."""
        if not isinstance(precision, int) or isinstance(precision, bool) or not 1 <= precision <= 9:
            raise AssignmentError(
                f"{where}: precision must be a whole number 1..9, got {precision!r}"
            )
        if len(bbox) != 4 or not all(isinstance(v, int | float) for v in bbox):
            raise AssignmentError(f"{where}: bbox must be [west, south, east, north] in degrees")
        w, s, e, n = (float(v) for v in bbox)
        if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
            raise AssignmentError(f"{where}: bbox {list(bbox)} is not a lng/lat box W<E, S<N")
        if not math.isfinite(halo_m) or halo_m < 0:
            raise AssignmentError(f"{where}: halo_m must be a finite number >= 0, got {halo_m!r}")
        if not areas:
            raise AssignmentError(f"{where}: areas must name at least one area")
        region = set(_cells_in_bbox((w, s, e, n), precision))
        owner: dict[str, str] = {}
        for name, prefixes in areas.items():
            if not isinstance(name, str) or not name or "/" in name or "*" in name:
                raise AssignmentError(f"{where}: area name {name!r} must be a non-empty key chunk")
            if isinstance(prefixes, str) or not isinstance(prefixes, Sequence) or not prefixes:
                raise AssignmentError(f"{where}: areas.{name} must be a non-empty list of cells")
            for i, prefix in enumerate(prefixes):
                if not isinstance(prefix, str) or not is_geohash(prefix) or len(prefix) > precision:
                    raise AssignmentError(
                        f"{where}: areas.{name}[{i}] = {prefix!r} is not a geohash of at most "
                        f"{precision} characters"
                    )
                covered = [c for c in region if c.startswith(prefix)]
                if not covered:
                    raise AssignmentError(
                        f"{where}: areas.{name}[{i}] = {prefix!r} lies outside the bbox "
                        f"{list(bbox)}"
                    )
                for c in covered:
                    other = owner.get(c)
                    if other is not None:
                        raise AssignmentError(
                            f"{where}: cell {c} is assigned twice: to {other!r} and to {name!r}"
                        )
                    owner[c] = name
        missing = sorted(region - owner.keys())
        if missing:
            shown = ", ".join(missing[:8]) + (" ..." if len(missing) > 8 else "")
            raise AssignmentError(
                f"{where}: {len(missing)} cell(s) of the bbox are assigned to no area: {shown}"
            )
        table = cls(precision, (w, s, e, n), dict(sorted(owner.items())), float(halo_m))
        return cls(table.precision, table.bbox, table.cells, table.halo_m, table._hash())

    # --- lookups ----------------------------------------------------------------

    @property
    def areas(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.cells.values())))

    def owners(self, lng: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """The owning area of each position (``NO_AREA`` outside the region).

        Array work only: the cell's column and row (``geohash.cell_indices``, the same
        integers ``encode`` interleaves, so exactly its cells) index a dense grid of the
        region's owners.  (Encoding strings and looking each distinct one up was a sixth
        of an area member's time in real time, for the nine probes of ``halo_areas``.)"""
        return self._owner_grid[3][self._owner_index(lng, lat)]

    def _owner_index(self, lng: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """Each position's owner as an index into ``_owner_grid``'s names."""
        x0, y0, grid, names = self._owner_grid
        xi, yi = cell_indices(lng, lat, self.precision)
        xi, yi = xi - x0, yi - y0
        ny, nx = grid.shape
        inside = (xi >= 0) & (xi < nx) & (yi >= 0) & (yi < ny)
        idx = np.full(len(xi), len(names) - 1, np.int64)
        idx[inside] = grid[yi[inside], xi[inside]]
        return idx

    @cached_property
    def _owner_grid(self) -> tuple[int, int, np.ndarray, np.ndarray]:
        """(first column, first row, the (rows, columns) grid of owner indices, the owner
        names, ``NO_AREA`` last) of the region's cells."""
        names = [*self.areas, NO_AREA]
        index = {a: i for i, a in enumerate(names)}
        centres = np.array([_centre(c) for c in self.cells])
        xi, yi = cell_indices(centres[:, 0], centres[:, 1], self.precision)
        x0, y0 = int(xi.min()), int(yi.min())
        grid = np.full((int(yi.max()) - y0 + 1, int(xi.max()) - x0 + 1), index[NO_AREA], np.int64)
        grid[yi - y0, xi - x0] = [index[a] for a in self.cells.values()]
        return x0, y0, grid, np.array(names)

    def halo_areas(self, lng: np.ndarray, lat: np.ndarray) -> list[set[str]]:
        """For each position, the *other* areas within ``halo_m`` of it.

        Conservative: the owners of nine probe points (the position and the
        corners and edge midpoints of a square of half-side ``halo_m``).  A
        cell is at least as large as the halo in the configs we ship (the
        loader warns otherwise), so no cell can hide between the probes.
        """
        lng = np.asarray(lng, dtype=np.float64)
        lat = np.asarray(lat, dtype=np.float64)
        n = len(lng)
        dlat = self.halo_m / _M_PER_DEG
        dlng = dlat / np.maximum(np.cos(np.radians(lat)), 1e-6)
        names = self._owner_grid[3]
        none = len(names) - 1
        probe = np.stack(
            [
                self._owner_index(lng + fx * dlng, lat + fy * dlat)
                for fx in (-1.0, 0.0, 1.0)
                for fy in (-1.0, 0.0, 1.0)
            ],
            axis=1,
        )  # (n, 9) owner indices; column 4 is the position itself
        other = (probe != probe[:, 4:5]) & (probe != none)
        out: list[set[str]] = [set() for _ in range(n)]
        # Most rows see only their own area: the others, as distinct (row, area) pairs.
        rows, cols = np.nonzero(other)
        if len(rows):
            pairs = np.unique(rows * len(names) + probe[rows, cols])
            for row, area in zip(
                (pairs // len(names)).tolist(), names[pairs % len(names)].tolist(), strict=True
            ):
                out[row].add(area)
        return out

    def areas_near(self, bounds: Sequence[float], margin_m: float) -> tuple[str, ...]:
        """The areas owning a cell that meets the lng/lat box ``bounds`` (W, S, E, N)
        grown by ``margin_m`` on every side, sorted (none: the box misses the region).

        A live zone goes to these areas with ``margin_m`` = ``halo_m``: an area steers
        the halo drones beyond its border too, so a zone that far outside its cells must
        be in its model.  Conservative, like ``halo_areas``: the margin in longitude is
        taken at the latitude nearest a pole, so it is never short.
        """
        w, s, e, n = (float(v) for v in bounds)
        if not (w <= e and s <= n) or not math.isfinite(margin_m) or margin_m < 0:
            raise ValueError(f"areas_near: bad bounds {list(bounds)} or margin {margin_m!r}")
        dlat = margin_m / _M_PER_DEG
        s, n = max(s - dlat, -90.0), min(n + dlat, 90.0)
        dlng = dlat / max(math.cos(math.radians(max(abs(s), abs(n)))), 1e-6)
        w, e = w - dlng, e + dlng
        # Only the part inside the region can hold cells of the table.
        rw, rs, re, rn = self.bbox
        w, s, e, n = max(w, rw), max(s, rs), min(e, re), min(n, rn)
        if w > e or s > n:
            return ()
        cells = _cells_in_bbox((w, s, e, n), self.precision)
        return tuple(sorted({self.cells[c] for c in cells if c in self.cells}))

    def outside_ring(self) -> tuple[str, ...]:
        """The cells just outside the region (one cell deep): where a drone that flew out
        of it reports from first.  Nobody owns them; the frontends watch them in real time
        to tell such a drone to hold, saying why."""
        cw, ch = cell_size_deg(self.precision)
        w, s, e, n = self.bbox
        grown = (max(w - cw, -180.0), max(s - ch, -90.0), min(e + cw, 180.0), min(n + ch, 90.0))
        return tuple(c for c in _cells_in_bbox(grown, self.precision) if c not in self.cells)

    def cell_of(self, lng: float, lat: float) -> str:
        return str(encode(np.array([lng]), np.array([lat]), self.precision)[0])

    def halo_fits_cells(self) -> bool:
        """True when every cell is at least ``halo_m`` across (the probes see every cell)."""
        any_cell = next(iter(self.cells))
        w, s, e, n = cell_bounds(any_cell)
        lat = max(abs(self.bbox[1]), abs(self.bbox[3]))
        width_m = (e - w) * _M_PER_DEG * math.cos(math.radians(lat))
        return min(width_m, (n - s) * _M_PER_DEG) >= self.halo_m

    # --- wire form ----------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        by_area: dict[str, list[str]] = {}
        for c, a in self.cells.items():
            by_area.setdefault(a, []).append(c)
        return {
            "precision": self.precision,
            "bbox": list(self.bbox),
            "halo_m": self.halo_m,
            "areas": by_area,
            "version": self.version,
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], where: str = "assignment table") -> AssignmentTable:
        if not isinstance(doc, Mapping):
            raise AssignmentError(f"{where}: expected a map")
        for key in ("precision", "bbox", "areas", "halo_m"):
            if key not in doc:
                raise AssignmentError(f"{where}: missing {key}")
        return cls.build(doc["precision"], doc["bbox"], doc["areas"], doc["halo_m"], where)

    # --- details ---------------------------------------------------------------------

    def _hash(self) -> str:
        doc = {"p": self.precision, "b": self.bbox, "h": self.halo_m, "c": self.cells}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def block_areas(bbox: Sequence[float], precision: int, max_block_m: float) -> dict[str, list[str]]:
    """The region's cells in contiguous blocks at most ``max_block_m`` a side (the least
    number of block columns and rows that keeps them that small): the areas of a region
    cluster, each of which must fit one grid (``aatc.service.airspace``).  Blocks are named
    ``r<row>c<col>`` from the south-west, both from 1."""
    w, s, e, n = (float(v) for v in bbox)
    cells = _cells_in_bbox((w, s, e, n), precision)
    b = np.array([cell_bounds(c) for c in cells])
    cw, ch = cell_size_deg(precision)
    col = np.round((b[:, 0] - b[:, 0].min()) / cw).astype(int)
    row = np.round((b[:, 1] - b[:, 1].min()) / ch).astype(int)
    # Cells per block along each axis, sized where a cell is widest (nearest the equator).
    cell_w_m = cw * _M_PER_DEG * math.cos(math.radians(min(abs(b[:, 1].min()), abs(b[:, 3].max()))))
    cell_h_m = ch * _M_PER_DEG
    per_col = max(1, int(max_block_m // cell_w_m))
    per_row = max(1, int(max_block_m // cell_h_m))
    ncols = math.ceil((col.max() + 1) / per_col)
    nrows = math.ceil((row.max() + 1) / per_row)
    # Even blocks: the columns (rows) shared out as equally as the counts allow.
    bc = (col * ncols) // (col.max() + 1)
    br = (row * nrows) // (row.max() + 1)
    out: dict[str, list[str]] = {}
    for c, i, j in zip(cells, br, bc, strict=True):
        out.setdefault(f"r{i + 1}c{j + 1}", []).append(c)
    return {k: sorted(v) for k, v in sorted(out.items())}


def _centre(cell: str) -> tuple[float, float]:
    w, s, e, n = cell_bounds(cell)
    return (0.5 * (w + e), 0.5 * (s + n))


def _cells_in_bbox(bbox: tuple[float, float, float, float], precision: int) -> list[str]:
    """Every cell of ``precision`` that overlaps ``bbox``."""
    w, s, e, n = bbox
    cw, ch = cell_size_deg(precision)
    nx = math.floor((e + 180.0) / cw - 1e-9) - math.floor((w + 180.0) / cw) + 1
    ny = math.floor((n + 90.0) / ch - 1e-9) - math.floor((s + 90.0) / ch) + 1
    if nx * ny > MAX_CELLS:
        raise AssignmentError(
            f"the bbox holds {nx * ny} cells of precision {precision}: more than {MAX_CELLS}"
        )
    x0 = (math.floor((w + 180.0) / cw) + 0.5) * cw - 180.0
    y0 = (math.floor((s + 90.0) / ch) + 0.5) * ch - 90.0
    gx, gy = np.meshgrid(x0 + cw * np.arange(nx), y0 + ch * np.arange(ny))
    return sorted(set(encode(gx.ravel(), gy.ravel(), precision).tolist()))
