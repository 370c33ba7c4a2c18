"""Scenario files: load and validate the 2017 JSON format, and save it back.

This is the only place that parses scenario JSON (``docs/scenario-format.md``
documents the format).  Validation is exhaustive and gentle: every problem in
a file is collected as a :class:`ScenarioIssue` naming its JSON path
(``drones[3].waypoints[0].lat``) and all of them are raised together as one
:class:`ScenarioError`; nothing malformed ever reaches the simulator, and no
``KeyError``/``TypeError`` escapes from here.

Checks happen in two passes.  The first checks each part on its own (types,
ranges, required and unknown keys, polygon validity).  The second, run only on
the parts that passed the first, checks them against each other: unique uids,
no drone start or goal inside a no-fly zone, and every drone waypoint inside
the 40 km x 40 km square around the scenario's reference point (a scenario for a
region, ``settings.region: true``, may span up to ``MAX_REGION_SIDE_M`` instead; the
region that serves it is checked when it is flown, ``aatc.planning.region``).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.validation import explain_validity

from aatc.constants import MAX_AREA_SIDE_M, MAX_REGION_SIDE_M
from aatc.geo.bands import bands_meet, zone_bands
from aatc.geo.frame import LocalFrame
from aatc.reactive.constants import drone_class_problem
from aatc.scenario.model import (
    PLANNER_ALGORITHMS,
    Action,
    DroneSpec,
    MannedAircraft,
    NoFlyZone,
    Scenario,
    ScenarioSettings,
    Waypoint,
)

__all__ = [
    "ScenarioError",
    "ScenarioIssue",
    "load_scenario",
    "load_scenarios",
    "parse_no_fly_zones",
    "parse_scenario",
    "save_scenario",
    "scenario_to_json",
]

#: Altitude ranges (metres) of drone and manned-aircraft waypoints.
DRONE_ALT_RANGE_M = (0.0, 1000.0)
MANNED_ALT_RANGE_M = (0.0, 20000.0)
#: Longitude/latitude ranges: the latitude range is the UTM domain.
LNG_RANGE = (-180.0, 180.0)
LAT_RANGE = (-80.0, 84.0)
#: Fastest manned aircraft we accept (m/s, about 680 kt).
MAX_MANNED_SPEED_MPS = 350.0
ACTION_KINDS = ("move", "silence")

_TOP_KEYS = ("name", "timeLimit", "drones")
_TOP_OPTIONAL = ("noFlyZones", "mannedAviation", "description", "settings")
_SETTINGS_KEYS = (
    "cellSizeM",
    "nfzMarginM",
    "waypointRadiusM",
    "stuckTimeoutS",
    "planner",
    "region",
)
_DRONE_KEYS = ("uid", "startTime", "waypoints")
_WAYPOINT_KEYS = ("lng", "lat", "alt")
_MANNED_KEYS = ("startTime", "waypoints")
_MANNED_OPTIONAL = ("uid", "speed", "times")
#: NFZ altitude limits (``properties``), metres: the range accepted.
NFZ_LIMIT_RANGE_M = (-1000.0, 100000.0)
_FEATURE_OPTIONAL = ("properties", "id", "bbox")
_GEOMETRY_KEYS = ("type", "coordinates")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class ScenarioIssue(NamedTuple):
    """One problem in a scenario: where (a JSON path, "" for the whole file) and what."""

    path: str
    message: str


class ScenarioError(ValueError):
    """A scenario file or object is invalid; ``issues`` lists every problem found."""

    def __init__(self, issues: Iterable[ScenarioIssue], source: str = "<scenario>") -> None:
        self.issues: list[ScenarioIssue] = list(issues)
        self.source: str = source
        super().__init__(self._render())

    def _render(self) -> str:
        lines = []
        for issue in self.issues:
            if issue.path:
                lines.append(f"{self.source}: {issue.path}: {issue.message}")
            else:
                lines.append(f"{self.source}: {issue.message}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self._render()

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across processes
        return (type(self), (self.issues, self.source))


# ----------------------------------------------------------------------------
# small helpers


class _JsonObject(dict):  # type: ignore[type-arg]
    """A JSON object that remembers keys the file spelled more than once."""

    duplicates: tuple[str, ...] = ()


def _object_pairs(pairs: list[tuple[str, Any]]) -> _JsonObject:
    obj = _JsonObject()
    dups: list[str] = []
    for k, v in pairs:
        if k in obj and k not in dups:
            dups.append(k)
        obj[k] = v
    if dups:
        obj.duplicates = tuple(dups)
    return obj


def _key(path: str, key: object) -> str:
    """The path of ``key`` inside the object at ``path``."""
    if isinstance(key, str) and _IDENT.fullmatch(key):
        return f"{path}.{key}" if path else key
    return f"{path}[{json.dumps(key) if isinstance(key, str) else repr(key)}]"


def _index(path: str, i: int) -> str:
    return f"{path}[{i}]"


def _describe(value: object) -> str:
    """A value as a JSON-minded reader would name it, for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean " + ("true" if value else "false")
    if isinstance(value, int | float):
        return f"number {_fmt(float(value)) if isinstance(value, float) else value}"
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"string {json.dumps(text)}"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)} item{'' if len(value) == 1 else 's'}"
    if isinstance(value, Mapping):
        return "an object"
    return f"a Python {type(value).__name__}"


