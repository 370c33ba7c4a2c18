"""Tests for ``aatc.scenario.io``: loading, validating and saving scenario files.

Each error test builds a valid scenario, breaks one thing, and checks that the
issue names the exact JSON path; the suite test loads every file in
``scenarios/``.
"""

from __future__ import annotations

import copy
import json
import math
import pickle
import random
from pathlib import Path
from typing import Any

import pytest

from aatc.scenario import (
    Scenario,
    ScenarioError,
    ScenarioIssue,
    load_scenario,
    load_scenarios,
    parse_scenario,
    save_scenario,
    scenario_to_json,
)

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"

# A point in Westminster and offsets of roughly 100 m in each axis.
LNG0, LAT0 = -0.1300, 51.5000
DLNG, DLAT = 0.00144, 0.0009


def wp(dx: float, dy: float, alt: float = 60.0) -> dict[str, float]:
    """A waypoint ``dx`` x 100 m east and ``dy`` x 100 m north of the base point."""
    return {"lng": LNG0 + dx * DLNG, "lat": LAT0 + dy * DLAT, "alt": alt}


def square(cx: float, cy: float, half: float) -> list[list[float]]:
    """A closed square ring (lng/lat) centred at (cx, cy) in the 100 m units."""
    pts = [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half)]
    pts += [(cx - half, cy + half), (cx - half, cy - half)]
    return [[LNG0 + x * DLNG, LAT0 + y * DLAT] for x, y in pts]


def valid() -> dict[str, Any]:
    return {
        "name": "unit",
        "description": "a scenario for unit tests",
        "timeLimit": 600,
        "settings": {"cellSizeM": 5, "planner": "astar"},
        "drones": [
            {"uid": "d1", "startTime": 1, "waypoints": [wp(-5, 0), wp(0, 3, 80.5), wp(5, 0)]},
            {
                "uid": "d2",
                "startTime": 2.5,
                "waypoints": [wp(0, -5), wp(0, 5)],
                "actions": [
                    {"action": "move", "target": wp(2, 2), "startTime": 10, "ttl": 30},
                    {"action": "silence", "startTime": 50, "ttl": 20},
                ],
            },
        ],
        "noFlyZones": [
            {
                "type": "Feature",
                "id": "nfz-1",
                "properties": {"name": "Block", "note": {"free": [1, "form", None]}},
                "geometry": {"type": "Polygon", "coordinates": [square(0, 0, 1)]},
            },
            {
                "type": "Feature",
                "properties": None,
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [
                        [[*p, 30.0] for p in square(-3, -3, 0.8)],
                        square(-3, -3, 0.3)[::-1],
                    ],
                },
            },
        ],
        "mannedAviation": [
            {"uid": "heli1", "startTime": 0, "speed": 30, "waypoints": [wp(-20, 1), wp(20, 1)]},
            {"startTime": 5, "speed": 60, "waypoints": [wp(1, -20, 300), wp(1, 20, 300)]},
        ],
    }


def issues_of(data: object) -> list[ScenarioIssue]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "t.json")
    return info.value.issues


def paths_of(data: object) -> list[str]:
    return [i.path for i in issues_of(data)]


def only_issue(data: object) -> ScenarioIssue:
    issues = issues_of(data)
    assert len(issues) == 1, issues
    return issues[0]


# --------------------------------------------------------------------------
# valid scenarios


def test_valid_scenario_parses_into_the_model() -> None:
    s = parse_scenario(valid())
    assert s.name == "unit"
    assert s.time_limit_s == 600.0
    assert s.settings.cell_size_m == 5.0 and s.settings.planner == "astar"
    assert s.settings.nfz_margin_m == 30.0  # default kept
    assert [d.uid for d in s.drones] == ["d1", "d2"]
    assert s.drones[0].waypoints[1].alt == 80.5
    assert s.drones[1].actions[0].action == "move"
    assert s.drones[1].actions[0].target is not None
    assert s.drones[1].actions[1].action == "silence"
    assert s.drones[1].actions[1].target is None
    assert [m.uid for m in s.manned] == ["heli1", "m1"]  # default uid is m{index}
    assert s.no_fly_zones[0].name == "Block"
    assert s.no_fly_zones[0].feature_id == "nfz-1"
    assert s.no_fly_zones[1].properties == {}
    assert len(s.no_fly_zones[1].holes) == 1
    assert s.no_fly_zones[1].exterior[0] == s.no_fly_zones[1].exterior[-1]


