"""The global layer: NFZ grid, grid searches (A*, Theta*, Lazy Theta*), the exact planner
(visibility graph over the margin-inflated zones), the route planner over both, and the
long-range planner over precomputed geohash patches (``longrange``, ``patches``, ``store``,
``precompute``).

The planners are numpy in, numpy out, in local metres (x east, y north); callers convert
lng/lat with ``aatc.geo``.  Not everything here is pure: ``store`` reads and writes the
SQLite patch store, ``precompute`` runs worker processes, ``nfzset`` reads and writes
GeoJSON files, ``movingai`` reads Moving AI files, and ``study`` and ``globalbench`` time
things (the commands ``aatc bench plan``, ``aatc bench grid`` and ``aatc bench global``
print them).

Importing the package is cheap: the names below load their module (numba's compiled
searches among them) on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from aatc.planning.exact import ExactPlanner, VisibilityGraph
    from aatc.planning.grid import Grid, GridError, build_grid
    from aatc.planning.planner import RoutePlanner
    from aatc.planning.result import PlanResult, PlanStatus
    from aatc.planning.search import SEARCHES

#: Each public name and the module that defines it.
_HOMES: dict[str, str] = {
    "SEARCHES": "aatc.planning.search",
    "ExactPlanner": "aatc.planning.exact",
    "Grid": "aatc.planning.grid",
    "GridError": "aatc.planning.grid",
    "PlanResult": "aatc.planning.result",
    "PlanStatus": "aatc.planning.result",
    "RoutePlanner": "aatc.planning.planner",
    "VisibilityGraph": "aatc.planning.exact",
    "build_grid": "aatc.planning.grid",
}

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


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'aatc.planning' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
