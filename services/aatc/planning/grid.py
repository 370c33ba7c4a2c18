"""The global layer's grid: no-fly zones rasterised onto cells, a danger band and a distance field.

Everything here is pure and in local metres (x east, y north); callers convert
lng/lat.  Cell ``(row, col)`` covers ``[x0 + col*s, x0 + (col+1)*s) x
[y0 + row*s, y0 + (row+1)*s)`` where ``(x0, y0)`` is the grid's origin (its
lower-left corner) and ``s`` the cell size: row index grows northwards.

* ``blocked``: the cell's centre is inside an NFZ, or an NFZ edge passes
  through the cell.  Rings are filled even-odd per polygon (so holes are not
  NFZ) and polygons are unioned (so overlapping NFZs stay NFZ).
* ``danger``: not blocked, but the cell centre is within ``margin_m +
  sqrt(2) * cell_size_m`` of a blocked cell centre; searches never route
  through it.
* ``distance_m``: Euclidean distance from each cell centre to the nearest
  blocked cell centre (0 in blocked cells, ``inf`` everywhere if there is no NFZ);
  on a grid that ``add_zones`` grew, exact up to ``EXACT_DISTANCE_CELLS`` cells and
  beyond that only "farther than that".

The extra cell diagonal makes the margin a guarantee for the continuous
route, not only for cell centres: every point of a traversable cell is within
half a diagonal of its centre, every point of an NFZ boundary within half a
diagonal of a blocked centre, so any point of a route through traversable
cells is more than ``margin_m`` from every NFZ.

The exact segment/grid traversal (``search._walk_one``) is shared with the
searches, so that the planner's clearance checks and the searches' line of sight
agree cell for cell; it lives in ``search`` with the searches because numba's
on-disk cache does not notice edits to jitted functions in other modules.  The
kernels here (distance transform, distance queries) call nothing outside this
module.

The distance field is an exact Euclidean distance transform (Felzenszwalb and
Huttenlocher's separable lower envelope of parabolas) compiled with numba and
written straight into float32: scipy's ``distance_transform_edt`` is as exact
but keeps int32 feature indices and a float64 result, about 550 MB at its peak
for a 4000 x 4000 grid against 100 MB here, and is slower.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import shapely
from numba import njit
from scipy import ndimage

from aatc.constants import CELL_SIZE_M, MAX_AREA_SIDE_M
from aatc.planning.search import _bool_c, _walk_segments

__all__ = [
    "EXACT_DISTANCE_CELLS",
    "MAX_CELLS",
    "PADDING_ALLOWANCE_M",
    "Grid",
    "GridError",
    "add_zones",
    "build_grid",
]

#: Bounds may exceed the fixed 40 km area by this much per side (padding around a patch).
PADDING_ALLOWANCE_M = 2_000.0
#: Largest grid accepted: bounds memory (a search keeps ~14 bytes per cell plus its heap).
MAX_CELLS = 20_000_000
#: ``add_zones`` redoes the distance field this many cells round a new zone: there (and
#: wherever the distance is at most this) it is exact; farther, only "farther than this".
#: The line-of-sight clearance map is capped at 255 cells, so its update fits one too.
EXACT_DISTANCE_CELLS = 256


class GridError(ValueError):
    """The requested grid is unusable (too big, degenerate bounds, bad cell size...)."""


# --------------------------------------------------------------------------------------------
# Grid
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Grid:
    """An NFZ raster in local metres; arrays are (rows, cols), row = north, col = east.

    The arrays are shared, not copied: treat them as read-only.
    """

    origin_xy_m: tuple[float, float]
    cell_size_m: float
    blocked: np.ndarray
    danger: np.ndarray
    distance_m: np.ndarray
    margin_m: float
    #: The NFZ polygons rasterised (local metres), for planners that work on the polygons.
    nfz_polygons: tuple[shapely.Geometry, ...] = ()
    #: Per polygon its altitude band (lower_m, upper_m), None = unlimited; empty = every zone
    #: floor to sky.  The raster holds every zone (any altitude); ``RoutePlanner`` builds the
    #: grid of the zones that apply to a leg's altitudes (``aatc.geo.bands``).
    nfz_bands_m: tuple[tuple[float | None, float | None], ...] = ()
    #: Set by ``add_zones``: the cells ``(row0, row1, col0, col1)`` (half-open) outside
    #: which this grid's blocked and danger cells are those of the grid it was grown from
    #: (so a planner updates its own arrays there alone: ``RoutePlanner.with_grid``).
    grown_rc: tuple[int, int, int, int] | None = None

    def __post_init__(self) -> None:
        shape = self.blocked.shape
        if len(shape) != 2 or self.danger.shape != shape or self.distance_m.shape != shape:
            raise GridError("blocked, danger and distance_m must be 2-D arrays of one shape")
        if not (self.cell_size_m > 0.0 and math.isfinite(self.cell_size_m)):
            raise GridError(f"cell size must be positive and finite, got {self.cell_size_m}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape

    @property
    def extent_xy_m(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cells (may exceed the requested bounds by < 1 cell)."""
        rows, cols = self.shape
        x0, y0 = self.origin_xy_m
        return (x0, y0, x0 + cols * self.cell_size_m, y0 + rows * self.cell_size_m)

    @cached_property
    def traversable(self) -> np.ndarray:
        """Cells a search may route through: neither blocked nor in the danger band."""
        return ~self.blocked & ~self.danger

    @cached_property
    def components(self) -> np.ndarray:
        """int32 label of each cell's traversable region (0 on non-traversable cells).

        Regions are 4-connected: without corner cutting a diagonal move needs both orthogonal
        neighbours, so 8-connected search paths connect exactly these regions.  Comparing two
        labels answers "is there any path?" without a search that would flood the whole grid.
        """
        labels, _ = ndimage.label(self.traversable)
        return labels

    def _to_cell_units(self, xy: np.ndarray) -> np.ndarray:
        """(N,2) xy metres -> (N,2) float (row, col) coordinates in cell units."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.empty_like(xy)
        out[:, 0] = (xy[:, 1] - self.origin_xy_m[1]) / self.cell_size_m
        out[:, 1] = (xy[:, 0] - self.origin_xy_m[0]) / self.cell_size_m
        return out

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """(N,2) xy -> (N,2) int (row, col) of the containing cell (not clamped: see contains)."""
        return np.floor(self._to_cell_units(xy)).astype(np.int64)

    def centre_of(self, rc: np.ndarray) -> np.ndarray:
        """(N,2) int (row, col) -> (N,2) xy of the cell centres."""
        rc = np.asarray(rc).reshape(-1, 2)
        xy = np.empty(rc.shape, dtype=np.float64)
        xy[:, 0] = self.origin_xy_m[0] + (rc[:, 1] + 0.5) * self.cell_size_m
        xy[:, 1] = self.origin_xy_m[1] + (rc[:, 0] + 0.5) * self.cell_size_m
        return xy

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the point lies inside the grid's extent (half-open, like the cells)."""
        rc = self._to_cell_units(xy)
        rows, cols = self.shape
        return (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)

    def distance_to_nfz(self, xy: np.ndarray) -> np.ndarray:
        """(N,) metres: bilinear interpolation of distance_m between cell centres.

        Points outside the grid are clamped to its edge (the value there, not a true distance);
        a non-finite point gets NaN.  One compiled pass over the points: 1,000,000 points take
        a few milliseconds (docs/benchmarks.md).
        """
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        if not self.blocked.any():
            return np.where(np.isfinite(xy).all(axis=1), np.inf, np.nan)
        out = np.empty(xy.shape[0])
        d = self.distance_m
        if d.dtype != np.float32 or not d.flags.c_contiguous:
            d = np.ascontiguousarray(d, dtype=np.float32)
        _bilinear(d, self.origin_xy_m[0], self.origin_xy_m[1], self.cell_size_m, xy, out)
        return out

    def segments_clear(
        self, a_xy: np.ndarray, b_xy: np.ndarray, mask: np.ndarray | None = None
    ) -> np.ndarray:
        """(N,) bool: segment a->b touches no True cell of `mask` (default: blocked).

        Exact traversal: every cell the segment passes through, both side cells at exact corner
        crossings.  A segment that leaves the grid, or has a non-finite end, is not clear.
        """
        a = self._to_cell_units(a_xy)
        b = self._to_cell_units(b_xy)
        a, b = np.broadcast_arrays(a, b)
        m = self.blocked if mask is None else mask
        if m.shape != self.shape:
            raise ValueError(f"mask shape {m.shape} differs from the grid's {self.shape}")
        seg = np.ascontiguousarray(np.hstack([a, b]))
        finite = np.isfinite(seg).all(axis=1)
        out = np.zeros(seg.shape[0], dtype=np.bool_)
        if finite.all():
            _walk_segments(_bool_c(m), True, False, seg, out)
        elif finite.any():
            part = np.zeros(int(finite.sum()), dtype=np.bool_)
            _walk_segments(_bool_c(m), True, False, np.ascontiguousarray(seg[finite]), part)
            out[finite] = part
        return out