def test_round_trip_through_json_object() -> None:
    s = parse_scenario(valid())
    again = parse_scenario(scenario_to_json(s))
    assert again == s


def test_round_trip_through_file(tmp_path: Path) -> None:
    s = parse_scenario(valid())
    path = tmp_path / "s.json"
    save_scenario(s, path)
    assert load_scenario(path) == s
    text = path.read_text()
    assert text.startswith('{\n  "name": "unit"')  # pretty, indent 2
    json.loads(text)  # plain standard JSON


def test_array_file_round_trip_and_prefixed_paths(tmp_path: Path) -> None:
    a = parse_scenario(valid())
    b_data = valid()
    b_data["name"] = "other"
    b = parse_scenario(b_data)
    path = tmp_path / "many.json"
    save_scenario([a, b], path)
    assert load_scenarios(path) == [a, b]
    with pytest.raises(ScenarioError):
        load_scenario(path)  # two scenarios, not one

    broken = [valid(), valid(), valid()]
    broken[1]["name"] = "n1"
    broken[2]["name"] = "n2"
    broken[2]["drones"][0]["waypoints"][0]["lat"] = "north"
    path.write_text(json.dumps(broken))
    with pytest.raises(ScenarioError) as info:
        load_scenarios(path)
    assert [i.path for i in info.value.issues] == ["[2].drones[0].waypoints[0].lat"]


def test_multipolygon_becomes_several_zones_and_round_trips() -> None:
    data = valid()
    data["noFlyZones"] = [
        {
            "type": "Feature",
            "properties": {"name": "Parks"},
            "geometry": {
                "type": "MultiPolygon",
                "coordinates": [[square(0, 0, 1)], [square(0, 8, 1)]],
            },
        }
    ]
    s = parse_scenario(data)
    assert [z.name for z in s.no_fly_zones] == ["Parks #1", "Parks #2"]
    assert s.no_fly_zones[1].properties["multiPolygonPart"] == 2
    assert parse_scenario(scenario_to_json(s)) == s


def test_minimal_2017_scenario_with_no_drones() -> None:
    s = parse_scenario({"name": "empty", "timeLimit": 1, "drones": []})
    assert s.drones == () and s.no_fly_zones == () and s.manned == ()
    assert parse_scenario(scenario_to_json(s)) == s


# --------------------------------------------------------------------------
# one error each


def test_missing_key() -> None:
    data = valid()
    del data["drones"][1]["startTime"]
    issue = only_issue(data)
    assert issue.path == "drones[1].startTime"
    assert "missing" in issue.message


def test_missing_top_level_key() -> None:
    data = valid()
    del data["timeLimit"]
    assert paths_of(data) == ["timeLimit"]


def test_wrong_type() -> None:
    data = valid()
    data["drones"][0]["waypoints"][2]["alt"] = "60"
    issue = only_issue(data)
    assert issue.path == "drones[0].waypoints[2].alt"
    assert "must be a number" in issue.message and "string" in issue.message


def test_waypoints_not_a_list() -> None:
    data = valid()
    data["drones"][0]["waypoints"] = {"lng": 0}
    assert paths_of(data) == ["drones[0].waypoints"]


def test_bool_is_not_a_number() -> None:
    data = valid()
    data["drones"][1]["actions"][0]["ttl"] = True
    issue = only_issue(data)
    assert issue.path == "drones[1].actions[0].ttl"
    assert "boolean" in issue.message


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_infinity_are_rejected(bad: float) -> None:
    data = valid()
    data["drones"][0]["waypoints"][0]["lng"] = bad
    issue = only_issue(data)
    assert issue.path == "drones[0].waypoints[0].lng"
    assert "finite" in issue.message


def test_nan_literal_in_a_file(tmp_path: Path) -> None:
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(valid()).replace('"timeLimit": 600', '"timeLimit": NaN'))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert [i.path for i in info.value.issues] == ["timeLimit"]
    assert "NaN" in str(info.value)


