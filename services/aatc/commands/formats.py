"""Command line of the data formats: ``aatc import airspace|adsb|bluesky``, ``aatc export``,
``aatc adsb-feed``, and the file helpers the other data commands share.

Thin: read files, call the pure readers and writers (``aatc.scenario.airspace``,
``aatc.scenario.adsb``, ``aatc.scenario.formats``, ``aatc.scenario.export``),
print what was kept and left out, write the result.  Bad input is an
``UserError`` naming the file (exit 2); an import that keeps nothing says why
and exits 2 without writing.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from pathlib import Path
from typing import Any

from aatc.commands.errors import UserError

__all__ = [
    "add_adsb_feed",
    "add_bluesky",
    "add_export",
    "bbox_arg",
    "cmd_import_adsb",
    "cmd_import_airspace",
    "print_skipped",
    "read_text",
    "write_json",
]


def _input_error(msg: str) -> Exception:
    return UserError(msg)


def _read_bytes(path: str) -> bytes:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise _input_error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise _input_error(f"{path}: broken gzip file: {exc}") from None
    return raw


def _decode(path: str, raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _input_error(f"{path}: not UTF-8 text (bad byte at offset {exc.start})") from None


def read_text(path: str) -> str:
    return _decode(path, _read_bytes(path))


def bbox_arg(text: str | None) -> tuple[float, float, float, float] | None:
    if text is None:
        return None
    try:
        w, s, e, n = (float(x) for x in text.split(","))
    except ValueError:
        raise _input_error(f"--bbox: want W,S,E,N in degrees, got {text!r}") from None
    if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
        raise _input_error(f"--bbox: want W < E and S < N in range, got {text!r}")
    return (w, s, e, n)


def _write_text(path: str, text: str) -> None:
    try:
        Path(path).write_text(text)
    except OSError as exc:
        raise _input_error(f"{path}: cannot write: {exc.strerror or exc}") from None


def write_json(path: str, doc: Any) -> None:
    _write_text(path, json.dumps(doc, indent=1, ensure_ascii=False) + "\n")


def print_skipped(skipped: list[str], limit: int = 20) -> None:
    for line in skipped[:limit]:
        print(f"skipped: {line}", file=sys.stderr)
    if len(skipped) > limit:
        print(f"skipped: ... and {len(skipped) - limit} more", file=sys.stderr)


# ------------------------------------------------------------------------------------------
# aatc import airspace


def cmd_import_airspace(args: argparse.Namespace) -> int:
    from aatc.scenario.airspace import AirspaceError, guess_format, import_airspace
    from aatc.scenario.formats.kml import kmz_to_kml

    raw = _read_bytes(args.file)
    fmt = args.format
    try:
        if fmt == "kmz" or (fmt is None and raw[:4] == b"PK\x03\x04"):
            fmt, text = "kmz", kmz_to_kml(raw)
        else:
            text = _decode(args.file, raw)
            fmt = fmt or guess_format(args.file, text)
        types = [t.strip() for t in args.types.split(",") if t.strip()] if args.types else None
        res = import_airspace(
            text, fmt, bbox=bbox_arg(args.bbox), types=types, tolerance_m=args.tolerance_m,
            source=Path(args.file).name,
        )  # fmt: skip
    except AirspaceError as exc:
        raise _input_error(f"{args.file}: {fmt}: {exc}") from None
    print_skipped(res.skipped)
    print(f"{args.file}: {fmt}: {res.summary()}")
    if not res.features:
        raise _input_error(
            f"{args.file}: no zone kept, nothing written"
            + (" (see --types: ALL keeps every type)" if res.other_types else "")
            + (" (see --bbox)" if res.outside_bbox else "")
        )
    doc: dict[str, Any] = {"type": "FeatureCollection"}
    box = bbox_arg(args.bbox)
    if box is not None:
        # Every zone of these types that meets the box is in the file: a region cluster
        # checks its region against it (aatc.service.airspace).
        doc["coverage"] = [float(v) for v in box]
    doc["features"] = res.features
    write_json(args.output, doc)
    print(f"wrote {args.output}")
    return 0


# ------------------------------------------------------------------------------------------
# aatc import adsb


def _readsb_folder(path: Path) -> str:
    """A folder of aircraft.json snapshots -> one JSON array of them, in name order."""
    files = sorted(p for p in path.iterdir() if p.name.endswith((".json", ".json.gz")))
    if not files:
        raise _input_error(f"{path}: no .json snapshots in this folder")
    docs = []
    for f in files:
        try:
            docs.append(json.loads(read_text(str(f))))
        except json.JSONDecodeError as exc:
            raise _input_error(f"{f}: not JSON: line {exc.lineno}: {exc.msg}") from None
    return json.dumps(docs)


def cmd_import_adsb(args: argparse.Namespace) -> int:
    from aatc.scenario.adsb import AdsbError, guess_format, import_adsb

    src = Path(args.file)
    if src.is_dir():
        text, fmt = _readsb_folder(src), args.format or "readsb"
        if fmt != "readsb":
            raise _input_error(f"{args.file}: a folder is read as readsb snapshots only")
    else:
        text = read_text(args.file)
        fmt = args.format or guess_format(args.file, text)
    try:
        res = import_adsb(
            text, fmt, bbox=bbox_arg(args.bbox), below_ft=args.below_ft, step_s=args.step_s,
            max_gap_s=args.max_gap_s,
        )  # fmt: skip
    except AdsbError as exc:
        raise _input_error(f"{args.file}: {fmt}: {exc}") from None
    print_skipped(res.skipped)
    print(f"{args.file}: {fmt}: {res.summary()}")
    if not res.entries:
        left = ", ".join(f"{v} {k}" for k, v in sorted(res.filtered.items()) if v)
        hints = [h for k, h in (("bounding box", "see --bbox"), ("above", "see --below-ft"),
                                ("single-point", "a track needs two positions of one aircraft"))
                 if any(k in f and v for f, v in res.filtered.items())]  # fmt: skip
        why = (
            "every record was unreadable (see the skipped lines)"
            if res.read and len(res.skipped) >= res.read
            else f"every record was left out ({'; '.join([left, *hints])})"
            if left
            else "the file holds no position"
        )
        raise _input_error(f"{args.file}: no track kept, nothing written: {why}")
    write_json(
        args.output,
        {"t0Epoch": res.t0_epoch_s, "source": src.name, "mannedAviation": res.entries},
    )
    print(f"wrote {args.output}")
    return 0


def add_bluesky(bs: argparse.ArgumentParser) -> None:
    bs.add_argument("file", help="a BlueSky scenario file (.scn)")
    bs.add_argument("-o", "--output", required=True, metavar="MANNED.json")
    bs.set_defaults(func=cmd_import_bluesky)


# ------------------------------------------------------------------------------------------
# aatc import bluesky


def cmd_import_bluesky(args: argparse.Namespace) -> int:
    from aatc.scenario.formats.bluesky import BlueskyError, read_scn

    try:
        res = read_scn(read_text(args.file))
    except BlueskyError as exc:
        raise _input_error(f"{args.file}: bluesky: {exc}") from None
    print_skipped(res.skipped)
    print(f"{args.file}: bluesky: {res.summary()}")
    if not res.entries:
        raise _input_error(
            f"{args.file}: no aircraft kept, nothing written (see the skipped lines)"
        )
    write_json(args.output, {"source": Path(args.file).name, "mannedAviation": res.entries})
    print(f"wrote {args.output}")
    return 0


# ------------------------------------------------------------------------------------------
# aatc export


def _cmd_export(args: argparse.Namespace) -> int:
    if args.format == "bluesky":
        return _export_bluesky(args)
    from aatc.scenario.export import ExportError, export_log

    try:
        doc = json.loads(read_text(args.file))
    except json.JSONDecodeError as exc:
        raise _input_error(f"{args.file}: not JSON: line {exc.lineno}: {exc.msg}") from None
    try:
        text = export_log(doc, args.format, args.start)
    except ExportError as exc:
        raise _input_error(f"{args.file}: {exc}") from None
    _write_text(args.output, text)
    print(f"wrote {args.output} ({args.format})")
    return 0


def _export_bluesky(args: argparse.Namespace) -> int:
    from aatc.scenario.formats.bluesky import scenario_to_scn
    from aatc.scenario.io import ScenarioError, load_scenarios

    try:
        found = load_scenarios(args.file)
    except ScenarioError as exc:
        raise _input_error(str(exc)) from None
    if args.scenario is not None:
        found = [s for s in found if s.name == args.scenario]
        if not found:
            raise _input_error(f"{args.file}: no scenario named {args.scenario!r}")
    if len(found) > 1:
        names = ", ".join(repr(s.name) for s in found)
        raise _input_error(f"{args.file}: {len(found)} scenarios ({names}); choose one: --scenario")
    sc = found[0]
    _write_text(
        args.output,
        scenario_to_scn(sc, args.drone_type, args.manned_type, args.drone_speed_mps),
    )
    print(
        f"wrote {args.output} (bluesky): {len(sc.drones)} drones, {len(sc.manned)} manned, "
        f"{len(sc.no_fly_zones)} zones as areas"
    )
    return 0


def add_export(ex: argparse.ArgumentParser) -> None:
    from aatc.constants import MAX_SPEED_MPS

    ex.add_argument(
        "file", help="events.json of `aatc run` (geojson|kml|czml|csv) or a scenario (bluesky)"
    )
    ex.add_argument("--format", required=True, choices=("geojson", "kml", "czml", "csv", "bluesky"))
    ex.add_argument("-o", "--output", required=True, metavar="OUT")
    ex.add_argument(
        "--start", default="2000-01-01T00:00:00Z", help="calendar time of t = 0 (ISO-8601, UTC)"
    )
    ex.add_argument("--scenario", help="bluesky: the scenario to write when the file has several")
    ex.add_argument("--drone-type", default="M600", help="bluesky: aircraft type of the drones")
    ex.add_argument("--manned-type", default="C172", help="bluesky: type of the manned aircraft")
    ex.add_argument(
        "--drone-speed-mps", type=float, default=MAX_SPEED_MPS, help="bluesky: drone cruise speed"
    )
    ex.set_defaults(func=_cmd_export)


# ------------------------------------------------------------------------------------------
# aatc adsb-feed


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise _input_error(f"--sbs: want HOST:PORT (e.g. 127.0.0.1:30003), got {text!r}")
    return host, int(port)


def _cmd_adsb_feed(args: argparse.Namespace) -> int:
    import logging

    import zenoh

    from aatc.config import ConfigError, zenoh_config
    from aatc.nodes.adsb_feed import AdsbFeed
    from aatc.nodes.router import wait_for_signal

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if (args.sbs is None) == (args.readsb is None):
        raise _input_error("give one source: --sbs HOST:PORT or --readsb URL|FILE")
    sbs = _host_port(args.sbs) if args.sbs else None
    try:
        session = zenoh.open(zenoh_config("client", connect=args.connect, config_file=args.config))
    except ConfigError as exc:
        raise _input_error(str(exc)) from None
    except Exception as exc:  # zenoh's ZError when no router answers
        raise _input_error(f"cannot connect to {', '.join(args.connect)}: {exc}") from None
    feed = AdsbFeed(
        session, sbs=sbs, readsb=args.readsb, feed_id=args.feed_id, poll_s=args.poll_s,
        stamp=args.stamp, below_ft=args.below_ft,
    )  # fmt: skip
    src = args.sbs or args.readsb
    print(f"aatc adsb-feed: {src} -> {', '.join(args.connect)} ({args.feed_id})", flush=True)
    try:
        wait_for_signal()
    finally:
        feed.close()
        session.close()
        print(f"aatc adsb-feed: {feed.published} position(s) published, {feed.bad_lines} bad")
    return 0


def add_adsb_feed(fd: argparse.ArgumentParser) -> None:
    src = fd.add_mutually_exclusive_group()
    src.add_argument("--sbs", metavar="HOST:PORT", help="SBS-1/BaseStation TCP stream (port 30003)")
    src.add_argument("--readsb", metavar="URL|FILE", help="readsb/dump1090 aircraft.json, polled")
    fd.add_argument(
        "--connect", action="append", required=True, metavar="ENDPOINT",
        help="the service's router(s), e.g. tcp/127.0.0.1:7447",
    )  # fmt: skip
    fd.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    fd.add_argument("--feed-id", default="adsb-feed", help="this feed's name in its messages")
    fd.add_argument("--poll-s", type=float, default=1.0, help="--readsb: seconds between polls")
    fd.add_argument(
        "--stamp", choices=("message", "arrival"), default="message",
        help="time of a report: the message's (UTC) or its arrival (receiver clock not UTC)",
    )  # fmt: skip
    fd.add_argument("--below-ft", type=float, help="publish only aircraft at or below (ft)")
    fd.set_defaults(func=_cmd_adsb_feed)