# --------------------------------------------------------------------------------------------
# Distance field (numba)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _edt(blocked: np.ndarray, cell_size_m: float) -> np.ndarray:
    """float32 Euclidean distance (metres) from each cell centre to the nearest blocked centre.

    Pass 1, per column: squared vertical distance (cells) to the nearest blocked cell.  Pass 2,
    per row: the lower envelope of the parabolas (c - q)^2 + f(q) gives the exact squared 2-D
    distance (Felzenszwalb & Huttenlocher 2012).  Requires at least one blocked cell.
    """
    rows, cols = blocked.shape
    out = np.empty((rows, cols), dtype=np.float32)
    big = float(rows + cols) ** 2  # larger than any real squared distance
    # Pass 1 (vertical), columns swept as whole rows for memory order.
    last = np.full(cols, -1, dtype=np.int64)
    for r in range(rows):
        for c in range(cols):
            if blocked[r, c]:
                last[c] = r
            out[r, c] = big if last[c] < 0 else float((r - last[c]) ** 2)
    last[:] = -1
    for r in range(rows - 1, -1, -1):
        for c in range(cols):
            if blocked[r, c]:
                last[c] = r
            if last[c] >= 0:
                d = float((last[c] - r) ** 2)
                if d < out[r, c]:
                    out[r, c] = d
    # Pass 2 (horizontal), one row at a time.
    f = np.empty(cols)
    v = np.empty(cols, dtype=np.int64)
    z = np.empty(cols + 1)
    for r in range(rows):
        for c in range(cols):
            f[c] = out[r, c]
        k = 0
        v[0] = 0
        z[0] = -np.inf
        z[1] = np.inf
        for q in range(1, cols):
            while True:
                p = v[k]
                s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
                if s <= z[k] and k > 0:
                    k -= 1
                    continue
                if s <= z[k]:
                    # k == 0: q's parabola is lower everywhere
                    v[0] = q
                    z[1] = np.inf
                else:
                    k += 1
                    v[k] = q
                    z[k] = s
                    z[k + 1] = np.inf
                break
        k = 0
        for c in range(cols):
            while z[k + 1] < c:
                k += 1
            p = v[k]
            out[r, c] = math.sqrt((c - p) * (c - p) + f[p]) * cell_size_m
    return out