def test_out_of_range_lat() -> None:
    data = valid()
    data["drones"][0]["waypoints"][1]["lat"] = 85.0
    issue = only_issue(data)
    assert issue.path == "drones[0].waypoints[1].lat"
    assert "[-80, 84]" in issue.message


@pytest.mark.parametrize(
    ("mutate", "path"),
    [
        (lambda d: d.__setitem__("timeLimit", 0), "timeLimit"),
        (lambda d: d["drones"][0].__setitem__("startTime", -1), "drones[0].startTime"),
        (
            lambda d: d["drones"][0]["waypoints"][0].__setitem__("alt", 1001),
            "drones[0].waypoints[0].alt",
        ),
        (
            lambda d: d["drones"][0]["waypoints"][0].__setitem__("lng", 181),
            "drones[0].waypoints[0].lng",
        ),
        (lambda d: d["mannedAviation"][0].__setitem__("speed", 351), "mannedAviation[0].speed"),
        (lambda d: d["mannedAviation"][0].__setitem__("speed", 0), "mannedAviation[0].speed"),
        (
            lambda d: d["mannedAviation"][1]["waypoints"][0].__setitem__("alt", 20001),
            "mannedAviation[1].waypoints[0].alt",
        ),
        (lambda d: d["settings"].__setitem__("cellSizeM", 0.5), "settings.cellSizeM"),
        (lambda d: d["settings"].__setitem__("waypointRadiusM", 0), "settings.waypointRadiusM"),
        (lambda d: d["settings"].__setitem__("stuckTimeoutS", 0), "settings.stuckTimeoutS"),
        (lambda d: d["settings"].__setitem__("nfzMarginM", -1), "settings.nfzMarginM"),
        (lambda d: d["settings"].__setitem__("planner", "dijkstra"), "settings.planner"),
        (lambda d: d["drones"][0].__setitem__("uid", ""), "drones[0].uid"),
        (lambda d: d["drones"][0]["waypoints"].pop(), None),  # 2 left: still fine
        (lambda d: d["drones"][1].__setitem__("waypoints", [wp(0, 0)]), "drones[1].waypoints"),
        (
            lambda d: d["drones"][1]["actions"][0].__setitem__("action", "dance"),
            "drones[1].actions[0].action",
        ),
        (lambda d: d["drones"][1]["actions"][0].pop("target"), "drones[1].actions[0].target"),
        (
            lambda d: d["drones"][1]["actions"][1].__setitem__("target", wp(1, 1)),
            "drones[1].actions[1].target",
        ),
        (lambda d: d.__setitem__("description", 3), "description"),
        (lambda d: d["noFlyZones"][0].__setitem__("type", "feature"), "noFlyZones[0].type"),
        (lambda d: d["noFlyZones"][0].__setitem__("id", [1]), "noFlyZones[0].id"),
        (lambda d: d["noFlyZones"][0].__setitem__("properties", []), "noFlyZones[0].properties"),
        (
            lambda d: d["noFlyZones"][0]["geometry"].__setitem__("type", "LineString"),
            "noFlyZones[0].geometry.type",
        ),
        (
            lambda d: d["noFlyZones"][0]["geometry"]["coordinates"][0].__setitem__(1, [1.0]),
            "noFlyZones[0].geometry.coordinates[0][1]",
        ),
        (
            lambda d: d["noFlyZones"][0]["geometry"]["coordinates"][0][1].__setitem__(1, 99.0),
            "noFlyZones[0].geometry.coordinates[0][1][1]",
        ),
        (
            lambda d: d["noFlyZones"][0]["geometry"].__setitem__("coordinates", []),
            "noFlyZones[0].geometry.coordinates",
        ),
    ],
)
def test_values_out_of_range_or_malformed(mutate: Any, path: str | None) -> None:
    data = valid()
    mutate(data)
    if path is None:
        parse_scenario(data)
    else:
        assert paths_of(data) == [path]


def test_unknown_key() -> None:
    data = valid()
    data["drones"][0]["waypoints"][0]["foo"] = 1
    issue = only_issue(data)
    assert issue.path == "drones[0].waypoints[0].foo"
    assert issue.message == "unknown key 'foo' (allowed: alt, lat, lng)"