def _fmt(x: float) -> str:
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return f"{x:g}" if abs(x) < 1e15 else repr(x)


_Ring = tuple[tuple[float, float], ...]


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_fmt(lo)}"
    assert hi is not None
    return f"{'<' if hi_open else '<='} {_fmt(hi)}"


def _is_array(value: object) -> bool:
    return isinstance(value, list | tuple)


class _Parser:
    """Collects issues while it walks one scenario object."""

    def __init__(self) -> None:
        self.issues: list[ScenarioIssue] = []

    def add(self, path: str, message: str) -> None:
        self.issues.append(ScenarioIssue(path, message))

    # -- structure ----------------------------------------------------------

    def obj(self, value: object, path: str, what: str) -> Mapping[str, Any] | None:
        if not isinstance(value, Mapping):
            self.add(path, f"{what} must be an object, got {_describe(value)}")
            return None
        for dup in getattr(value, "duplicates", ()):
            self.add(_key(path, dup), f"duplicate key {dup!r} (the last one would win)")
        return value

    def keys(
        self,
        obj: Mapping[str, Any],
        path: str,
        required: tuple[str, ...],
        optional: tuple[str, ...] = (),
    ) -> None:
        allowed = required + optional
        for k in required:
            if k not in obj:
                self.add(_key(path, k), f"missing required key {k!r}")
        for k in obj:
            if k not in allowed:
                self.add(
                    _key(path, k), f"unknown key {k!r} (allowed: {', '.join(sorted(allowed))})"
                )

    def array(
        self, obj: Mapping[str, Any], key: str, path: str, *, min_len: int = 0, what: str = ""
    ) -> list[Any] | None:
        """``obj[key]`` as a list; ``None`` if missing (already reported) or wrong."""
        if key not in obj:
            return None
        value = obj[key]
        p = _key(path, key)
        if not _is_array(value):
            self.add(p, f"must be an array, got {_describe(value)}")
            return None
        if len(value) < min_len:
            self.add(p, f"must have at least {min_len} {what or 'entries'}, got {len(value)}")
            return None
        return list(value)

    def number(
        self,
        value: object,
        path: str,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        unit: str = "",
    ) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.add(path, f"must be a number, got {_describe(value)}")
            return None
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.add(
                path,
                f"must be a finite number, got {_fmt(x)} (NaN and Infinity are not valid JSON)",
            )
            return None
        too_low = lo is not None and (x <= lo if lo_open else x < lo)
        too_high = hi is not None and (x >= hi if hi_open else x > hi)
        if too_low or too_high:
            u = f" {unit}" if unit else ""
            self.add(path, f"must be {_range_text(lo, hi, lo_open, hi_open)}{u}, got {_fmt(x)}")
            return None
        return x

    def field_number(
        self, obj: Mapping[str, Any], key: str, path: str, **limits: Any
    ) -> float | None:
        if key not in obj:
            return None
        return self.number(obj[key], _key(path, key), **limits)

    def field_string(
        self, obj: Mapping[str, Any], key: str, path: str, *, nonempty: bool = True
    ) -> str | None:
        if key not in obj:
            return None
        value = obj[key]
        p = _key(path, key)
        if not isinstance(value, str):
            self.add(p, f"must be a string, got {_describe(value)}")
            return None
        if nonempty and not value.strip():
            self.add(p, "must be a non-empty string")
            return None
        return value

    def json_value(self, value: object, path: str) -> Any:
        """A deep copy of free-form JSON (NFZ properties) as plain dicts and lists."""
        if value is None or isinstance(value, bool | str | int):
            return value
        if isinstance(value, float):
            if not math.isfinite(value):
                self.add(path, f"must be a finite number, got {_fmt(value)} (not valid JSON)")
            return value
        if _is_array(value):
            return [self.json_value(v, _index(path, i)) for i, v in enumerate(value)]
        if isinstance(value, Mapping):
            for dup in getattr(value, "duplicates", ()):
                self.add(_key(path, dup), f"duplicate key {dup!r} (the last one would win)")
            out: dict[str, Any] = {}
            for k, v in value.items():
                if not isinstance(k, str):
                    self.add(_key(path, k), f"object keys must be strings, got {_describe(k)}")
                    continue
                out[k] = self.json_value(v, _key(path, k))
            return out
        self.add(path, f"must be a JSON value, got {_describe(value)}")
        return None

    # -- scenario parts -----------------------------------------------------
    # Each part parser returns None when it (or anything inside it) added an
    # issue, so that cross checks only ever see individually valid parts.

    def waypoint(self, value: object, path: str, alt_range: tuple[float, float]) -> Waypoint | None:
        n0 = len(self.issues)
        obj = self.obj(value, path, "a waypoint")
        if obj is None:
            return None
        self.keys(obj, path, _WAYPOINT_KEYS)
        lng = self.field_number(obj, "lng", path, lo=LNG_RANGE[0], hi=LNG_RANGE[1], unit="deg")
        lat = self.field_number(obj, "lat", path, lo=LAT_RANGE[0], hi=LAT_RANGE[1], unit="deg")
        alt = self.field_number(obj, "alt", path, lo=alt_range[0], hi=alt_range[1], unit="m")
        if len(self.issues) > n0 or lng is None or lat is None or alt is None:
            return None
        return Waypoint(lng, lat, alt)

    def waypoints(
        self, obj: Mapping[str, Any], path: str, alt_range: tuple[float, float]
    ) -> tuple[Waypoint, ...] | None:
        items = self.array(obj, "waypoints", path, min_len=2, what="waypoints (start and goal)")
        if items is None:
            return None
        p = _key(path, "waypoints")
        wps = [self.waypoint(w, _index(p, i), alt_range) for i, w in enumerate(items)]
        if any(w is None for w in wps):
            return None
        return tuple(w for w in wps if w is not None)

    def action(self, value: object, path: str) -> Action | None:
        n0 = len(self.issues)
        obj = self.obj(value, path, "an action")
        if obj is None:
            return None
        kind = obj.get("action")
        allowed = ("action", "startTime", "ttl", "target")
        for k in ("action", "startTime", "ttl"):
            if k not in obj:
                self.add(_key(path, k), f"missing required key {k!r}")
        if kind == "move" and "target" not in obj:
            self.add(_key(path, "target"), "missing required key 'target' (a 'move' needs one)")
        for k in obj:
            if k not in allowed:
                self.add(_key(path, k), f"unknown key {k!r} (allowed: {', '.join(allowed)})")
            elif k == "target" and kind == "silence":
                self.add(_key(path, k), "'target' is not allowed in a 'silence' action")
        if "action" in obj and kind not in ACTION_KINDS:
            self.add(
                _key(path, "action"),
                f"must be one of {', '.join(map(repr, ACTION_KINDS))}, got {_describe(kind)}",
            )
        start = self.field_number(obj, "startTime", path, lo=0.0, unit="s")
        ttl = self.field_number(obj, "ttl", path, lo=0.0, lo_open=True, unit="s")
        target = None
        if "target" in obj and kind != "silence":
            target = self.waypoint(obj["target"], _key(path, "target"), DRONE_ALT_RANGE_M)
        if len(self.issues) > n0 or start is None or ttl is None:
            return None
        return Action(kind, start, ttl, target)

    def drone(self, value: object, path: str) -> DroneSpec | None:
        n0 = len(self.issues)
        obj = self.obj(value, path, "a drone")
        if obj is None:
            return None
        self.keys(obj, path, _DRONE_KEYS, ("actions", "expectUnreachable", "droneClass"))
        uid = self.field_string(obj, "uid", path)
        start = self.field_number(obj, "startTime", path, lo=0.0, unit="s")
        wps = self.waypoints(obj, path, DRONE_ALT_RANGE_M)
        actions: list[Action | None] = []
        items = self.array(obj, "actions", path)
        if items is not None:
            p = _key(path, "actions")
            actions = [self.action(a, _index(p, i)) for i, a in enumerate(items)]
        expect = obj.get("expectUnreachable", False)
        if not isinstance(expect, bool):
            self.add(
                _key(path, "expectUnreachable"), f"must be true or false, got {_describe(expect)}"
            )
        drone_class = obj.get("droneClass")
        if drone_class is not None:
            problem = drone_class_problem(drone_class)
            if problem:
                self.add(_key(path, "droneClass"), problem)
        elif "droneClass" in obj:
            self.add(_key(path, "droneClass"), "must be a class name, got null (omit the key)")
        if len(self.issues) > n0 or uid is None or start is None or wps is None:
            return None
        acts = tuple(a for a in actions if a is not None)
        return DroneSpec(uid, start, wps, acts, expect, drone_class)

    def manned(self, value: object, path: str, index: int) -> MannedAircraft | None:
        n0 = len(self.issues)
        obj = self.obj(value, path, "a manned aircraft")
        if obj is None:
            return None
        self.keys(obj, path, _MANNED_KEYS, _MANNED_OPTIONAL)
        if "speed" not in obj and "times" not in obj:
            self.add(_key(path, "speed"), "missing required key 'speed' (or 'times')")
        uid = self.field_string(obj, "uid", path) if "uid" in obj else f"m{index}"
        start = self.field_number(obj, "startTime", path, lo=0.0, unit="s")
        wps = self.waypoints(obj, path, MANNED_ALT_RANGE_M)
        speed = self.field_number(
            obj, "speed", path, lo=0.0, lo_open=True, hi=MAX_MANNED_SPEED_MPS, unit="m/s"
        )
        times = None
        if "times" in obj:
            times = self.manned_times(obj["times"], _key(path, "times"), wps)
        if len(self.issues) > n0 or uid is None or start is None or wps is None:
            return None
        if times is not None:
            if speed is None:
                speed = _mean_speed(wps, times)
            return MannedAircraft(uid, start, wps, speed, times)
        if speed is None:
            return None
        return MannedAircraft(uid, start, wps, speed)

    def manned_times(
        self, value: object, path: str, wps: tuple[Waypoint, ...] | None
    ) -> tuple[float, ...] | None:
        """``times``: seconds after ``startTime`` at each waypoint, 0 first, increasing."""
        if not _is_array(value):
            self.add(path, f"must be an array of numbers, got {_describe(value)}")
            return None
        n0 = len(self.issues)
        ts = [self.number(v, _index(path, i), lo=0.0, unit="s") for i, v in enumerate(value)]
        if len(self.issues) > n0:
            return None
        times = tuple(float(t) for t in ts if t is not None)
        if wps is not None and len(times) != len(wps):
            self.add(path, f"must have one time per waypoint ({len(wps)}), got {len(times)}")
            return None
        if times and times[0] != 0.0:
            self.add(_index(path, 0), f"must be 0 (the time at startTime), got {_fmt(times[0])}")
            return None
        for i in range(1, len(times)):
            if times[i] <= times[i - 1]:
                self.add(
                    _index(path, i),
                    f"times must increase strictly: {_fmt(times[i])} after {_fmt(times[i - 1])}",
                )
                return None
        if wps is not None:
            speeds = _segment_speeds(wps, times)
            bad = np.flatnonzero(speeds > MAX_MANNED_SPEED_MPS)
            if len(bad):
                i = int(bad[0])
                self.add(
                    _index(path, i + 1),
                    f"waypoints {i} -> {i + 1} imply {speeds[i]:.0f} m/s, faster than "
                    f"{_fmt(MAX_MANNED_SPEED_MPS)} m/s",
                )
                return None
        return times

    def settings(self, value: object, path: str) -> ScenarioSettings | None:
        n0 = len(self.issues)
        obj = self.obj(value, path, "settings")
        if obj is None:
            return None
        self.keys(obj, path, (), _SETTINGS_KEYS)
        vals: dict[str, Any] = {}
        specs: list[tuple[str, str, dict[str, Any]]] = [
            ("cellSizeM", "cell_size_m", {"lo": 1.0, "hi": 1000.0, "unit": "m"}),
            ("nfzMarginM", "nfz_margin_m", {"lo": 0.0, "hi": 1000.0, "unit": "m"}),
            ("waypointRadiusM", "waypoint_radius_m", {"lo": 0.1, "hi": 100.0, "unit": "m"}),
            ("stuckTimeoutS", "stuck_timeout_s", {"lo": 0.0, "lo_open": True, "unit": "s"}),
        ]
        for key, attr, limits in specs:
            x = self.field_number(obj, key, path, **limits)
            if x is not None:
                vals[attr] = x
        if "planner" in obj:
            planner = obj["planner"]
            if isinstance(planner, str) and planner in PLANNER_ALGORITHMS:
                vals["planner"] = planner
            else:
                self.add(
                    _key(path, "planner"),
                    f"must be one of {', '.join(map(repr, PLANNER_ALGORITHMS))}, "
                    f"got {_describe(planner)}",
                )
        if "region" in obj:
            region = obj["region"]
            if isinstance(region, bool):
                vals["region"] = region
            else:
                self.add(_key(path, "region"), f"must be true or false, got {_describe(region)}")
        if len(self.issues) > n0:
            return None
        return ScenarioSettings(**vals)

    def position(self, value: object, path: str) -> tuple[float, float] | None:
        if not _is_array(value) or len(value) not in (2, 3):
            self.add(
                path,
                "a position must be an array [lng, lat] or [lng, lat, alt], "
                f"got {_describe(value)}",
            )
            return None
        n0 = len(self.issues)
        lng = self.number(value[0], _index(path, 0), lo=LNG_RANGE[0], hi=LNG_RANGE[1], unit="deg")
        lat = self.number(value[1], _index(path, 1), lo=LAT_RANGE[0], hi=LAT_RANGE[1], unit="deg")
        if len(value) == 3:
            self.number(value[2], _index(path, 2))  # the altitude is ignored, but must be sane
        if len(self.issues) > n0 or lng is None or lat is None:
            return None
        return (lng, lat)

    def ring(self, value: object, path: str) -> tuple[tuple[float, float], ...] | None:
        if not _is_array(value):
            self.add(path, f"a linear ring must be an array of positions, got {_describe(value)}")
            return None
        pts = [self.position(p, _index(path, i)) for i, p in enumerate(value)]
        if any(p is None for p in pts):
            return None
        ring = tuple(p for p in pts if p is not None)
        if len(ring) < 4:
            self.add(path, f"a linear ring needs at least 4 positions, got {len(ring)}")
            return None
        if ring[0] != ring[-1]:
            self.add(
                path,
                f"the ring is not closed: its first position [{_fmt(ring[0][0])}, "
                f"{_fmt(ring[0][1])}] differs from its last [{_fmt(ring[-1][0])}, "
                f"{_fmt(ring[-1][1])}]",
            )
            return None
        return ring

    def polygon(
        self, value: object, path: str, zone: str
    ) -> tuple[_Ring, tuple[_Ring, ...]] | None:
        if not _is_array(value) or not value:
            self.add(
                path,
                "polygon coordinates must be a non-empty array of rings (exterior first), "
                f"got {_describe(value)}",
            )
            return None
        rings = [self.ring(r, _index(path, i)) for i, r in enumerate(value)]
        if any(r is None for r in rings):
            return None
        exterior, *holes = (r for r in rings if r is not None)
        poly = Polygon(exterior, holes)
        if not poly.is_valid:
            self.add(path, f"{zone}: invalid polygon: {explain_validity(poly)}")
            return None
        if not poly.area > 0.0:
            self.add(path, f"{zone}: invalid polygon: its area is zero")
            return None
        return exterior, tuple(holes)

    def feature_id(self, value: object, path: str) -> str | int | float | None:
        if isinstance(value, str):
            return value
        if isinstance(value, int | float) and not isinstance(value, bool):
            x = self.number(value, path)
            return value if x is not None else None
        self.add(path, f"must be a string or a number, got {_describe(value)}")
        return None

    def zone_limits(self, props: Mapping[str, Any], path: str) -> None:
        """``lowerM``/``upperM`` (optional): the zone's altitude band in metres."""
        lo = hi = None
        for key in ("lowerM", "upperM"):
            if key in props:
                x = self.number(
                    props[key], _key(path, key), lo=NFZ_LIMIT_RANGE_M[0], hi=NFZ_LIMIT_RANGE_M[1],
                    unit="m",
                )  # fmt: skip
                if key == "lowerM":
                    lo = x
                else:
                    hi = x
        if lo is not None and hi is not None and not lo < hi:
            self.add(
                _key(path, "upperM"),
                f"must be above lowerM ({_fmt(lo)} m), got {_fmt(hi)} m",
            )

    def no_fly_zone(self, value: object, path: str) -> list[NoFlyZone] | None:
        n0 = len(self.issues)
        obj = self.obj(value, path, "a no-fly zone (a GeoJSON Feature)")
        if obj is None:
            return None
        self.keys(obj, path, ("type", "geometry"), _FEATURE_OPTIONAL)
        if "type" in obj and obj["type"] != "Feature":
            self.add(_key(path, "type"), f'must be "Feature", got {_describe(obj["type"])}')
        props: dict[str, Any] = {}
        if obj.get("properties") is not None:
            pp = _key(path, "properties")
            if self.obj(obj["properties"], pp, "properties") is not None:
                props = self.json_value(obj["properties"], pp)
        fid = self.feature_id(obj["id"], _key(path, "id")) if "id" in obj else None
        if "bbox" in obj:
            self.bbox(obj["bbox"], _key(path, "bbox"))
        name = props.get("name")
        zone = f"zone {name!r}" if isinstance(name, str) and name else "zone"
        self.zone_limits(props, _key(path, "properties"))
        polys: list[tuple[_Ring, tuple[_Ring, ...]] | None] = []
        if "geometry" in obj:
            polys = self.geometry(obj["geometry"], _key(path, "geometry"), zone)
        if len(self.issues) > n0 or not polys or any(p is None for p in polys):
            return None
        zones = []
        n = len(polys)
        for k, poly in enumerate(polys, start=1):
            assert poly is not None
            part = dict(props)
            if n > 1:
                if isinstance(name, str) and name:
                    part["name"] = f"{name} #{k}"
                part["multiPolygonPart"] = k
                part["multiPolygonParts"] = n
            zones.append(NoFlyZone(poly[0], poly[1], part, fid))
        return zones

    def bbox(self, value: object, path: str) -> None:
        """GeoJSON's optional bounding box: checked for sanity, then dropped."""
        if not _is_array(value) or len(value) not in (4, 6):
            self.add(path, f"must be an array of 4 or 6 numbers, got {_describe(value)}")
            return
        for i, b in enumerate(value):
            self.number(b, _index(path, i))

    def geometry(
        self, value: object, path: str, zone: str
    ) -> list[tuple[_Ring, tuple[_Ring, ...]] | None]:
        geom = self.obj(value, path, "geometry")
        if geom is None:
            return []
        self.keys(geom, path, _GEOMETRY_KEYS, ("bbox",))
        if "bbox" in geom:
            self.bbox(geom["bbox"], _key(path, "bbox"))
        gtype = geom.get("type")
        if "type" in geom and gtype not in ("Polygon", "MultiPolygon"):
            self.add(
                _key(path, "type"), f'must be "Polygon" or "MultiPolygon", got {_describe(gtype)}'
            )
            return []
        if "coordinates" not in geom or "type" not in geom:
            return []
        cp = _key(path, "coordinates")
        coords = geom["coordinates"]
        if gtype == "Polygon":
            return [self.polygon(coords, cp, zone)]
        if not _is_array(coords) or not coords:
            self.add(
                cp,
                "MultiPolygon coordinates must be a non-empty array of polygons, "
                f"got {_describe(coords)}",
            )
            return []
        return [self.polygon(c, _index(cp, i), zone) for i, c in enumerate(coords)]

    # -- the whole scenario -------------------------------------------------

    def scenario(self, data: object, prefix: str) -> Scenario | None:
        top = self.obj(data, prefix, "a scenario")
        if top is None:
            return None
        self.keys(top, prefix, _TOP_KEYS, _TOP_OPTIONAL)
        name = self.field_string(top, "name", prefix)
        time_limit = self.field_number(top, "timeLimit", prefix, lo=0.0, lo_open=True, unit="s")
        description = ""
        if "description" in top:
            description = self.field_string(top, "description", prefix, nonempty=False) or ""
        settings = ScenarioSettings()
        if "settings" in top:
            settings = self.settings(top["settings"], _key(prefix, "settings")) or settings

        drone_items = self.array(top, "drones", prefix) or []
        dp = _key(prefix, "drones")
        drones = [(i, self.drone(d, _index(dp, i))) for i, d in enumerate(drone_items)]
        zones: list[tuple[int, list[NoFlyZone] | None]] = []
        items = self.array(top, "noFlyZones", prefix)
        if items is not None:
            zp = _key(prefix, "noFlyZones")
            zones = [(i, self.no_fly_zone(z, _index(zp, i))) for i, z in enumerate(items)]
        manned: list[tuple[int, MannedAircraft | None]] = []
        manned_items = self.array(top, "mannedAviation", prefix) or []
        mp = _key(prefix, "mannedAviation")
        manned = [(i, self.manned(m, _index(mp, i), i)) for i, m in enumerate(manned_items)]

        self.check_uids(prefix, drone_items, manned_items)
        self.check_drones_vs_zones(prefix, drones, zones)
        if drones and all(d is not None for _, d in drones):
            self.check_extent(prefix, [d for _, d in drones if d is not None], settings.region)

        if self.issues:
            return None
        assert name is not None and time_limit is not None
        return Scenario(
            name=name,
            time_limit_s=time_limit,
            drones=tuple(d for _, d in drones if d is not None),
            no_fly_zones=tuple(z for _, zs in zones for z in (zs or ())),
            manned=tuple(m for _, m in manned if m is not None),
            settings=settings,
            description=description,
        )

    # -- cross checks -------------------------------------------------------

    def check_uids(self, prefix: str, drones: list[Any], manned: list[Any]) -> None:
        """Uids are unique across drones and manned aircraft (checked on the raw
        items, so that a duplicate is reported even if its drone has other issues)."""
        seen: dict[str, str] = {}
        entries: list[tuple[object, str, str]] = []
        for i, d in enumerate(drones):
            if isinstance(d, Mapping):
                entries.append((d.get("uid"), _key(_index(_key(prefix, "drones"), i), "uid"), ""))
        for i, m in enumerate(manned):
            if isinstance(m, Mapping):
                mpath = _index(_key(prefix, "mannedAviation"), i)
                if "uid" in m:
                    entries.append((m["uid"], _key(mpath, "uid"), ""))
                else:
                    entries.append(
                        (f"m{i}", mpath, " (the default uid of an aircraft without one)")
                    )
        for uid, path, note in entries:
            if not isinstance(uid, str) or not uid.strip():
                continue
            if uid in seen:
                self.add(path, f"duplicate uid {uid!r}{note}; first used at {seen[uid]}")
            else:
                seen[uid] = path

    def check_drones_vs_zones(
        self,
        prefix: str,
        drones: list[tuple[int, DroneSpec | None]],
        zones: list[tuple[int, list[NoFlyZone] | None]],
    ) -> None:
        polys: list[tuple[str, Polygon, NoFlyZone]] = []
        for i, zs in zones:
            for z in zs or ():
                label = _index(_key(prefix, "noFlyZones"), i)
                if z.name:
                    label += f" ({z.name!r})"
                poly = Polygon(z.exterior, z.holes)
                shapely.prepare(poly)
                polys.append((label, poly, z))
        if not polys:
            return
        for i, d in drones:
            if d is None:
                continue
            wp_path = _key(_index(_key(prefix, "drones"), i), "waypoints")
            pts = shapely.points([(w.lng, w.lat) for w in d.waypoints])
            alts = np.array([w.alt for w in d.waypoints])
            for label, poly, z in polys:
                # Only where the zone's band (with the service's vertical margin) covers the
                # waypoint's altitude: a drone may start or land above a zone capped below it.
                lo, hi = zone_bands([(z.lower_m, z.upper_m)], 1)
                inside = shapely.intersects(poly, pts) & bands_meet(lo, hi, alts)[:, 0]
                for j in np.flatnonzero(inside):
                    what = "start position" if j == 0 else "goal waypoint"
                    self.add(
                        _index(wp_path, int(j)),
                        f"drone {d.uid!r}: {what} lies inside (or on the edge of) "
                        f"no-fly zone {label}",
                    )

    def check_extent(self, prefix: str, drones: list[DroneSpec], region: bool = False) -> None:
        """Every drone waypoint and ``move`` target within the square round the reference
        point: 40 km a side, or ``MAX_REGION_SIDE_M`` for a region scenario."""
        ref = Scenario("", 1.0, tuple(drones)).reference_lnglat()
        frame = LocalFrame.around(*ref)
        side_m = MAX_REGION_SIDE_M if region else MAX_AREA_SIDE_M
        half = side_m / 2.0
        points: list[tuple[str, str, Waypoint]] = []
        for i, d in enumerate(drones):
            dpath = _index(_key(prefix, "drones"), i)
            for j, w in enumerate(d.waypoints):
                points.append((_index(_key(dpath, "waypoints"), j), d.uid, w))
            for j, a in enumerate(d.actions):
                if a.target is not None:
                    apath = _key(_index(_key(dpath, "actions"), j), "target")
                    points.append((apath, d.uid, a.target))
        xy = frame.xy(
            np.array([w.lng for _, _, w in points]), np.array([w.lat for _, _, w in points])
        ).reshape(-1, 2)
        square = f"{side_m / 1000.0:g} km x {side_m / 1000.0:g} km"
        if region:
            where, hint = f"{square} square a region scenario may span, centred on its", ""
        else:
            where = f"{square} area centred on the scenario's"
            hint = '; a scenario for a whole region says so with "settings": {"region": true}'
        for (path, drone, _w), (x, y) in zip(points, xy, strict=True):
            out = max(abs(x), abs(y)) - half if np.isfinite(x) and np.isfinite(y) else math.inf
            if out > 0.0:
                self.add(
                    path,
                    f"drone {drone!r}: lies {out / 1000.0:.1f} km outside the {where} reference "
                    f"point (lng {ref[0]:.6f}, lat {ref[1]:.6f}): local x = {x / 1000.0:.1f} km, "
                    f"y = {y / 1000.0:.1f} km (limit +/-{half / 1000.0:g} km){hint}",
                )


