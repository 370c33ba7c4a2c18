"""Benchmark: long journeys across a region cluster, and their routes against the exact planner.

    python loadtest/region_journeys.py generate --airspace AIRSPACE.geojson --bbox=W,S,E,N \
        --drones 50 --min-km 60 --max-km 110 --out SCENARIO.json [--seed 1]
    aatc cluster up --config REGION_CONFIG          # the same airspace file
    aatc run SCENARIO.json --connect ... --out OUT   # lockstep through the cluster
    python loadtest/region_journeys.py check --airspace AIRSPACE.geojson --bbox=W,S,E,N \
        --events OUT/events.json
    python loadtest/region_journeys.py latency --events OUT/events.json

``generate`` writes a region scenario (``settings.region``) of ``--drones`` journeys of
``--min-km``..``--max-km`` (straight line) between points of the region at least 500 m clear
of every zone (each zone at every height: the patch store's rule), starts at least 60 m
apart and ``--every-s`` (20 s) apart in time, cruise altitudes 60-120 m, and the airspace's
zones as its own (a region cluster checks them against its airspace; the bench checks
intrusions against them); ``--time-limit`` ends the flight early (a latency run needs only
the registrations).

``check`` compares each drone's flown route with the exact planner's
(``aatc.planning.exact``) run on the whole region in one frame, with the 30 m margin: the
ratio of lengths, and the least clearance from any zone.

``latency`` reads the ``route`` events' ``wait_ms`` (from the area's ask to the replica's
answer, wall clock): each replica's first route (a cold replica: its patch cache empty)
and the rest (warm).

Bounded: one scenario, one visibility graph.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "services"))

CLEAR_M = 500.0
MARGIN_M = 30.0


def _zones_xy(features: list[dict], frame) -> list:
    import shapely

    out = []
    for f in features:
        rings = f["geometry"]["coordinates"]
        ext = frame.xy(*np.asarray(rings[0], float).T).reshape(-1, 2)
        holes = [frame.xy(*np.asarray(h, float).T).reshape(-1, 2) for h in rings[1:]]
        out.append(shapely.Polygon(ext, holes))
    return out


def _frame(bbox: list[float]):
    from aatc.geo import LocalFrame

    return LocalFrame.around(0.5 * (bbox[0] + bbox[2]), 0.5 * (bbox[1] + bbox[3]))


def generate(args: argparse.Namespace) -> int:
    import shapely

    bbox = [float(v) for v in args.bbox.split(",")]
    doc = json.loads(Path(args.airspace).read_text())
    feats = doc["features"]
    frame = _frame(bbox)
    polys = _zones_xy(feats, frame)
    forbidden = shapely.union_all([p.buffer(CLEAR_M) for p in polys]) if polys else None
    if forbidden is not None:
        shapely.prepare(forbidden)
    rng = np.random.default_rng(args.seed)
    w, s, e, n = bbox
    # 2 km inside the region: a start or goal near its edge has no room to detour.
    inset_lng = 2000.0 / (111_320.0 * math.cos(math.radians(0.5 * (s + n))))
    inset_lat = 2000.0 / 111_320.0
    drones: list[dict] = []
    used: list[np.ndarray] = []
    tries = 0
    while len(drones) < args.drones:
        tries += 1
        if tries > 200_000:
            raise SystemExit(f"only {len(drones)} journeys found in 200,000 draws")
        a = rng.uniform([w + inset_lng, s + inset_lat], [e - inset_lng, n - inset_lat])
        b = rng.uniform([w + inset_lng, s + inset_lat], [e - inset_lng, n - inset_lat])
        axy, bxy = frame.xy(*a), frame.xy(*b)
        d_km = float(np.linalg.norm(bxy - axy)) / 1000.0
        if not args.min_km <= d_km <= args.max_km:
            continue
        if forbidden is not None and (
            forbidden.contains(shapely.Point(axy)) or forbidden.contains(shapely.Point(bxy))
        ):
            continue
        if any(min(np.linalg.norm(p - axy), np.linalg.norm(p - bxy)) < 60.0 for p in used):
            continue
        used += [axy, bxy]
        alt = float(np.round(rng.uniform(60.0, 120.0)))
        i = len(drones)
        drones.append(
            {
                "uid": f"j{i:02d}",
                "startTime": round(1 + args.every_s * i, 3),
                "waypoints": [
                    {"lng": round(float(a[0]), 6), "lat": round(float(a[1]), 6), "alt": alt},
                    {"lng": round(float(b[0]), 6), "lat": round(float(b[1]), 6), "alt": alt},
                ],
            }
        )
    longest_km = max(
        np.linalg.norm(frame.xy(d["waypoints"][1]["lng"], d["waypoints"][1]["lat"])
                       - frame.xy(d["waypoints"][0]["lng"], d["waypoints"][0]["lat"])) / 1000
        for d in drones
    )  # fmt: skip
    scenario = {
        "name": f"{args.drones} region journeys",
        "description": f"{args.drones} journeys of {args.min_km:g}-{args.max_km:g} km across "
        f"{bbox} over {Path(args.airspace).name}; seed {args.seed}",
        # The last start, the longest journey at 5 m/s with half again for detours.
        "timeLimit": args.time_limit
        or int(1 + args.every_s * len(drones) + 1.5 * longest_km * 1000 / 5.0 + 600),
        "settings": {"region": True},
        "drones": drones,
        "noFlyZones": feats,
    }
    Path(args.out).write_text(json.dumps(scenario, indent=1))
    print(f"wrote {args.out}: {len(drones)} journeys, {len(feats)} zones")
    return 0


def check(args: argparse.Namespace) -> int:
    import shapely

    from aatc.planning.exact import ExactPlanner

    bbox = [float(v) for v in args.bbox.split(",")]
    frame = _frame(bbox)
    polys = _zones_xy(json.loads(Path(args.airspace).read_text())["features"], frame)
    corners = frame.xy(np.array([bbox[0], bbox[2]]), np.array([bbox[1], bbox[3]]))
    box = (*(corners.min(axis=0) - 2000.0), *(corners.max(axis=0) + 2000.0))
    exact = ExactPlanner.build(polys, MARGIN_M, box)
    log = json.loads(Path(args.events).read_text())["scenarios"][0]
    ratios, clear = [], []
    for d in log["drones"]:
        route = np.asarray(d["route"], float)
        xy = frame.xy(route[:, 0], route[:, 1]).reshape(-1, 2)
        line = shapely.LineString(xy)
        ref = exact.plan(xy[0], xy[-1])
        if not ref.ok:
            print(f"  {d['uid']}: the exact planner finds no route: {ref.message}")
            continue
        ratios.append(line.length / ref.length_m)
        clear.append(min((line.distance(p) for p in polys), default=math.inf))
    rep = log["report"]
    print(
        f"{rep['drones_total']} drones: {rep['drones_landed']} landed, losses of separation "
        f"{rep['losses_of_separation']}, NFZ intrusions {rep['nfz_intrusions']}, "
        f"hand-overs {sum(e['type'] == 'handover_in' for e in log['events'])}, "
        f"routes from the replicas {sum(e['type'] == 'route_pending' for e in log['events'])}"
    )
    print(
        f"route / exact over the whole region: max {max(ratios):.4f}, median "
        f"{float(np.median(ratios)):.4f} ({len(ratios)} routes); least clearance from a zone "
        f"{min(clear):.1f} m (margin {MARGIN_M:g} m)"
    )
    return 0


def latency(args: argparse.Namespace) -> int:
    log = json.loads(Path(args.events).read_text())["scenarios"][0]
    seen: set[str] = set()
    cold, warm = [], []
    for e in sorted(log["events"], key=lambda e: e["t"]):
        if e["type"] != "route" or "wait_ms" not in e:
            continue
        replica = e.get("planner", "")  # the bench log's name for the route's source
        (warm if replica in seen else cold).append(e["wait_ms"])
        seen.add(replica)
    if not warm:
        raise SystemExit(f"{args.events}: no route event with wait_ms after the first ones")
    w = np.asarray(warm)
    print(
        f"warm: {len(w)} routes, p50 {np.percentile(w, 50):.0f} ms, p99 "
        f"{np.percentile(w, 99):.0f} ms, max {w.max():.0f} ms; cold (each replica's first): "
        + ", ".join(f"{c:.0f} ms" for c in cold)
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate")
    g.add_argument("--airspace", required=True)
    g.add_argument("--bbox", required=True)
    g.add_argument("--drones", type=int, default=50)
    g.add_argument("--min-km", type=float, default=60.0)
    g.add_argument("--max-km", type=float, default=110.0)
    g.add_argument("--seed", type=int, default=1)
    g.add_argument("--out", required=True)
    g.add_argument("--every-s", type=float, default=20.0, help="seconds between starts")
    g.add_argument("--time-limit", type=int, help="end the flight here (s)")
    c = sub.add_parser("check")
    c.add_argument("--airspace", required=True)
    c.add_argument("--bbox", required=True)
    c.add_argument("--events", required=True)
    lat = sub.add_parser("latency")
    lat.add_argument("--events", required=True)
    args = ap.parse_args(argv)
    return {"generate": generate, "check": check, "latency": latency}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