@pytest.mark.parametrize(
    ("where", "path"),
    [
        (lambda d: d, "speedLimit"),
        (lambda d: d["settings"], "settings.speedLimit"),
        (lambda d: d["drones"][1], "drones[1].speedLimit"),
        (lambda d: d["drones"][1]["actions"][0], "drones[1].actions[0].speedLimit"),
        (lambda d: d["mannedAviation"][0], "mannedAviation[0].speedLimit"),
        (lambda d: d["noFlyZones"][0], "noFlyZones[0].speedLimit"),
        (lambda d: d["noFlyZones"][0]["geometry"], "noFlyZones[0].geometry.speedLimit"),
    ],
)
def test_unknown_keys_everywhere(where: Any, path: str) -> None:
    data = valid()
    where(data)["speedLimit"] = 3
    issue = only_issue(data)
    assert issue.path == path
    assert issue.message.startswith("unknown key 'speedLimit' (allowed: ")


def test_any_key_is_allowed_in_nfz_properties() -> None:
    data = valid()
    data["noFlyZones"][0]["properties"]["speedLimit"] = {"any": ["thing"]}
    s = parse_scenario(data)
    assert s.no_fly_zones[0].properties["speedLimit"] == {"any": ["thing"]}


def test_duplicate_uid_between_drones() -> None:
    data = valid()
    data["drones"][1]["uid"] = "d1"
    issue = only_issue(data)
    assert issue.path == "drones[1].uid"
    assert "duplicate uid 'd1'" in issue.message and "drones[0].uid" in issue.message


def test_duplicate_uid_between_drone_and_manned_default() -> None:
    data = valid()
    data["drones"][0]["uid"] = "m1"  # the default uid of mannedAviation[1]
    issue = only_issue(data)
    assert issue.path == "mannedAviation[1]"
    assert "duplicate uid 'm1'" in issue.message


def test_duplicate_key_in_the_file(tmp_path: Path) -> None:
    path = tmp_path / "dup.json"
    text = json.dumps(valid(), indent=1).replace('"uid": "d2"', '"uid": "d2", "uid": "d3"')
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert [i.path for i in info.value.issues] == ["drones[1].uid"]


def test_unclosed_ring() -> None:
    data = valid()
    data["noFlyZones"][0]["geometry"]["coordinates"][0].pop()
    issue = only_issue(data)
    assert issue.path == "noFlyZones[0].geometry.coordinates[0]"
    assert "not closed" in issue.message


def test_ring_with_too_few_positions() -> None:
    data = valid()
    ring = data["noFlyZones"][0]["geometry"]["coordinates"][0]
    data["noFlyZones"][0]["geometry"]["coordinates"][0] = [ring[0], ring[1], ring[0]]
    issue = only_issue(data)
    assert issue.path == "noFlyZones[0].geometry.coordinates[0]"
    assert "at least 4" in issue.message


def test_self_intersecting_polygon_names_the_zone() -> None:
    data = valid()
    ring = square(0, 0, 1)
    ring[1], ring[2] = ring[2], ring[1]  # a bow tie
    data["noFlyZones"][0]["geometry"]["coordinates"] = [ring]
    issue = only_issue(data)
    assert issue.path == "noFlyZones[0].geometry.coordinates"
    assert "'Block'" in issue.message
    assert "Self-intersection" in issue.message


def test_zero_area_polygon() -> None:
    data = valid()
    a, b = [LNG0, LAT0], [LNG0 + DLNG, LAT0]
    data["noFlyZones"][0]["geometry"]["coordinates"] = [[a, b, [LNG0 + 2 * DLNG, LAT0], a]]
    issue = only_issue(data)
    assert issue.path == "noFlyZones[0].geometry.coordinates"
    assert "invalid polygon" in issue.message


def test_hole_outside_its_shell() -> None:
    data = valid()
    data["noFlyZones"][1]["geometry"]["coordinates"][1] = square(3, 3, 0.2)
    issue = only_issue(data)
    assert issue.path == "noFlyZones[1].geometry.coordinates"
    assert "Hole" in issue.message


def test_start_inside_nfz() -> None:
    data = valid()
    data["drones"][0]["waypoints"][0] = wp(0.2, -0.3)
    issue = only_issue(data)
    assert issue.path == "drones[0].waypoints[0]"
    assert "'d1'" in issue.message
    assert "noFlyZones[0]" in issue.message and "'Block'" in issue.message