# ----------------------------------------------------------------------------
# public API


def parse_scenario(data: object, source: str = "<scenario>", path_prefix: str = "") -> Scenario:
    """Validate a decoded JSON object and build its :class:`Scenario`.

    Raises :class:`ScenarioError` listing every issue; issue paths start with
    ``path_prefix`` (e.g. ``"[2]"`` for the third scenario of an array file).
    """
    parser = _Parser()
    try:
        scenario = parser.scenario(data, path_prefix)
    except RecursionError:
        parser.add(path_prefix, "the scenario is nested too deeply")
        scenario = None
    if scenario is None or parser.issues:
        raise ScenarioError(parser.issues or [ScenarioIssue(path_prefix, "invalid")], source)
    return scenario


def parse_no_fly_zones(features: object, source: str = "<zones>") -> tuple[NoFlyZone, ...]:
    """Validate a list of GeoJSON Features (a scenario's ``noFlyZones``, or the
    ``features`` of an airspace file) by the scenario format's own rules.

    Raises :class:`ScenarioError` listing every bad feature by index (``features[i]``).
    """
    parser = _Parser()
    zones: list[NoFlyZone] = []
    if not _is_array(features):
        parser.add("features", f"must be an array of GeoJSON Features, got {_describe(features)}")
    else:
        for i, feature in enumerate(features):  # type: ignore[arg-type]
            zones.extend(parser.no_fly_zone(feature, _index("features", i)) or ())
    if parser.issues:
        raise ScenarioError(parser.issues, source)
    return tuple(zones)


