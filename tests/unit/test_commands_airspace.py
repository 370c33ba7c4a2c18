"""``aatc airspace add|remove``: reading the zone's polygon (the service part is
``tests/integration/test_zenoh_geofence.py``)."""

from __future__ import annotations

import json

import pytest

from aatc.commands import build_parser
from aatc.commands.airspace import parse_polygon, ring_of_geojson
from aatc.commands.errors import UserError

SQUARE = [(-0.13, 51.5), (-0.12, 51.5), (-0.12, 51.51), (-0.13, 51.51), (-0.13, 51.5)]


def test_a_polygon_on_the_command_line_is_closed_for_you() -> None:
    assert parse_polygon("-0.13,51.5; -0.12,51.5;-0.12,51.51;-0.13,51.51") == SQUARE
    assert parse_polygon("-0.13,51.5;-0.12,51.5;-0.12,51.51;-0.13,51.51;-0.13,51.5") == SQUARE
    with pytest.raises(UserError, match=r"--polygon: point 1: want LNG,LAT, got '-0.12'"):
        parse_polygon("-0.13,51.5;-0.12;-0.12,51.51")


def test_the_ring_of_a_geojson_polygon_feature_or_one_feature_collection() -> None:
    geom = {"type": "Polygon", "coordinates": [[[x, y, 0.0] for x, y in SQUARE]]}
    feature = {"type": "Feature", "properties": {}, "geometry": geom}
    for doc in (geom, feature, {"type": "FeatureCollection", "features": [feature]}):
        assert ring_of_geojson(json.loads(json.dumps(doc)), "z.geojson") == SQUARE
    with pytest.raises(UserError, match="want one zone"):
        ring_of_geojson({"type": "FeatureCollection", "features": [feature, feature]}, "z")
    with pytest.raises(UserError, match=r"want a GeoJSON Polygon.*'MultiPolygon'"):
        ring_of_geojson({"type": "MultiPolygon", "coordinates": []}, "z")


def test_the_command_line_takes_a_negative_polygon_and_needs_connect_and_id() -> None:
    argv = ["airspace", "add", "--connect", "tcp/127.0.0.1:7447", "--id", "z1",
            "--polygon", "-0.13,51.5;-0.12,51.5;-0.12,51.51", "--upper-m", "120"]  # fmt: skip
    args = build_parser(argv).parse_args(argv)
    assert args.polygon.startswith("-0.13") and args.upper_m == 120.0 and args.id == "z1"
    argv = ["airspace", "remove", "--connect", "tcp/127.0.0.1:7447"]
    with pytest.raises(SystemExit):
        build_parser(argv).parse_args(argv)