def test_goal_on_nfz_boundary_is_inside() -> None:
    data = valid()
    data["drones"][0]["waypoints"][2] = wp(1, 0)  # on the east edge of the square
    assert paths_of(data) == ["drones[0].waypoints[2]"]


def test_goal_inside_a_hole_is_allowed() -> None:
    data = valid()
    data["drones"][0]["waypoints"][2] = wp(-3, -3)
    assert parse_scenario(data).drones[0].waypoints[2].lat == pytest.approx(LAT0 - 3 * DLAT)


def test_rogue_move_target_inside_nfz_is_allowed() -> None:
    data = valid()
    data["drones"][1]["actions"][0]["target"] = wp(0, 0)
    parse_scenario(data)


def test_waypoint_30_km_out() -> None:
    data = valid()
    # d1 spans 60 km east-west, so the reference point is in the middle and both of
    # its ends are about 30 km from it: 10 km beyond the 20 km half-side.
    data["drones"][0]["waypoints"][0] = wp(-300, 0)
    data["drones"][0]["waypoints"][2] = wp(300, 0)
    issues = issues_of(data)
    assert [i.path for i in issues] == ["drones[0].waypoints[0]", "drones[0].waypoints[2]"]
    assert "10.0 km outside" in issues[0].message


def test_a_region_scenario_may_go_beyond_40_km_and_round_trips() -> None:
    data = valid()
    data["drones"][0]["waypoints"][0] = wp(-300, 0)
    data["drones"][0]["waypoints"][2] = wp(300, 0)
    # Without the key the 40 km square holds, and the message says how to lift it.
    issue = issues_of(data)[0]
    assert issue.path == "drones[0].waypoints[0]"
    assert "drone 'd1'" in issue.message and '"region": true' in issue.message
    data["settings"]["region"] = True
    s = parse_scenario(data)
    assert s.settings.region
    assert scenario_to_json(s)["settings"]["region"] is True
    assert parse_scenario(scenario_to_json(s)) == s
    # False is the default and is not written back.
    data["settings"]["region"] = False
    with pytest.raises(ScenarioError):
        parse_scenario(data)
    assert "region" not in scenario_to_json(parse_scenario(valid())).get("settings", {})


def test_a_region_scenario_still_has_a_limit_and_the_flag_is_a_boolean() -> None:
    data = valid()
    data["settings"]["region"] = True
    # 500 km north: the reference point moves half-way, and both ends are 50 km too far.
    data["drones"][1]["waypoints"][1] = wp(0, 5000)
    issues = issues_of(data)
    assert "drones[1].waypoints[1]" in [i.path for i in issues]
    issue = next(i for i in issues if i.path == "drones[1].waypoints[1]")
    assert "drone 'd2'" in issue.message
    assert "400 km x 400 km square a region scenario may span" in issue.message
    data = valid()
    data["settings"]["region"] = "yes"
    issue = only_issue(data)
    assert issue.path == "settings.region"
    assert issue.message == 'must be true or false, got string "yes"'


def test_rogue_target_out_of_the_area() -> None:
    data = valid()
    data["drones"][1]["actions"][0]["target"] = wp(0, 300)
    assert paths_of(data) == ["drones[1].actions[0].target"]


def test_manned_aircraft_may_fly_outside_the_area() -> None:
    data = valid()
    data["mannedAviation"][0]["waypoints"][1] = wp(600, 1)
    parse_scenario(data)


def test_invalid_json_reports_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{\n  "name": "x",\n  "timeLimit": 10,\n  "drones": [,]\n}\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    (issue,) = info.value.issues
    assert issue.path == ""
    assert "line 4" in issue.message and "column" in issue.message
    assert str(info.value).startswith(f"{path}: invalid JSON at line 4")


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.json"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.source == str(path)
    assert str(info.value) == f"{path}: file not found"


def test_directory_and_non_utf8(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="directory"):
        load_scenario(tmp_path)
    path = tmp_path / "latin1.json"
    path.write_bytes(b'{"name": "caf\xe9"}')
    with pytest.raises(ScenarioError, match="UTF-8"):
        load_scenario(path)


def test_empty_array_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.json"
    path.write_text("[]")
    with pytest.raises(ScenarioError, match="empty"):
        load_scenarios(path)


