"""``aatc import airspace|adsb`` and ``aatc scenario generate``: real data in, scenarios out.

Thin: read the file, call the pure importers (``aatc.scenario.airspace``,
``aatc.scenario.adsb``, ``aatc.scenario.generate``), print what was kept and
skipped, write the result.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from pathlib import Path
from typing import Any

from aatc.commands.errors import UserError, map_errors

__all__ = ["add_adsb", "add_airspace", "add_generate"]


def _read_text(path: str) -> str:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise UserError(f"{path}: broken gzip file: {exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text (bad byte at offset {exc.start})") from None


def _bbox(text: str | None) -> tuple[float, float, float, float] | None:
    if text is None:
        return None
    try:
        w, s, e, n = (float(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"--bbox: want W,S,E,N in degrees, got {text!r}") from None
    if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
        raise UserError(f"--bbox: want W < E and S < N in range, got {text!r}")
    return (w, s, e, n)


def _write_json(path: str, doc: Any) -> None:
    try:
        Path(path).write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _print_skipped(skipped: list[str], limit: int = 20) -> None:
    for line in skipped[:limit]:
        print(f"skipped: {line}", file=sys.stderr)
    if len(skipped) > limit:
        print(f"skipped: ... and {len(skipped) - limit} more", file=sys.stderr)


def _cmd_airspace(args: argparse.Namespace) -> int:
    from aatc.scenario.airspace import guess_format, import_airspace

    text = _read_text(args.file)
    fmt = args.format or guess_format(args.file, text)
    types = [t.strip() for t in args.types.split(",") if t.strip()] if args.types else None
    bbox = _bbox(args.bbox)
    with map_errors(f"{args.file}: {fmt}"):
        res = import_airspace(
            text, fmt, bbox=bbox, types=types, tolerance_m=args.tolerance_m,
            source=Path(args.file).name,
        )  # fmt: skip
    _print_skipped(res.skipped)
    _write_json(args.output, {"type": "FeatureCollection", "features": res.features})
    print(f"{args.file}: {res.summary()}")
    print(f"wrote {args.output}")
    return 0


def _cmd_adsb(args: argparse.Namespace) -> int:
    from aatc.scenario.adsb import import_adsb

    text = _read_text(args.file)
    fmt = args.format
    if fmt is None:
        fmt = "csv" if not text.lstrip().startswith(("{", "[")) else "traffic-json"
        if fmt == "traffic-json" and '"states"' in text[:2000]:
            fmt = "opensky"
    bbox = _bbox(args.bbox)
    with map_errors(f"{args.file}: {fmt}"):
        res = import_adsb(
            text, fmt, bbox=bbox, below_ft=args.below_ft, step_s=args.step_s,
            max_gap_s=args.max_gap_s,
        )  # fmt: skip
    _print_skipped(res.skipped)
    _write_json(
        args.output,
        {"t0Epoch": res.t0_epoch_s, "source": Path(args.file).name,
         "mannedAviation": res.entries},
    )  # fmt: skip
    print(f"{args.file}: {res.summary()}")
    print(f"wrote {args.output}")
    return 0


def _load_features(path: str) -> list[dict[str, Any]]:
    try:
        doc = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not JSON: line {exc.lineno}: {exc.msg}") from None
    feats = doc.get("features") if isinstance(doc, dict) else doc
    if not isinstance(feats, list):
        raise UserError(f"{path}: want a GeoJSON FeatureCollection")
    return feats


def _load_manned(path: str) -> list[dict[str, Any]]:
    try:
        doc = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not JSON: line {exc.lineno}: {exc.msg}") from None
    entries = doc.get("mannedAviation") if isinstance(doc, dict) else doc
    if not isinstance(entries, list):
        raise UserError(f"{path}: want an object with 'mannedAviation' (aatc import adsb)")
    return entries


def _cmd_generate(args: argparse.Namespace) -> int:
    from aatc.planning.exact import ExactPlanner
    from aatc.scenario.generate import CityOptions, generate_city

    bbox = _bbox(args.bbox)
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
    _write_json(args.output, doc)
    print(
        f"wrote {args.output}: {len(doc['drones'])} drones, {len(doc['noFlyZones'])} no-fly "
        f"zones, {len(doc['mannedAviation'])} manned, timeLimit {doc['timeLimit']:g} s"
    )
    return 0


def add_airspace(a: argparse.ArgumentParser) -> None:
    a.add_argument("file")
    a.add_argument("--format", choices=("geojson", "yaixm", "openair", "kml"))
    a.add_argument("--bbox", metavar="W,S,E,N", help="keep zones that meet this box (degrees)")
    a.add_argument(
        "--types",
        help="comma-separated airspace types to keep (default P,R,D,ATZ,FRZ; ALL for every type)",
    )
    a.add_argument(
        "--tolerance-m", type=float, default=2.0, help="arc/circle densification tolerance (m)"
    )
    a.add_argument("-o", "--output", required=True, metavar="NFZ.geojson")
    a.set_defaults(func=_cmd_airspace)


def add_adsb(b: argparse.ArgumentParser) -> None:
    b.add_argument("file", help="JSON, JSON lines or CSV; .gz is read transparently")
    b.add_argument("--format", choices=("opensky", "traffic-json", "csv"))
    b.add_argument("--bbox", metavar="W,S,E,N")
    b.add_argument("--below-ft", type=float, default=5000.0, help="keep reports at or below")
    b.add_argument("--step-s", type=float, default=10.0, help="resampling step (s)")
    b.add_argument("--max-gap-s", type=float, default=60.0, help="split a track at longer gaps")
    b.add_argument("-o", "--output", required=True, metavar="MANNED.json")
    b.set_defaults(func=_cmd_adsb)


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
