"""Live geofences in the service core: ``Area.add_zone`` / ``Area.remove_zone``."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from builders import drone, scenario, wp

from aatc.service.area import Area, DroneStatus
from aatc.service.environment import Environment
from aatc.service.geofence import ZoneError, check_lnglat_zone
from aatc.service.types import CommandKind, Registration, TelemetryBatch

BOX = [(400, -100), (600, -100), (600, 100), (400, 100), (400, -100)]
#: The same box in lng/lat (the builders' metres are not the area's local frame).
RING = [(wp(x, y)["lng"], wp(x, y)["lat"]) for x, y in BOX]


def _lla(x: float, y: float, alt: float = 60.0) -> tuple[float, float, float]:
    p = wp(x, y, alt)
    return (p["lng"], p["lat"], p["alt"])


def _area(planner: str | None = None) -> Area:
    extra = {"settings": {"planner": planner}} if planner else {}
    sc = scenario([drone("a", (0, 0), (1000, 0)), drone("b", (0, 300), (1000, 300))], **extra)
    area = Area(Environment.from_scenario(sc))
    for uid, y in (("a", 0.0), ("b", 300.0)):
        pts = np.array([_lla(0, y), _lla(1000, y)])
        assert area.register(Registration(uid, pts, 1.0)).routed
    return area


def _fly(area: Area, t: float, **pos: tuple[float, float]) -> None:
    for uid, (x, y) in pos.items():
        area.ingest(TelemetryBatch.single(uid, t, _lla(x, y), (5.0, 0.0, 0.0)))
    area.tick(t)


def _clearance(area: Area, uid: str, poly: shapely.Polygon, first: int = 0) -> float:
    route = area.route_of(uid)
    assert route is not None
    return float(shapely.LineString(route.points_m[first:, :2]).distance(poly))


@pytest.mark.parametrize("planner", [None, "astar", "theta"])
def test_zone_across_a_route_is_avoided_with_the_margin_within_two_ticks(planner) -> None:
    area = _area(planner)
    assert planner is None or area.env.settings.planner == planner
    _fly(area, 1.0, a=(0, 0), b=(0, 300))
    before_b = area.route_of("b")
    assert area.route_of("a").length_m == pytest.approx(1000.0, abs=1.0)
    zone = area.add_zone("z1", RING)
    assert area.zones_in_force() == ("z1",)
    _fly(area, 2.0, a=(5, 0), b=(5, 300))
    _fly(area, 3.0, a=(10, 0), b=(10, 300))
    margin = area.env.settings.nfz_margin_m
    assert area.route_of("a").length_m > 1000.0
    assert _clearance(area, "a", zone.polygon_m) >= margin - 1e-6
    assert area.route_of("b") is before_b  # its route never came near the zone
    assert any(e["type"] == "replan" and e["uid"] == "a" for e in area.drain_events())
    # The reactive layer and the stray check see the zone too.
    ends = area.env.frame.to_local(*np.array([_lla(0, 0), _lla(1000, 0)]).T)
    assert not area.env.segments_clear(ends[:1], ends[1:])[0]
    assert len(area.env.nfz.polygons) == 1


def test_zone_given_in_lnglat_is_the_same_zone() -> None:
    area = _area()
    zone = area.add_zone("z1", RING)
    local = area.env.frame.to_local(*np.array(RING).T, np.zeros(len(RING)))[:, :2]
    same = area.add_zone("z2", polygon_m=local)
    assert zone.polygon_m.equals_exact(same.polygon_m, 1e-6)
    assert zone.polygon_m.area == pytest.approx(200.0 * 200.0, rel=1e-3)


@pytest.mark.parametrize("planner", [None, "theta"])
def test_a_drone_inside_a_new_zone_is_led_out_the_shortest_way(planner) -> None:
    area = _area(planner)
    _fly(area, 1.0, a=(490, 10), b=(0, 300))
    zone = area.add_zone("z1", RING)
    _fly(area, 2.0, a=(490, 10), b=(5, 300))
    route = area.route_of("a")
    exit_xy = route.points_m[1, :2]
    margin = area.env.settings.nfz_margin_m
    north = zone.polygon_m.bounds[3]
    here = area.env.frame.to_local(*_lla(490, 10))
    goal = area.env.frame.to_local(*_lla(1000, 0))
    # Straight out of the nearest side (north, 90 m away), to the margin and a little more.
    assert np.allclose(route.points_m[0, :2], here[:2])
    assert exit_xy[1] > north + margin and abs(exit_xy[0] - here[0]) < 1.0
    assert exit_xy[1] < north + margin + 2 * area.env.grid.cell_size_m
    assert not route.is_goal[1]
    assert _clearance(area, "a", zone.polygon_m, first=1) >= margin - 1e-6
    assert route.is_goal[-1] and np.allclose(route.points_m[-1, :2], goal[:2], atol=0.5)
    assert area.status_of("a") == DroneStatus.ACTIVE  # never grounded


def test_a_zone_over_a_drone_s_goal_holds_it_clear_of_the_zone() -> None:
    """No way round a zone over the goal: the drone holds where it is, with the reason,
    instead of flying its old route on into the zone."""
    area = _area()
    _fly(area, 1.0, a=(0, 0), b=(0, 300))
    over_goal = [(wp(x, y)["lng"], wp(x, y)["lat"]) for x, y in
                 [(900, -100), (1100, -100), (1100, 100), (900, 100), (900, -100)]]  # fmt: skip
    area.add_zone("z-goal", over_goal)
    area.drain_events()
    # The first tick after the zone holds it, with one command each: a drone both
    # steered and held in one tick keeps the first command it gets, and flies on.
    for uid, pos in (("a", (5, 0)), ("b", (5, 300))):
        area.ingest(TelemetryBatch.single(uid, 2.0, _lla(*pos), (5.0, 0.0, 0.0)))
    first = area.tick(2.0, uids=["a", "b"])
    assert sorted(first.uids) == ["a", "b"]
    assert int(first.kind[first.uids.index("a")]) == CommandKind.HOLD
    assert int(first.kind[first.uids.index("b")]) == CommandKind.VELOCITY
    _fly(area, 3.0, a=(5, 0), b=(10, 300))
    assert area.status_of("a") == DroneStatus.NO_ROUTE
    events = [e for e in area.drain_events() if e["uid"] == "a"]
    assert [e["type"] for e in events] == ["no_route"], events
    area.ingest(TelemetryBatch.single("a", 4.0, _lla(5, 0), (0.0, 0.0, 0.0)))
    cmds = area.tick(4.0)
    i = cmds.uids.index("a")
    assert cmds.reason[i].startswith("no route: ") and "holding clear of the zone" in cmds.reason[i]
    assert area.status_of("b") == DroneStatus.ACTIVE  # its goal is clear: it flies on


def test_removed_zone_no_longer_shapes_new_routes() -> None:
    area = _area()
    area.add_zone("z1", RING)
    pts = np.array([_lla(0, -20), _lla(1000, -20)])
    assert area.register(Registration("c", pts, 1.0)).routed
    assert area.route_of("c").length_m > 1000.0
    area.remove_zone("z1")
    assert area.zones == {} and len(area.env.nfz.polygons) == 0
    assert area.register(Registration("d", pts, 1.0)).routed
    assert area.route_of("d").length_m == pytest.approx(1000.0, abs=1.0)


def test_temporary_zone_is_in_force_only_between_its_times() -> None:
    area = _area()
    _fly(area, 1.0, a=(0, 0), b=(0, 300))
    zone = area.add_zone("t1", RING, start_s=5.0, end_s=10.0)
    _fly(area, 2.0, a=(5, 0), b=(5, 300))
    assert area.zones_in_force() == () and len(area.env.nfz.polygons) == 0
    assert area.route_of("a").length_m == pytest.approx(1000.0, abs=1.0)
    _fly(area, 5.0, a=(20, 0), b=(20, 300))
    assert area.zones_in_force() == ("t1",)
    assert area.route_of("a").length_m > 980.0
    assert _clearance(area, "a", zone.polygon_m) >= area.env.settings.nfz_margin_m - 1e-6
    _fly(area, 10.0, a=(45, 0), b=(45, 300))
    assert area.zones == {} and len(area.env.nfz.polygons) == 0


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"polygon_m": BOX[:-1]}, "not closed"),
        ({"polygon_m": [(0, 0), (100, 100), (100, 0), (0, 100), (0, 0)]}, "self-intersecting"),
        ({"polygon_m": BOX, "lower_m": 100.0, "upper_m": 100.0}, "upper_m 100 must be above"),
        ({"polygon_m": BOX, "start_s": 9.0, "end_s": 3.0}, "end_s 3 must be after start_s 9"),
        ({"polygon_m": [(0, 0), (1, 1), (0, 0)]}, "at least 4 points"),
        ({"polygon_m": [(0, 0), (1, 0), (2, 0), (0, 0)]}, "no area"),
        ({"polygon_m": BOX, "lower_m": float("nan")}, "lower_m must be finite"),
        ({"polygon_lnglat": [(200.0, 0.0)] * 4}, "lng -180..180"),
        ({}, "exactly one of"),
    ],
)
def test_bad_zones_are_refused_by_name_and_change_nothing(kwargs, words) -> None:
    area = _area()
    area.add_zone("ok", polygon_m=[(0, 500), (50, 500), (50, 550), (0, 500)])
    env, planner, routes = area.env, area.planner, [area.route_of(u) for u in "ab"]
    with pytest.raises(ZoneError, match="zone 'bad'") as err:
        area.add_zone("bad", **kwargs)
    assert words in str(err.value)
    assert area.env is env and area.planner is planner
    assert list(area.zones) == ["ok"] and area.zones_in_force() == ("ok",)
    assert [area.route_of(u) for u in "ab"] == routes


def test_removing_an_unknown_zone_is_a_named_error() -> None:
    area = _area()
    with pytest.raises(ZoneError, match="zone 'nope': no such live zone"):
        area.remove_zone("nope")


def test_a_zone_above_the_drones_replans_no_one_and_a_changed_zone_does() -> None:
    area = _area()
    _fly(area, 1.0, a=(0, 0), b=(0, 300))
    before = area.route_of("a")
    area.add_zone("z1", RING, lower_m=200.0, upper_m=400.0)  # the drones fly at 60 m
    _fly(area, 2.0, a=(5, 0), b=(5, 300))
    assert area.route_of("a") is before
    area.add_zone("z1", RING, lower_m=0.0, upper_m=120.0)  # changed: now down to them
    assert list(area.zones) == ["z1"] and len(area.env.nfz.polygons) == 1
    _fly(area, 3.0, a=(10, 0), b=(10, 300))
    assert area.route_of("a") is not before and area.route_of("a").length_m > 1000.0


def test_live_zones_and_pending_replans_go_with_the_exported_state() -> None:
    area = _area()
    _fly(area, 1.0, a=(0, 0), b=(0, 300))
    zone = area.add_zone("z1", RING, lower_m=0.0, upper_m=150.0)
    area.add_zone("later", RING, start_s=50.0)
    state = area.export_state()
    backup = _area()
    backup.import_state(state)
    assert list(backup.zones) == ["z1", "later"] and backup.zones_in_force() == ("z1",)
    assert backup.zones["z1"].polygon_m.equals_exact(zone.polygon_m, 1e-3)
    assert backup.zones["z1"].band == (0.0, 150.0) and backup.zones["later"].start_s == 50.0
    assert len(backup.env.nfz.polygons) == 1
    _fly(backup, 2.0, a=(5, 0), b=(5, 300))  # a's replan was pending: it happens here
    assert backup.route_of("a").length_m > 1000.0
    mine = backup.zones["z1"].polygon_m  # the lng/lat round trip moves it by < 1 mm
    assert _clearance(backup, "a", mine) >= backup.env.settings.nfz_margin_m - 1e-6


def test_a_drone_registered_but_not_yet_flying_is_replanned_once_it_reports() -> None:
    area = _area()
    before = area.route_of("a")
    area.add_zone("z1", RING)
    assert area.route_of("a") is before  # no position yet: replanned on its first tick
    _fly(area, 1.0, a=(0, 0), b=(0, 300))
    assert area.route_of("a").length_m > 1000.0


def test_a_zone_in_lnglat_is_checked_without_an_area_and_gives_its_bounds() -> None:
    # A cluster's frontend checks a zone before any area's frame is at hand.
    w, s, e, n = check_lnglat_zone("z1", RING, lower_m=0.0, upper_m=150.0)
    ring = np.array(RING)
    assert (w, s, e, n) == (ring[:, 0].min(), ring[:, 1].min(), ring[:, 0].max(), ring[:, 1].max())
    bow_tie = [RING[0], RING[2], RING[1], RING[3], RING[0]]
    for kwargs, words in (
        ({"polygon_lnglat": bow_tie}, "self-intersecting"),
        ({"polygon_lnglat": RING[:-1]}, "not closed"),
        ({"polygon_lnglat": RING, "lower_m": 80.0, "upper_m": 50.0}, "upper_m 50 must be above"),
        ({"polygon_lnglat": [(0.0, 89.0), (1.0, 89.0), (1.0, 89.5), (0.0, 89.0)]}, "latitude"),
        ({"polygon_lnglat": "nope"}, "list of [lng, lat] points"),
    ):
        with pytest.raises(ZoneError, match="zone 'bad'") as err:
            check_lnglat_zone("bad", **kwargs)
        assert words in str(err.value)
        # The area says the same of it.
        with pytest.raises(ZoneError, match="zone 'bad'") as same:
            _area().add_zone("bad", **kwargs)
        assert words in str(same.value)


@pytest.mark.parametrize("planner", [None, "theta"])
def test_a_zone_added_grows_the_grid_and_a_removed_one_rebuilds_it(planner) -> None:
    """An add updates the grid round the zone (the same raster as one built with it); a
    change or a removal builds it anew: either way the area plans as if built so."""
    area = _area(planner)
    area.add_zone("z1", RING)
    assert area.env.grid.grown_rc is not None  # grown round z1, not rebuilt
    second = [(x, y + 400) for x, y in BOX]
    area.add_zone("z2", [(wp(x, y)["lng"], wp(x, y)["lat"]) for x, y in second])
    grown = area.env.grid
    assert grown.grown_rc is not None and len(grown.nfz_polygons) == 2
    rebuilt = area._base_env.with_zones(
        [z.polygon_m for z in area.zones.values()], [z.band for z in area.zones.values()]
    ).grid
    assert np.array_equal(grown.blocked, rebuilt.blocked)
    assert np.array_equal(grown.danger, rebuilt.danger)
    area.add_zone("z1", [(lng, lat) for lng, lat in RING[::-1]])  # z1 changed: built anew
    assert area.env.grid.grown_rc is None
    area.remove_zone("z2")
    assert area.env.grid.grown_rc is None and len(area.env.grid.nfz_polygons) == 1
