"""Global-navigation sub-commands: ``precompute``, ``route``, ``synth-nfz``, and the
benchmarks ``bench global`` and ``bench region`` (formerly ``global-bench`` and
``global-region``).

* ``aatc precompute --bbox W,S,E,N --nfz nfz.geojson --store DIR [--workers N]``: every patch
  matrix of the box into the store (``aatc.planning.precompute``): parallel, progress bar,
  skips up-to-date patches, resumable after an interrupt.
* ``aatc route --store DIR --from LNG,LAT --to LNG,LAT``: one long-range route from the
  store, printed (or as JSON).
* ``aatc synth-nfz --bbox ... --out FILE``: a reproducible synthetic NFZ GeoJSON (until real
  airspace is imported).
* ``aatc bench global --store DIR --bbox ... --nfz FILE``: the region figures: routes across
  the region against the exact planner run on the whole region, cold and warm times, store
  size (``docs/benchmarks.md``, "Global navigation").

They parse, call the planning core and print; bad input raises ``UserError``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys

from aatc.commands.errors import ErrorRule, UserError, map_errors

__all__ = [
    "add_global_bench",
    "add_global_region",
    "add_precompute",
    "add_route",
    "add_synth",
]


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"{what}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(v == v and abs(v) != float("inf") for v in vals):
        raise UserError(f"{what}: expected {n} finite comma-separated numbers, got {text!r}")
    return vals


def _bbox(text: str) -> tuple[float, float, float, float]:
    w, s, e, n = _floats(text, 4, "--bbox")
    if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
        raise UserError(f"--bbox: need -180 <= W < E <= 180 and -90 <= S < N <= 90, got {text!r}")
    return (w, s, e, n)


def _params(args: argparse.Namespace):
    from aatc.planning.patches import PatchParams

    with map_errors(also=_VALUE_ERRORS):
        return PatchParams(args.precision, args.spacing_m, args.margin_m)


#: ``PatchParams`` and the long-range planner say what is wrong with a ValueError.
_VALUE_ERRORS = (ErrorRule("builtins:ValueError"),)

#: Named regions: the box (W, S, E, N) and routes (from lng, lat, to lng, lat) through it.
REGIONS: dict[str, dict[str, tuple]] = {
    # Central London to Oxford, Reading and beyond: 114 km x 50 km of the box, 122 km x 59 km
    # of precision-4 patches (15).
    "london-oxford": {
        "bbox": (-1.35, 51.35, 0.30, 51.80),
        "pairs": (
            (-0.1276, 51.5072, -1.2577, 51.7520),  # London (Charing Cross) -> Oxford
            (-0.1276, 51.5072, -0.9781, 51.4543),  # London -> Reading
            (0.2500, 51.4500, -1.2500, 51.7200),  # Dartford -> west of Oxford, 108 km
        ),
    },
}


def add_precompute(pc: argparse.ArgumentParser) -> None:
    from aatc.planning.patches import DEFAULT_PRECISION, DEFAULT_SPACING_M

    pc.add_argument("--bbox", required=True, help="W,S,E,N in degrees")
    pc.add_argument("--nfz", required=True, help="GeoJSON FeatureCollection of no-fly zones")
    pc.add_argument("--store", required=True, help="store directory (created if needed)")
    pc.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="processes")
    pc.add_argument("--precision", type=int, default=DEFAULT_PRECISION, help="geohash precision")
    pc.add_argument(
        "--spacing-m", type=float, default=DEFAULT_SPACING_M, help="edge point spacing (m)"
    )
    pc.add_argument("--margin-m", type=float, default=30.0, help="NFZ margin (m)")
    pc.add_argument("--quiet", action="store_true", help="no progress bar")
    pc.set_defaults(func=_cmd_precompute)


def add_route(rt: argparse.ArgumentParser) -> None:
    from aatc.planning.longrange import DEFAULT_CACHE_PATCHES

    rt.add_argument("--store", required=True, help="store directory")
    rt.add_argument("--from", dest="start", required=True, help="LNG,LAT")
    rt.add_argument("--to", dest="goal", required=True, help="LNG,LAT")
    rt.add_argument("--cache", type=int, default=DEFAULT_CACHE_PATCHES, help="LRU patches")
    rt.add_argument("--json", action="store_true", help="print the route as JSON")
    rt.set_defaults(func=_cmd_route)


def add_synth(sy: argparse.ArgumentParser) -> None:
    sy.add_argument("--bbox", required=True, help="W,S,E,N in degrees")
    sy.add_argument("--out", required=True, help="GeoJSON file to write")
    sy.add_argument("--zones", type=int, default=150, help="number of zones")
    sy.add_argument("--seed", type=int, default=1, help="random seed")
    sy.add_argument(
        "--keep-clear", action="append", default=[], help="LNG,LAT kept 1 km from every zone"
    )
    sy.set_defaults(func=_cmd_synth)


def add_global_bench(gb: argparse.ArgumentParser) -> None:
    gb.add_argument("--store", required=True, help="store directory (precomputed)")
    gb.add_argument("--nfz", required=True, help="the NFZ GeoJSON the store was built from")
    gb.add_argument("--bbox", required=True, help="W,S,E,N: the region (as precomputed)")
    gb.add_argument(
        "--pair", action="append", default=[], help="LNG,LAT,LNG,LAT route (repeatable)"
    )
    gb.add_argument("--random", type=int, default=8, help="random routes of >= --min-km")
    gb.add_argument("--min-km", type=float, default=60.0, help="shortest random route (km)")
    gb.add_argument("--runs", type=int, default=5, help="timing repetitions (median)")
    gb.add_argument("--seed", type=int, default=7, help="random seed")
    gb.add_argument("--json", action="store_true", help="print the result as JSON")
    gb.set_defaults(func=_cmd_global_bench)


def add_global_region(gr: argparse.ArgumentParser) -> None:
    gr.add_argument("name", choices=sorted(REGIONS), help="the region")
    src = gr.add_mutually_exclusive_group(required=True)
    src.add_argument("--nfz", help="NFZ GeoJSON (e.g. the output of aatc import airspace)")
    src.add_argument("--synthetic", action="store_true", help="a synthetic NFZ set (150 zones)")
    gr.add_argument("--out", required=True, help="directory: store/, nfz.geojson, bench.json")
    gr.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="processes")
    gr.add_argument("--runs", type=int, default=5, help="timing repetitions (median)")
    gr.add_argument("--random", type=int, default=8, help="random routes besides the named ones")
    gr.set_defaults(func=_cmd_global_region)


# --------------------------------------------------------------------------------------------


def _cmd_precompute(args: argparse.Namespace) -> int:
    from aatc.planning.nfzset import load_nfz_file
    from aatc.planning.patches import cells_covering
    from aatc.planning.precompute import precompute
    from aatc.planning.store import PatchStore

    bbox = _bbox(args.bbox)
    params = _params(args)
    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    zones = load_nfz_file(args.nfz)
    n = len(cells_covering(bbox, params))
    if n > 100_000:
        raise UserError(f"--bbox covers {n} patches at precision {params.precision}: too many")
    # SIGTERM (docker stop, kill) ends the run like Ctrl-C: finished patches stay stored.
    signal.signal(signal.SIGTERM, _raise_interrupt)
    res = precompute(
        args.store,
        bbox,
        zones,
        params,
        workers=args.workers,
        progress=None if args.quiet else sys.stderr,
    )
    med = statistics.median(res.compute_seconds) if res.compute_seconds else 0.0
    print(
        f"precompute: {res.total} patches in the box, {res.skipped} already stored, "
        f"{res.computed} computed ({res.rebuilt_damaged} damaged rebuilt) in {res.seconds:.1f} s "
        f"= {res.patches_per_minute:.1f} patches/min with {args.workers} worker(s); "
        f"median {med:.2f} s per patch"
    )
    with PatchStore.open_reader(args.store) as store:
        st = store.stats()
    print(
        f"store {args.store}: {st['patches']} patches, matrices {st['matrix_bytes'] / 1e6:.2f} MB, "
        f"file {st['file_bytes'] / 1e6:.2f} MB"
    )
    if res.interrupted:
        print(
            "precompute: interrupted; every finished patch is stored: run the same command "
            "again to resume",
            file=sys.stderr,
        )
        return 130
    return 0


def _raise_interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def _cmd_route(args: argparse.Namespace) -> int:
    from aatc.planning.longrange import LongRangePlanner
    from aatc.planning.store import PatchStore

    a = _floats(args.start, 2, "--from")
    b = _floats(args.goal, 2, "--to")
    with map_errors(also=_VALUE_ERRORS):
        store = PatchStore.open_reader(args.store)
        planner = LongRangePlanner(store, cache_patches=args.cache)
        res = planner.route(a, b)
    if args.json:
        print(
            json.dumps(
                {
                    "status": str(res.status),
                    "message": res.message,
                    "length_m": res.length_m,
                    "patches": list(res.patches),
                    "method": res.method,
                    "seconds": res.seconds,
                    "route": res.route.tolist(),
                }
            )
        )
    else:
        print(
            f"{res.status}: {res.message}; {res.length_m / 1000:.3f} km via "
            f"{len(res.patches)} patch(es) {' '.join(res.patches)} in {1e3 * res.seconds:.0f} ms"
        )
    return 0 if res.ok else 1


def _cmd_synth(args: argparse.Namespace) -> int:
    from aatc.planning.nfzset import synthetic_nfz, write_nfz

    bbox = _bbox(args.bbox)
    keep = [_floats(k, 2, "--keep-clear") for k in args.keep_clear]
    zones = synthetic_nfz(bbox, args.zones, args.seed, keep_clear=keep)  # type: ignore[arg-type]
    write_nfz(zones, args.out)
    print(f"synth-nfz: {len(zones)} zones over {args.bbox} -> {args.out}")
    return 0


def _cmd_global_bench(args: argparse.Namespace) -> int:
    from aatc.planning import globalbench
    from aatc.planning.nfzset import load_nfz_file

    bbox = _bbox(args.bbox)
    pairs = [_floats(p, 4, "--pair") for p in args.pair]
    if args.runs < 1:
        raise UserError(f"--runs must be >= 1, got {args.runs}")
    zones = load_nfz_file(args.nfz)
    out = globalbench.run(
        args.store, bbox, zones, pairs, args.random, 1000.0 * args.min_km, args.runs, args.seed
    )
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(globalbench.table(out))
    return 0 if out["all_within_target"] else 1


def _cmd_global_region(args: argparse.Namespace) -> int:
    from pathlib import Path

    from aatc.planning import globalbench
    from aatc.planning.nfzset import load_nfz_file, synthetic_nfz, write_nfz
    from aatc.planning.patches import PatchParams
    from aatc.planning.precompute import precompute

    region = REGIONS[args.name]
    bbox = region["bbox"]
    pairs = region["pairs"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.synthetic:
        ends = [(p[0], p[1]) for p in pairs] + [(p[2], p[3]) for p in pairs]
        zones = synthetic_nfz(bbox, 150, 1, keep_clear=ends)
        nfz_path = out / "nfz.geojson"
        write_nfz(zones, nfz_path)
    else:
        nfz_path = Path(args.nfz)
    zones = load_nfz_file(nfz_path)
    params = PatchParams()
    res = precompute(str(out / "store"), bbox, zones, params, workers=args.workers)
    print(
        f"precompute: {res.computed} computed, {res.skipped} already stored, "
        f"{res.seconds:.1f} s ({res.patches_per_minute:.1f} patches/min)"
    )
    if res.interrupted:
        return 130
    bench = globalbench.run(
        str(out / "store"), bbox, zones, pairs, args.random, 60_000.0, args.runs, 7
    )
    bench["nfz_file"] = str(nfz_path)
    bench["precompute"] = {
        "computed": res.computed,
        "skipped": res.skipped,
        "seconds": res.seconds,
        "patches_per_minute": res.patches_per_minute,
        "workers": args.workers,
    }
    (out / "bench.json").write_text(json.dumps(bench, indent=2))
    print(globalbench.table(bench))
    print(f"wrote {out / 'bench.json'}")
    return 0 if bench["all_within_target"] else 1
