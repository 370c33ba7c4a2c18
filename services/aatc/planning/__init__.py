"""The global layer: NFZ grid, grid searches (A*, Theta*, Lazy Theta*), the exact planner
(visibility graph over the margin-inflated zones) and the route planner over both.

Everything here is pure (numpy in, numpy out) and in local metres (x east, y north); callers
convert lng/lat with ``aatc.geo``.  The exceptions are the benchmark side: ``movingai`` reads
Moving AI files, ``study`` and ``commands`` time things and print (``aatc grid-bench``,
``aatc plan-bench``).
"""

from aatc.planning.exact import ExactPlanner, VisibilityGraph
from aatc.planning.grid import Grid, GridError, build_grid
from aatc.planning.planner import RoutePlanner
from aatc.planning.result import PlanResult, PlanStatus
from aatc.planning.search import SEARCHES

__all__ = [
    "SEARCHES",
    "ExactPlanner",
    "Grid",
    "GridError",
    "PlanResult",
    "PlanStatus",
    "RoutePlanner",
    "VisibilityGraph",
    "build_grid",
]