def _read_json(path: str | os.PathLike[str]) -> tuple[object, str]:
    source = os.fspath(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise ScenarioError([ScenarioIssue("", "file not found")], source) from None
    except IsADirectoryError:
        raise ScenarioError([ScenarioIssue("", "is a directory, not a file")], source) from None
    except OSError as e:
        raise ScenarioError(
            [ScenarioIssue("", f"cannot read the file: {e.strerror or e}")], source
        ) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(
            [ScenarioIssue("", f"not UTF-8 text (bad byte at offset {e.start})")], source
        ) from None
    try:
        return json.loads(text, object_pairs_hook=_object_pairs), source
    except json.JSONDecodeError as e:
        raise ScenarioError(
            [ScenarioIssue("", f"invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}")],
            source,
        ) from None
    except RecursionError:
        raise ScenarioError([ScenarioIssue("", "JSON nested too deeply")], source) from None


def load_scenarios(path: str | os.PathLike[str]) -> list[Scenario]:
    """Load a file holding one scenario object or a non-empty JSON array of them."""
    data, source = _read_json(path)
    if not _is_array(data):
        return [parse_scenario(data, source)]
    assert isinstance(data, list)
    if not data:
        raise ScenarioError(
            [
                ScenarioIssue(
                    "", "the array is empty: a file holds one scenario or an array of them"
                )
            ],
            source,
        )
    issues: list[ScenarioIssue] = []
    scenarios: list[Scenario] = []
    names: dict[str, int] = {}
    for i, item in enumerate(data):
        try:
            s = parse_scenario(item, source, _index("", i))
        except ScenarioError as e:
            issues.extend(e.issues)
            continue
        if s.name in names:
            issues.append(
                ScenarioIssue(
                    _key(_index("", i), "name"),
                    f"duplicate scenario name {s.name!r}; first used at [{names[s.name]}]",
                )
            )
        names.setdefault(s.name, i)
        scenarios.append(s)
    if issues:
        raise ScenarioError(issues, source)
    return scenarios


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Load a file that holds exactly one scenario (an object, or an array of one)."""
    scenarios = load_scenarios(path)
    if len(scenarios) != 1:
        raise ScenarioError(
            [ScenarioIssue("", f"expected exactly one scenario, the file holds {len(scenarios)}")],
            os.fspath(path),
        )
    return scenarios[0]


def _num(x: float) -> int | float:
    """Integral floats as ints, so saved files read ``"alt": 60`` not ``60.0``."""
    if float(x).is_integer() and abs(x) < 2**53:
        return int(x)
    return float(x)


def _waypoint_json(w: Waypoint) -> dict[str, Any]:
    return {"lng": _num(w.lng), "lat": _num(w.lat), "alt": _num(w.alt)}


def _ring_json(ring: tuple[tuple[float, float], ...]) -> list[list[int | float]]:
    return [[_num(lng), _num(lat)] for lng, lat in ring]


def scenario_to_json(s: Scenario) -> dict[str, Any]:
    """The JSON object for ``s``; ``parse_scenario(scenario_to_json(s)) == s``.

    Every zone is written as its own Polygon feature (a MultiPolygon read in
    comes back as its parts); settings equal to their defaults are left out.
    """
    out: dict[str, Any] = {"name": s.name}
    if s.description:
        out["description"] = s.description
    out["timeLimit"] = _num(s.time_limit_s)
    default = ScenarioSettings()
    settings: dict[str, Any] = {}
    for key, attr in [
        ("cellSizeM", "cell_size_m"),
        ("nfzMarginM", "nfz_margin_m"),
        ("waypointRadiusM", "waypoint_radius_m"),
        ("stuckTimeoutS", "stuck_timeout_s"),
    ]:
        if getattr(s.settings, attr) != getattr(default, attr):
            settings[key] = _num(getattr(s.settings, attr))
    if s.settings.planner != default.planner:
        settings["planner"] = s.settings.planner
    if s.settings.region:
        settings["region"] = True
    if settings:
        out["settings"] = settings
    drones = []
    for d in s.drones:
        dj: dict[str, Any] = {
            "uid": d.uid,
            "startTime": _num(d.start_time_s),
            "waypoints": [_waypoint_json(w) for w in d.waypoints],
        }
        if d.actions:
            acts = []
            for a in d.actions:
                aj: dict[str, Any] = {"action": a.action}
                if a.target is not None:
                    aj["target"] = _waypoint_json(a.target)
                aj["startTime"] = _num(a.start_time_s)
                aj["ttl"] = _num(a.ttl_s)
                acts.append(aj)
            dj["actions"] = acts
        if d.expect_unreachable:
            dj["expectUnreachable"] = True
        if d.drone_class is not None:
            dj["droneClass"] = d.drone_class
        drones.append(dj)
    out["drones"] = drones
    zones = []
    for z in s.no_fly_zones:
        fj: dict[str, Any] = {"type": "Feature"}
        if z.feature_id is not None:
            fj["id"] = z.feature_id
        fj["properties"] = json.loads(json.dumps(z.properties))
        fj["geometry"] = {
            "type": "Polygon",
            "coordinates": [_ring_json(z.exterior), *(_ring_json(h) for h in z.holes)],
        }
        zones.append(fj)
    out["noFlyZones"] = zones
    manned = []
    for m in s.manned:
        mj: dict[str, Any] = {
            "uid": m.uid,
            "startTime": _num(m.start_time_s),
            "speed": _num(m.speed_mps),
            "waypoints": [_waypoint_json(w) for w in m.waypoints],
        }
        if m.times_s is not None:
            mj["times"] = [_num(t) for t in m.times_s]
        manned.append(mj)
    out["mannedAviation"] = manned
    return out


def _segment_speeds(wps: tuple[Waypoint, ...], times: tuple[float, ...]) -> np.ndarray:
    """Ground speed (m/s) on each segment of a time-stamped track (3-D distance / time)."""
    a = np.array([[w.lng, w.lat, w.alt] for w in wps])
    frame = LocalFrame.around(float(a[0, 0]), float(a[0, 1]))
    xyz = frame.to_local(a[:, 0], a[:, 1], a[:, 2])
    return np.linalg.norm(np.diff(xyz, axis=0), axis=1) / np.diff(np.asarray(times))


def _mean_speed(wps: tuple[Waypoint, ...], times: tuple[float, ...]) -> float:
    dist = _segment_speeds(wps, times) * np.diff(np.asarray(times))
    return round(min(max(float(dist.sum()) / times[-1], 0.1), MAX_MANNED_SPEED_MPS), 3)


def save_scenario(s: Scenario | list[Scenario], path: str | os.PathLike[str]) -> None:
    """Write one scenario (an object) or several (an array) as pretty JSON (indent 2)."""
    data: Any = [scenario_to_json(x) for x in s] if isinstance(s, list) else scenario_to_json(s)
    text = json.dumps(data, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    Path(path).write_text(text, encoding="utf-8")
