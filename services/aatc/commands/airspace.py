"""``aatc airspace add|remove``: an operator's live no-fly zones, at run time.

Thin: read the polygon (``--geojson FILE`` or ``--polygon "lng,lat;..."``), send it to the
service at ``--connect`` (``aatc.client.Client.add_zone`` / ``remove_zone``, the query on
``aatc/svc/airspace``: ``docs/protocol.md``, "Live geofences") and print its answer.  The
service validates the zone; a bad one is refused with its reason (``bad_zone``), one line,
exit code 2.  The dev node (``aatc serve``) serves it, and so do a cluster's frontends,
which pass it on to the areas it concerns and say which took it: one that did not is
named on stderr, with why, and the exit code is 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from aatc.commands.common import OVER_ZENOH
from aatc.commands.errors import OS_ERRORS, UserError, map_errors

__all__ = ["add_add", "add_remove", "parse_polygon", "ring_of_geojson"]


def parse_polygon(text: str) -> list[tuple[float, float]]:
    """``"lng,lat;lng,lat;..."`` -> the ring, closed (the first point repeated last) if
    it is not already."""
    ring = []
    for i, pair in enumerate(p for p in text.split(";") if p.strip()):
        try:
            lng, lat = (float(x) for x in pair.split(","))
        except ValueError:
            raise UserError(
                f"--polygon: point {i}: want LNG,LAT, got {pair.strip()!r} "
                '(the polygon is "lng,lat;lng,lat;...")'
            ) from None
        ring.append((lng, lat))
    return _closed(ring)


def _closed(ring: list[tuple[float, float]]) -> list[tuple[float, float]]:
    if ring and ring[0] != ring[-1]:
        ring.append(ring[0])
    return ring


def ring_of_geojson(doc: Any, source: str) -> list[tuple[float, float]]:
    """The outer ring of the one Polygon in ``doc``: a Polygon geometry, a Feature of one,
    or a FeatureCollection of exactly one."""
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        features = doc.get("features")
        if not isinstance(features, list) or len(features) != 1:
            n = len(features) if isinstance(features, list) else "no"
            raise UserError(f"{source}: want one zone (one feature), got {n} features")
        doc = features[0]
    if isinstance(doc, dict) and doc.get("type") == "Feature":
        doc = doc.get("geometry")
    if not isinstance(doc, dict) or doc.get("type") != "Polygon":
        got = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise UserError(f"{source}: want a GeoJSON Polygon (or a Feature of one), got {got!r}")
    rings = doc.get("coordinates")
    if not isinstance(rings, list) or not rings or not isinstance(rings[0], list):
        raise UserError(f"{source}: the Polygon has no coordinates")
    ring = []
    for i, pt in enumerate(rings[0]):
        point = pt if isinstance(pt, list) and len(pt) >= 2 else None
        try:
            ring.append((float(point[0]), float(point[1])))  # type: ignore[index]
        except (TypeError, ValueError):
            bad = f"coordinates[0][{i}]: want [lng, lat], got {pt!r}"
            raise UserError(f"{source}: {bad}") from None
    return ring


def _read_geojson(path: str) -> list[tuple[float, float]]:
    with map_errors(rules=(OS_ERRORS,)), open(path, encoding="utf-8-sig") as fh:
        text = fh.read()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not JSON: line {exc.lineno}: {exc.msg}") from None
    return ring_of_geojson(doc, path)


def _client(args: argparse.Namespace) -> Any:
    from aatc.client.core import Client

    with map_errors(also=OVER_ZENOH):
        return Client(list(args.connect), args.config)


def _say(reply: Any) -> int:
    """Print the answer; 1 if some area of a cluster did not take it (0 otherwise)."""
    zones = ", ".join(reply.zones) or "none"
    on = ", ".join(reply.in_force) or "none"
    done = "added or changed" if reply.op == "add" else "removed"
    # A cluster's frontend names the areas that took it (a dev node names none).
    where = f" in areas: {', '.join(reply.areas)}" if reply.areas else ""
    if reply.planners:  # and the planner replicas that route round it
        where += f" and planner replicas: {', '.join(reply.planners)}"
    print(
        f"aatc airspace: zone {reply.zone_id!r} {done}{where} at service time {reply.t:g} s; "
        f"live zones: {zones} (in force: {on})"
    )
    for area, why in reply.failed:
        print(f"aatc airspace: area {area} did not take it: {why}", file=sys.stderr)
    return 1 if reply.failed else 0


def _cmd_add(args: argparse.Namespace) -> int:
    if (args.geojson is None) == (args.polygon is None):
        raise UserError("give the zone's polygon: --geojson FILE or --polygon 'lng,lat;...'")
    ring = _read_geojson(args.geojson) if args.geojson else parse_polygon(args.polygon)
    with _client(args) as client, map_errors(also=OVER_ZENOH):
        reply = client.add_zone(
            args.id, ring, lower_m=args.lower_m, upper_m=args.upper_m,
            start_s=args.start_s, end_s=args.end_s,
        )  # fmt: skip
    return _say(reply)


def _cmd_remove(args: argparse.Namespace) -> int:
    with _client(args) as client, map_errors(also=OVER_ZENOH):
        reply = client.remove_zone(args.id)
    return _say(reply)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect", action="append", required=True, metavar="ENDPOINT",
        help="the service's router(s), e.g. tcp/127.0.0.1:7447 (repeat for every router)",
    )  # fmt: skip
    p.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    p.add_argument("--id", required=True, help="the zone's id (an add of a known id changes it)")


def add_add(p: argparse.ArgumentParser) -> None:
    _common(p)
    shape = p.add_mutually_exclusive_group()
    shape.add_argument(
        "--geojson", metavar="FILE", help="the zone: a GeoJSON Polygon, Feature or one-feature "
        "FeatureCollection (its outer ring)",
    )  # fmt: skip
    shape.add_argument(
        "--polygon", metavar="LNG,LAT;...",
        help="the zone's corners in degrees, 'lng,lat;lng,lat;...' (closed for you)",
    )  # fmt: skip
    p.add_argument("--lower-m", type=float, help="the zone's floor, metres (default: ground)")
    p.add_argument("--upper-m", type=float, help="the zone's ceiling, metres (default: none)")
    p.add_argument(
        "--start-s", type=float, help="in force from this service time, s (default: at once)"
    )
    p.add_argument(
        "--end-s", type=float, help="gone at this service time, s (default: until removed)"
    )
    p.set_defaults(func=_cmd_add)


def add_remove(p: argparse.ArgumentParser) -> None:
    _common(p)
    p.set_defaults(func=_cmd_remove)
