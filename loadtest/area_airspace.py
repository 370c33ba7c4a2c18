"""Benchmark: what one area of a region cluster costs to build, as the region grows.

    python loadtest/area_airspace.py --airspace AIRSPACE.geojson --bbox=W,S,E,N \
        [--block-km 31] [--areas 3] [--runs 3] [--json OUT]

A member of a region cluster reads the whole airspace file, keeps its own share (the
zones of its cells plus the halo and the grid's padding, ``aatc.service.airspace``) and
builds its grid over its own box (``Environment.over_box``).  The region is cut into
contiguous blocks of at most ``--block-km`` a side (``aatc.geo.areas.block_areas``),
and for the ``--areas`` blocks with the most zones (the costliest), each in a fresh
process ``--runs`` times, this measures:

* ``read_s``: reading and checking the whole airspace file;
* ``share_s``: picking the area's zones and frame;
* ``grid_s``: building the area's environment (its grid and NFZ index);
* ``rss_mb``: the process's peak resident memory afterwards, and ``rss_import_mb`` the
  part of it the imports (numpy, shapely, the planners' kernels) took before the build.

Bounded: areas x runs processes, each one build.  Memory and time per area depend on
the area's size and its zones, not on the region's: compare a London-sized region
with a South-East-England-sized one of the same airspace density.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "services"))


def _build(airspace: str, bbox: list[float], block_m: float, area: str) -> dict[str, float]:
    """One area's build in this process (the child's work)."""
    t0 = time.perf_counter()
    from aatc.geo.areas import AssignmentTable, block_areas
    from aatc.scenario.io import parse_scenario
    from aatc.service.airspace import DeploymentAirspace, area_airspace
    from aatc.service.environment import GRID_MAX_SIDE_M, GRID_PADDING_M, Environment

    t_import = time.perf_counter() - t0
    rss_import_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    halo_m = 400.0
    table = AssignmentTable.build(5, bbox, block_areas(bbox, 5, block_m), halo_m)
    t0 = time.perf_counter()
    doc = json.loads(Path(airspace).read_text(encoding="utf-8"))
    whole = DeploymentAirspace.parse(doc, airspace)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    share = area_airspace(whole, table, area, halo_m + GRID_PADDING_M, GRID_MAX_SIDE_M)
    del whole, doc
    t_share = time.perf_counter() - t0
    lng, lat = share.frame.ref_lng, share.frame.ref_lat
    hop = [{"lng": lng, "lat": lat, "alt": 60}, {"lng": lng + 0.001, "lat": lat, "alt": 60}]
    drones = [{"uid": "d", "startTime": 0, "waypoints": hop}]
    scenario = parse_scenario({"name": f"area {area}", "timeLimit": 60, "drones": drones})
    t0 = time.perf_counter()
    env = Environment.over_box(share.scenario_for(scenario), share.frame, share.bounds_m)
    t_grid = time.perf_counter() - t0
    assert env.grid is not None
    return {
        "import_s": t_import,
        "read_s": t_read,
        "share_s": t_share,
        "grid_s": t_grid,
        "zones": len(share.zones),
        "total_zones": share.total_zones,
        "side_km": max(share.bounds_m[2] - share.bounds_m[0], share.bounds_m[3] - share.bounds_m[1])
        / 1000.0,
        "rss_import_mb": rss_import_mb,
        "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _costliest(airspace: str, bbox: list[float], block_m: float, count: int) -> list[str]:
    """The ``count`` blocks whose shares hold the most zones (ties: the first)."""
    from aatc.geo.areas import AssignmentTable, block_areas
    from aatc.service.airspace import DeploymentAirspace, area_airspace
    from aatc.service.environment import GRID_MAX_SIDE_M, GRID_PADDING_M

    table = AssignmentTable.build(5, bbox, block_areas(bbox, 5, block_m), 400.0)
    whole = DeploymentAirspace.parse(json.loads(Path(airspace).read_text()), airspace)
    sizes = {
        a: len(area_airspace(whole, table, a, 400.0 + GRID_PADDING_M, GRID_MAX_SIDE_M).zones)
        for a in table.areas
    }
    print(
        f"region {bbox}: {len(table.areas)} areas of at most {block_m / 1000:g} km, "
        f"{len(whole.zones)} zones; zones per area {min(sizes.values())}-{max(sizes.values())}",
        flush=True,
    )
    return sorted(sizes, key=lambda a: (-sizes[a], a))[:count]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--airspace", required=True, help="the region's airspace (GeoJSON)")
    ap.add_argument("--bbox", required=True, help="the region: W,S,E,N")
    ap.add_argument("--block-km", type=float, default=31.0, help="largest area side (km)")
    ap.add_argument("--areas", type=int, default=3, help="areas measured (the costliest)")
    ap.add_argument("--runs", type=int, default=3, help="fresh processes per area")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    bbox = [float(v) for v in args.bbox.split(",")]
    block_m = args.block_km * 1000.0
    if args.child:
        print(json.dumps(_build(args.airspace, bbox, block_m, args.child)))
        return 0
    areas = _costliest(args.airspace, bbox, block_m, max(1, args.areas))
    rows = []
    for area in areas:
        runs = []
        for _ in range(max(1, args.runs)):
            out = subprocess.run(
                [sys.executable, __file__, "--airspace", args.airspace, f"--bbox={args.bbox}",
                 "--block-km", str(args.block_km), "--child", area],
                check=True, capture_output=True, text=True,
            ).stdout  # fmt: skip
            runs.append(json.loads(out.strip().splitlines()[-1]))
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        rows.append({"area": area, **med})
        print(
            f"  {area}: {med['zones']:.0f} of {med['total_zones']:.0f} zones, box "
            f"{med['side_km']:.1f} km; read {med['read_s']:.2f} s, share {med['share_s']:.2f} s, "
            f"grid {med['grid_s']:.2f} s; peak RSS {med['rss_mb']:.0f} MB "
            f"({med['rss_import_mb']:.0f} MB of it the imports) "
            f"(medians of {len(runs)})",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"bbox": bbox, "areas": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
