"""The global layer: NFZ grid, grid searches (A*, Theta*, Lazy Theta*) and the route planner.

Everything here is pure (numpy in, numpy out) and in local metres (x east, y north); callers
convert lng/lat with ``aatc.geo``.
"""

from aatc.planning.grid import Grid, GridError, build_grid
from aatc.planning.planner import PlanResult, PlanStatus, RoutePlanner
from aatc.planning.search import SEARCHES

__all__ = [
    "SEARCHES",
    "Grid",
    "GridError",
    "PlanResult",
    "PlanStatus",
    "RoutePlanner",
    "build_grid",
]