@njit(cache=True)
def _bilinear(
    d: np.ndarray, x0: float, y0: float, cell: float, xy: np.ndarray, out: np.ndarray
) -> None:
    """out[i] = bilinear interpolation of d between cell centres at xy[i] (clamped)."""
    rows, cols = d.shape
    for i in range(xy.shape[0]):
        x = xy[i, 0]
        y = xy[i, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            out[i] = np.nan
            continue
        v = min(max((y - y0) / cell - 0.5, 0.0), rows - 1.0)
        u = min(max((x - x0) / cell - 0.5, 0.0), cols - 1.0)
        r0 = min(int(v), rows - 1)
        c0 = min(int(u), cols - 1)
        r1 = min(r0 + 1, rows - 1)
        c1 = min(c0 + 1, cols - 1)
        fv = v - r0
        fu = u - c0
        bottom = d[r0, c0] * (1.0 - fu) + d[r0, c1] * fu
        top = d[r1, c0] * (1.0 - fu) + d[r1, c1] * fu
        out[i] = bottom * (1.0 - fv) + top * fv


# --------------------------------------------------------------------------------------------
# Rasterisation
# --------------------------------------------------------------------------------------------


def _iter_polygons(polygons: Sequence[shapely.geometry.base.BaseGeometry]) -> Iterator:
    """(polygon, index of the input geometry it came from), MultiPolygons exploded."""
    for i, geom in enumerate(polygons):
        if geom is None or geom.is_empty:
            continue
        if isinstance(geom, shapely.Polygon):
            yield geom, i
        elif isinstance(geom, shapely.MultiPolygon):
            yield from ((p, i) for p in geom.geoms if not p.is_empty)
        else:
            raise GridError(f"no-fly zones must be polygons, got {geom.geom_type}")


def _polygon_edges(poly: shapely.Polygon) -> np.ndarray:
    """(E,4) x0, y0, x1, y1 of every ring's edges (exterior and holes) in metres."""
    parts = []
    for ring in (poly.exterior, *poly.interiors):
        xy = np.asarray(ring.coords, dtype=np.float64)[:, :2]
        if len(xy) >= 2:
            parts.append(np.hstack([xy[:-1], xy[1:]]))
    return np.concatenate(parts) if parts else np.empty((0, 4))


def _fill_even_odd(blocked: np.ndarray, e: np.ndarray) -> None:
    """OR into blocked the cells whose centre is inside one polygon (even-odd over its rings).

    e is (E,4) u0, v0, u1, v1 in cell units (u along cols, v along rows).  For each row whose
    centre line v = r + 0.5 an edge crosses (half-open in v so a vertex is counted once), the
    crossing toggles parity for every cell whose centre lies right of it: +1 at the first such
    column, then a cumulative sum along the row.  The work is confined to the polygon's bounding
    box so that polygons are handled separately and unioned.
    """
    rows, cols = blocked.shape
    u0, v0, u1, v1 = e[:, 0], e[:, 1], e[:, 2], e[:, 3]
    vmin = np.minimum(v0, v1)
    vmax = np.maximum(v0, v1)
    # rows r with vmin <= r + 0.5 < vmax
    r_lo = np.clip(np.ceil(vmin - 0.5), 0, rows).astype(np.int64)
    r_hi = np.clip(np.ceil(vmax - 0.5) - 1, -1, rows - 1).astype(np.int64)
    cnt = np.maximum(r_hi - r_lo + 1, 0)
    total = int(cnt.sum())
    if total == 0:
        return
    # Columns whose centre is right of u: c >= floor(u - 0.5) + 1.
    umin = min(u0.min(), u1.min())
    umax = max(u0.max(), u1.max())
    cc0 = int(np.clip(math.floor(umin - 0.5) + 1, 0, cols))
    cc1 = int(np.clip(math.floor(umax - 0.5) + 1, 0, cols))
    if cc1 <= cc0:
        return  # no cell centre lies between the polygon's extreme x values
    has = cnt > 0
    rr0 = int(r_lo[has].min())
    rr1 = int(r_hi[has].max())
    idx = np.repeat(np.arange(len(cnt)), cnt)
    start = np.cumsum(cnt) - cnt
    r = r_lo[idx] + (np.arange(total) - np.repeat(start, cnt))
    t = (r + 0.5 - v0[idx]) / (v1[idx] - v0[idx])
    u = u0[idx] + t * (u1[idx] - u0[idx])
    c = np.clip(np.floor(u - 0.5) + 1, cc0, cc1).astype(np.int64)
    acc = np.zeros((rr1 - rr0 + 1, cc1 - cc0 + 1), dtype=np.uint8)
    np.add.at(acc, (r - rr0, c - cc0), 1)
    # uint8 wraps modulo 256, which preserves parity.
    inside = (np.cumsum(acc, axis=1, dtype=np.uint8) & 1).astype(np.bool_)[:, :-1]
    blocked[rr0 : rr1 + 1, cc0:cc1] |= inside


def build_grid(
    polygons: Sequence[shapely.Polygon],
    bounds_xy_m: tuple[float, float, float, float],
    cell_size_m: float = CELL_SIZE_M,
    margin_m: float = 30.0,
    bands_m: Sequence[tuple[float | None, float | None]] | None = None,
) -> Grid:
    """Rasterise NFZ polygons (local metres) over bounds (xmin, ymin, xmax, ymax).

    The grid starts at (xmin, ymin) and has ceil(side / cell_size_m) cells per axis.
    ``bands_m`` (one (lower_m, upper_m) per polygon, None = unlimited) is kept for the
    altitude-aware planner; the raster itself holds every zone.
    """
    try:
        cell_size_m = float(cell_size_m)
        margin_m = float(margin_m)
    except (TypeError, ValueError) as exc:
        raise GridError(f"cell size and margin must be numbers: {exc}") from None
    if not math.isfinite(cell_size_m):
        raise GridError(f"cell size must be finite, got {cell_size_m}")
    if cell_size_m <= 0:
        raise GridError(f"cell size must be positive, got {cell_size_m}")
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise GridError(f"margin must be finite and >= 0, got {margin_m}")
    if len(bounds_xy_m) != 4 or not all(math.isfinite(b) for b in bounds_xy_m):
        raise GridError(f"bounds must be 4 finite numbers (xmin, ymin, xmax, ymax): {bounds_xy_m}")
    xmin, ymin, xmax, ymax = (float(b) for b in bounds_xy_m)
    width, height = xmax - xmin, ymax - ymin
    if width <= 0 or height <= 0:
        raise GridError(f"bounds are empty: {bounds_xy_m}")
    limit = MAX_AREA_SIDE_M + PADDING_ALLOWANCE_M
    if width > limit or height > limit:
        raise GridError(
            f"bounds {width:.0f} m x {height:.0f} m exceed the largest area side "
            f"{MAX_AREA_SIDE_M:.0f} m (+{PADDING_ALLOWANCE_M:.0f} m padding)"
        )
    # A side that is an exact multiple of the cell size must not gain a row to rounding.
    cols = max(1, math.ceil(width / cell_size_m - 1e-9))
    rows = max(1, math.ceil(height / cell_size_m - 1e-9))
    if rows * cols > MAX_CELLS:
        raise GridError(
            f"{rows} x {cols} = {rows * cols} cells exceeds the limit of {MAX_CELLS}; "
            "use a larger cell size"
        )

    if bands_m is not None and len(bands_m) != len(polygons):
        raise GridError(f"{len(bands_m)} altitude bands for {len(polygons)} no-fly zones")
    pairs = list(_iter_polygons(polygons))
    zones = [p for p, _ in pairs]
    bands = tuple(bands_m[i] for _, i in pairs) if bands_m is not None else ()
    blocked = _rasterise(zones, (rows, cols), (xmin, ymin), cell_size_m)

    if blocked.any():
        # Distance from each free cell centre to the nearest blocked cell centre, in metres.
        distance = _edt(blocked, cell_size_m)
    else:
        distance = np.full((rows, cols), np.inf, dtype=np.float32)
    danger = ~blocked & (distance <= margin_m + math.sqrt(2.0) * cell_size_m)
    return Grid(
        origin_xy_m=(xmin, ymin),
        cell_size_m=float(cell_size_m),
        blocked=blocked,
        danger=danger,
        distance_m=distance,
        margin_m=float(margin_m),
        nfz_polygons=tuple(zones),
        nfz_bands_m=bands,
    )


def add_zones(
    grid: Grid,
    polygons: Sequence[shapely.Polygon],
    bands_m: Sequence[tuple[float | None, float | None]] | None = None,
) -> Grid:
    """``grid`` with ``polygons`` (local metres) added, recomputed only round them.

    A live zone is small beside an area's grid (a few km in 30-40 km): rasterising it
    alone and redoing the distance transform in a window of ``EXACT_DISTANCE_CELLS``
    round it costs a fraction of ``build_grid`` over every zone, which each member of
    every area the zone concerns would otherwise redo at once.  ``blocked`` and
    ``danger`` come out as ``build_grid`` makes them; so does ``distance_m`` wherever it
    is at most ``EXACT_DISTANCE_CELLS`` cells, and beyond that it says only "farther than
    that" (the danger band and every caller look far nearer).  ``bands_m``: one band per
    polygon (None: floor to sky), as for ``build_grid``.
    """
    if bands_m is not None and len(bands_m) != len(polygons):
        raise GridError(f"{len(bands_m)} altitude bands for {len(polygons)} no-fly zones")
    pairs = list(_iter_polygons(polygons))
    new_zones = tuple(p for p, _ in pairs)
    if grid.nfz_bands_m or bands_m is not None:
        old_bands = grid.nfz_bands_m or ((None, None),) * len(grid.nfz_polygons)
        new_bands = tuple(bands_m[i] if bands_m is not None else (None, None) for _, i in pairs)
        bands = (*old_bands, *new_bands)
    else:
        bands = ()
    zones = (*grid.nfz_polygons, *new_zones)
    rows, cols = grid.shape
    # The zones' cells all lie in their bounds (a cell more each side for rounding): look
    # for what changed there, not over the whole grid.
    x0, y0 = grid.origin_xy_m
    cs = grid.cell_size_m
    lo_x, lo_y, hi_x, hi_y = (
        shapely.total_bounds(np.array(new_zones, dtype=object)) if new_zones else (0, 0, -1, -1)
    )
    br0, br1 = max(0, math.floor((lo_y - y0) / cs) - 1), min(rows, math.ceil((hi_y - y0) / cs) + 1)
    bc0, bc1 = max(0, math.floor((lo_x - x0) / cs) - 1), min(cols, math.ceil((hi_x - x0) / cs) + 1)
    if br0 >= br1 or bc0 >= bc1:  # wholly outside the raster
        return replace(grid, nfz_polygons=zones, nfz_bands_m=bands, grown_rc=(0, 0, 0, 0))
    box = (slice(br0, br1), slice(bc0, bc1))
    raster = _rasterise(new_zones, grid.shape, grid.origin_xy_m, cs)
    added = raster[box] & ~grid.blocked[box]
    rows_new, cols_new = np.nonzero(added)
    if not len(rows_new):  # nothing new on the raster (blocked already)
        return replace(grid, nfz_polygons=zones, nfz_bands_m=bands, grown_rc=(0, 0, 0, 0))
    pad = EXACT_DISTANCE_CELLS
    r0 = max(0, br0 + int(rows_new.min()) - pad)
    r1 = min(rows, br0 + int(rows_new.max()) + pad + 1)
    c0 = max(0, bc0 + int(cols_new.min()) - pad)
    c1 = min(cols, bc0 + int(cols_new.max()) + pad + 1)
    win = (slice(r0, r1), slice(c0, c1))
    blocked = grid.blocked.copy()
    blocked[box] |= added
    distance = grid.distance_m.copy()
    # Every new blocked cell is in the window, so there the nearer of the old field and
    # the window's own transform (old and new blocked cells in it) is the nearest of all.
    np.minimum(
        distance[win], _edt(np.ascontiguousarray(blocked[win]), grid.cell_size_m),
        out=distance[win],
    )  # fmt: skip
    danger = grid.danger.copy()
    reach_m = grid.margin_m + math.sqrt(2.0) * grid.cell_size_m
    danger[win] = ~blocked[win] & (distance[win] <= reach_m)
    return replace(
        grid, blocked=blocked, danger=danger, distance_m=distance, nfz_polygons=zones,
        nfz_bands_m=bands, grown_rc=(r0, r1, c0, c1),
    )  # fmt: skip


def _rasterise(
    zones: Sequence[shapely.Polygon],
    shape: tuple[int, int],
    origin_xy_m: tuple[float, float],
    cell_size_m: float,
) -> np.ndarray:
    """The blocked cells of ``zones`` (single polygons) on a grid of ``shape``: centres
    inside a zone (even-odd per polygon), and every cell a zone's edge passes through."""
    blocked = np.zeros(shape, dtype=np.bool_)
    xmin, ymin = origin_xy_m
    all_edges = []
    for poly in zones:
        e = _polygon_edges(poly)
        if len(e) == 0:
            continue
        e = e.copy()
        e[:, [0, 2]] = (e[:, [0, 2]] - xmin) / cell_size_m
        e[:, [1, 3]] = (e[:, [1, 3]] - ymin) / cell_size_m
        _fill_even_odd(blocked, e)
        all_edges.append(e)
    if all_edges:
        e = np.concatenate(all_edges)
        # Kernel order is (y0, x0, y1, x1): rows first.
        seg = np.ascontiguousarray(e[:, [1, 0, 3, 2]])
        seg = seg[np.isfinite(seg).all(axis=1)]
        _walk_segments(blocked, True, True, seg, np.empty(len(seg), dtype=np.bool_))
    return blocked
