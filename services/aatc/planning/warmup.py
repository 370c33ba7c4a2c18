"""Compile the global layer's numba kernels once, ahead of the processes that need them.

The grid searches, the rasteriser and the exact planner are ``@njit(cache=True)``: the
first process to call a kernel compiles it (seconds per kernel on these machines) and
writes it to numba's on-disk cache, where every later process loads it.  Two places pay
that cost up front instead of in the middle of something timed:

- the container image (deploy/Dockerfile) compiles into the cache it ships, so a cluster
  member's first environment load does not spend a minute compiling while the operator's
  request waits;
- ``make test`` compiles before the test workers start, so parallel workers do not each
  compile the same kernels at once.

``warm_up`` plans one small route with every algorithm on a grid with a banded zone, which
calls every kernel with the argument types the service uses.
"""

from __future__ import annotations

import shapely

from aatc.planning.grid import build_grid
from aatc.planning.planner import RoutePlanner
from aatc.scenario.model import PLANNER_ALGORITHMS

__all__ = ["warm_up"]


def warm_up() -> list[str]:
    """Plan a detour round a square with each algorithm; returns the algorithms warmed."""
    zone = shapely.box(400.0, 300.0, 600.0, 700.0)
    grid = build_grid(
        [zone], (0.0, 0.0, 1000.0, 1000.0), cell_size_m=20.0, margin_m=30.0, bands_m=[(0.0, 120.0)]
    )
    warmed = []
    for algorithm in PLANNER_ALGORITHMS:
        planner = RoutePlanner(grid, algorithm)
        planner.plan((100.0, 500.0), (900.0, 500.0))
        planner.plan((100.0, 500.0), (900.0, 500.0), alt_m=60.0)
        warmed.append(algorithm)
    return warmed


if __name__ == "__main__":
    print("compiled the planners' kernels:", ", ".join(warm_up()))