@pytest.mark.parametrize("top", [None, 3, "scenario", [1, 2]])
def test_top_level_not_an_object(top: object) -> None:
    with pytest.raises(ScenarioError):
        parse_scenario(top)


# --------------------------------------------------------------------------
# many errors at once


def test_all_errors_are_reported_at_once() -> None:
    data = valid()
    data["name"] = 7
    data["drones"][0]["waypoints"][0]["lat"] = -91
    data["drones"][0]["waypoints"][1]["alt"] = False
    data["drones"][1]["uid"] = "d1"
    data["drones"][1]["actions"][1]["ttl"] = -5
    data["noFlyZones"][0]["geometry"]["coordinates"][0].pop()
    data["mannedAviation"][0]["speed"] = math.nan
    data["bogus"] = {}
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "many.json")
    err = info.value
    assert sorted(i.path for i in err.issues) == sorted(
        [
            "name",
            "drones[0].waypoints[0].lat",
            "drones[0].waypoints[1].alt",
            "drones[1].uid",
            "drones[1].actions[1].ttl",
            "noFlyZones[0].geometry.coordinates[0]",
            "mannedAviation[0].speed",
            "bogus",
        ]
    )
    lines = str(err).splitlines()
    assert len(lines) == len(err.issues)
    assert all(line.startswith("many.json: ") for line in lines)
    assert "many.json: drones[0].waypoints[0].lat: must be in [-80, 84] deg, got -91" in lines


def test_error_is_a_value_error_and_pickles() -> None:
    data = valid()
    data["name"] = ""
    with pytest.raises(ValueError) as info:
        parse_scenario(data, "p.json")
    err = info.value
    assert isinstance(err, ScenarioError)
    again = pickle.loads(pickle.dumps(err))
    assert again.issues == err.issues and again.source == "p.json" and str(again) == str(err)


def test_path_prefix() -> None:
    data = valid()
    data["drones"][0]["uid"] = None
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, path_prefix="[4]")
    assert [i.path for i in info.value.issues] == ["[4].drones[0].uid"]


def _mutate(node: Any, rng: random.Random) -> Any:
    """Replace one random node of a JSON tree with a random junk value."""
    junk = [None, True, 0, -1, 1e308, math.nan, "", "x", [], {}, [[]], {"a": 1}, [1, 2, 3]]
    if isinstance(node, dict) and node and rng.random() < 0.9:
        k = rng.choice(list(node))
        node[k] = _mutate(node[k], rng)
        return node
    if isinstance(node, list) and node and rng.random() < 0.9:
        i = rng.randrange(len(node))
        node[i] = _mutate(node[i], rng)
        return node
    return rng.choice(junk)


def test_random_corruption_never_escapes_as_another_exception() -> None:
    rng = random.Random(2017)
    base = valid()
    for _ in range(2000):
        data = copy.deepcopy(base)
        for _ in range(rng.randint(1, 3)):
            data = _mutate(data, rng)
        try:
            s = parse_scenario(data)
        except ScenarioError as e:
            assert e.issues
            assert all(isinstance(i.path, str) and i.message for i in e.issues)
        else:
            assert isinstance(s, Scenario)
            assert parse_scenario(scenario_to_json(s)) == s


# --------------------------------------------------------------------------
# the scenario suite


SUITE = sorted(SCENARIO_DIR.glob("*.json"))


def test_the_suite_is_there() -> None:
    assert len(SUITE) >= 14


@pytest.mark.parametrize("path", SUITE, ids=[p.name for p in SUITE])
def test_every_suite_scenario_loads(path: Path) -> None:
    scenarios = load_scenarios(path)
    for s in scenarios:
        assert s.description
        assert parse_scenario(scenario_to_json(s)) == s


def test_the_documented_example_is_valid() -> None:
    doc = (SCENARIO_DIR.parent / "docs" / "scenario-format.md").read_text()
    example = doc.split("```json\n", 1)[1].split("```", 1)[0]
    s = parse_scenario(json.loads(example), "docs/scenario-format.md")
    assert [d.uid for d in s.drones] == ["d1", "d2", "r1"]
    assert s.settings.planner == "theta"
    assert s.manned[0].uid == "heli1"
