"""``aatc import airspace|adsb`` and ``aatc scenario generate``: real data in, scenarios out.

Thin: read the file, call the pure importers (``aatc.scenario.airspace``,
``aatc.scenario.adsb``, ``aatc.scenario.generate``), print what was kept and
skipped, write the result.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from aatc.commands.errors import UserError, map_errors
from aatc.commands.formats import (
    bbox_arg,
    cmd_import_adsb,
    cmd_import_airspace,
    read_text,
    write_json,
)
from aatc.scenario.adsb import FORMATS as FORMATS_ADSB
from aatc.scenario.airspace import FORMATS as FORMATS_AIRSPACE

__all__ = ["add_adsb", "add_airspace", "add_generate"]


def _load_features(path: str) -> list[dict[str, Any]]:
    return _load_list(path, "features", "a GeoJSON FeatureCollection")


def _load_manned(path: str) -> list[dict[str, Any]]:
    return _load_list(path, "mannedAviation", "an object with 'mannedAviation' (aatc import adsb)")


def _load_list(path: str, key: str, want: str) -> list[dict[str, Any]]:
    """The list under ``key`` of the JSON file at ``path`` (or the file's own list)."""
    try:
        doc = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not JSON: line {exc.lineno}: {exc.msg}") from None
    entries = doc.get(key) if isinstance(doc, dict) else doc
    if not isinstance(entries, list):
        raise UserError(f"{path}: want {want}")
    return entries


def _cmd_generate(args: argparse.Namespace) -> int:
    from aatc.planning.exact import ExactPlanner
    from aatc.scenario.generate import CityOptions, generate_city

    bbox = bbox_arg(args.bbox)
    assert bbox is not None
    try:
        lo, hi = (float(x) for x in args.altitude_band.split(","))
    except ValueError:
        raise UserError(
            f"--altitude-band: want LOW,HIGH metres, got {args.altitude_band!r}"
        ) from None
    opts = CityOptions(
        drones=args.drones, seed=args.seed, bbox=bbox, altitude_band_m=(lo, hi),
        depots=args.depots, min_trip_m=args.min_trip_m, max_trip_m=args.max_trip_m,
        window_s=args.window_s, round_trip=not args.one_way,
        manned_shift_s=args.manned_shift_s, name=args.name,
    )  # fmt: skip
    feats = _load_features(args.nfz) if args.nfz else []
    manned = _load_manned(args.manned) if args.manned else []
    with map_errors("scenario generate"):
        doc, notes = generate_city(opts, feats, manned, build_planner=ExactPlanner.build)
    for line in notes:
        print(f"note: {line}", file=sys.stderr)
    write_json(args.output, doc)
    print(
        f"wrote {args.output}: {len(doc['drones'])} drones, {len(doc['noFlyZones'])} no-fly "
        f"zones, {len(doc['mannedAviation'])} manned, timeLimit {doc['timeLimit']:g} s"
    )
    return 0


def add_airspace(a: argparse.ArgumentParser) -> None:
    a.add_argument("file")
    a.add_argument("--format", choices=FORMATS_AIRSPACE, help="default: from the file")
    a.add_argument("--bbox", metavar="W,S,E,N", help="keep zones that meet this box (degrees)")
    a.add_argument(
        "--types",
        help="comma-separated airspace types to keep (default P,R,D,ATZ,FRZ; ALL for every type)",
    )
    a.add_argument(
        "--tolerance-m", type=float, default=2.0, help="arc/circle densification tolerance (m)"
    )
    a.add_argument("-o", "--output", required=True, metavar="NFZ.geojson")
    a.set_defaults(func=cmd_import_airspace)


def add_adsb(b: argparse.ArgumentParser) -> None:
    b.add_argument("file", help="JSON, CSV, SBS text or readsb snapshot(s); .gz is read too")
    b.add_argument("--format", choices=FORMATS_ADSB, help="default: from the file")
    b.add_argument("--bbox", metavar="W,S,E,N")
    b.add_argument("--below-ft", type=float, default=5000.0, help="keep reports at or below")
    b.add_argument("--step-s", type=float, default=10.0, help="resampling step (s)")
    b.add_argument("--max-gap-s", type=float, default=60.0, help="split a track at longer gaps")
    b.add_argument("-o", "--output", required=True, metavar="MANNED.json")
    b.set_defaults(func=cmd_import_adsb)


def add_generate(g: argparse.ArgumentParser) -> None:
    g.add_argument("--nfz", help="no-fly zones (aatc import airspace output)")
    g.add_argument("--manned", help="manned tracks (aatc import adsb output)")
    g.add_argument("--bbox", required=True, metavar="W,S,E,N")
    g.add_argument("--drones", type=int, required=True)
    g.add_argument("--seed", type=int, required=True)
    g.add_argument("--altitude-band", default="30,120", metavar="LOW,HIGH")
    g.add_argument("--depots", type=int, help="default: one per 40 drones")
    g.add_argument("--min-trip-m", type=float, default=600.0)
    g.add_argument("--max-trip-m", type=float, default=2500.0)
    g.add_argument("--window-s", type=float, default=900.0, help="start times spread over this")
    g.add_argument("--one-way", action="store_true", help="no return leg to the pad")
    g.add_argument(
        "--manned-shift-s", type=float, default=0.0, help="add this to every manned startTime"
    )
    g.add_argument("--name", default="Generated city scenario")
    g.add_argument("-o", "--output", required=True, metavar="CITY.json")
    g.set_defaults(func=_cmd_generate)
