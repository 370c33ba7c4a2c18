"""Cluster mode's pure parts: geohash cells, the assignment table, halo and
hand-over in the ``Area`` core, state snapshots, and the internal messages."""

from __future__ import annotations

import numpy as np
import pygeohash
import pytest
from builders import drone, scenario, wp

from aatc.config import ConfigError
from aatc.geo.areas import NO_AREA, AssignmentError, AssignmentTable
from aatc.geo.geohash import cell_bounds, encode
from aatc.nodes.cluster import ClusterConfig
from aatc.service.area import Area, DroneStatus
from aatc.service.environment import Environment
from aatc.service.types import CommandKind, Registration, TelemetryBatch
from aatc.wire.cluster import AreaRows, CommandBatchMsg, HandoverMsg, SnapshotReply
from aatc.wire.messages import EnvRequest, WireError

# --- geohash ------------------------------------------------------------------------


def test_vectorised_geohash_matches_the_reference_library() -> None:
    rng = np.random.default_rng(3)
    lng, lat = rng.uniform(-180, 180, 500), rng.uniform(-85, 85, 500)
    for precision in (1, 5, 9):
        ours = encode(lng, lat, precision)
        ref = [pygeohash.encode(la, lo, precision) for lo, la in zip(lng, lat, strict=True)]
        assert ours.tolist() == ref


def test_cell_bounds_contain_the_points_of_the_cell() -> None:
    w, s, e, n = cell_bounds("gcpvj")
    inside = encode(np.array([(w + e) / 2, w + 1e-9, e - 1e-9]), np.array([(s + n) / 2] * 3), 5)
    assert set(inside.tolist()) == {"gcpvj"}


# --- the assignment table ------------------------------------------------------------

BBOX = [-0.25, 51.45, 0.0, 51.56]
FOUR = {
    "a1": ["gcpud", "gcpus", "gcpuw", "gcpv4", "gcpvh", "gcpvn"],
    "a2": ["gcpue", "gcput", "gcpux", "gcpv5", "gcpvj", "gcpvp"],
    "a3": ["gcpuf", "gcpuu", "gcpuy", "gcpv6", "gcpvk", "gcpvq"],
    "a4": ["gcpug", "gcpuv", "gcpuz", "gcpv7", "gcpvm", "gcpvr"],
}


def _table(areas=FOUR, halo_m: float = 400.0) -> AssignmentTable:
    return AssignmentTable.build(5, BBOX, areas, halo_m)


def test_every_cell_of_the_region_is_owned_once() -> None:
    t = _table()
    assert len(t.cells) == 24 and t.areas == ("a1", "a2", "a3", "a4")
    # A shorter prefix covers every cell under it.
    coarse = AssignmentTable.build(4, [-0.3, 51.45, -0.05, 51.55], {"x": ["gcpu", "gcpv"]}, 100)
    assert set(coarse.cells.values()) == {"x"}


def test_unassigned_and_twice_assigned_cells_are_named() -> None:
    missing = {**FOUR, "a4": FOUR["a4"][:-1]}
    with pytest.raises(
        AssignmentError, match=r"1 cell\(s\) of the bbox are assigned to no area: gcpvr"
    ):
        _table(missing)
    twice = {**FOUR, "a5": ["gcpvj"]}
    with pytest.raises(AssignmentError, match="cell gcpvj is assigned twice: to 'a2' and to 'a5'"):
        _table(twice)
    outside = {**FOUR, "a5": ["u10h"]}
    with pytest.raises(AssignmentError, match=r"areas.a5\[0\] = 'u10h' lies outside the bbox"):
        _table(outside)
    with pytest.raises(AssignmentError, match="not a geohash"):
        _table({**FOUR, "a5": ["gcpv!"]})


def test_owners_and_halo_areas() -> None:
    t = _table()
    w, s, e, n = cell_bounds("gcpvj")  # a2
    mid_lat = (s + n) / 2
    lng = np.array([(w + e) / 2, e - 0.001, 5.0])  # centre; 70 m inside the east border; far off
    lat = np.array([mid_lat, mid_lat, 51.5])
    assert t.owners(lng, lat).tolist() == ["a2", "a2", NO_AREA]
    halo = t.halo_areas(lng, lat)
    east = str(t.owners(np.array([e + 0.001]), np.array([mid_lat]))[0])
    assert halo[0] == set() and halo[1] == {east} and east != "a2"
    assert t.halo_fits_cells()


def test_owners_by_grid_are_the_owners_of_each_points_geohash_cell() -> None:
    t = _table()
    rng = np.random.default_rng(5)
    w, s, e, n = BBOX
    # Random points over the region and beyond it, and every cell's corners and edges.
    lng = list(rng.uniform(w - 0.1, e + 0.1, 3000))
    lat = list(rng.uniform(s - 0.1, n + 0.1, 3000))
    for cell in t.cells:
        cw, cs, ce, cn = cell_bounds(cell)
        lng += [cw, ce, cw, ce, np.nextafter(ce, -1.0)]
        lat += [cs, cn, cn, cs, np.nextafter(cn, -1.0)]
    lng_a, lat_a = np.array(lng), np.array(lat)
    want = [t.cells.get(c, NO_AREA) for c in encode(lng_a, lat_a, t.precision).tolist()]
    assert t.owners(lng_a, lat_a).tolist() == want


def test_a_zone_goes_to_the_areas_of_the_cells_within_the_halo_of_its_bounds() -> None:
    t = _table(halo_m=400.0)
    w, s, e, n = cell_bounds("gcpvj")  # a2, in the middle of the region
    cx, cy = (w + e) / 2, (s + n) / 2
    d = 0.002  # about 140 m of longitude, 220 m of latitude
    mid = (cx - d, cy - d, cx + d, cy + d)
    assert t.areas_near(mid, 400.0) == ("a2",)
    # 70 m inside the east border: the east neighbour steers halo drones there too.
    east = str(t.owners(np.array([e + 0.001]), np.array([cy]))[0])
    near_east = (e - 0.002, cy - d, e - 0.001, cy + d)
    assert t.areas_near(near_east, 400.0) == tuple(sorted({"a2", east}))
    assert t.areas_near(near_east, 0.0) == ("a2",)
    # Over the cell's north-east corner: the four cells round it, one of each area.
    corner = (e - 0.0005, n - 0.0005, e + 0.0005, n + 0.0005)
    assert t.areas_near(corner, 0.0) == ("a1", "a2", "a3", "a4")
    # Outside the region: within the halo of its west border, or beyond it.
    rw = t.bbox[0]
    west_cell = str(t.owners(np.array([rw + 1e-4]), np.array([cy]))[0])
    assert t.areas_near((rw - 0.004, cy, rw - 0.003, cy + d), 400.0) == (west_cell,)
    assert t.areas_near((rw - 0.02, cy, rw - 0.01, cy + d), 400.0) == ()
    # A zone over the whole region and more: every area.
    assert t.areas_near((-1.0, 51.0, 1.0, 52.0), 400.0) == t.areas
    with pytest.raises(ValueError, match="bad bounds"):
        t.areas_near((cx + d, cy, cx - d, cy), 400.0)


def test_cluster_config_errors_name_the_problem(tmp_path) -> None:
    base = {"routers": ["tcp/127.0.0.1:7447"], "precision": 5, "bbox": BBOX, "areas": FOUR}
    cfg = ClusterConfig.from_dict(base)
    assert cfg.lease_ms == 500 and cfg.table.halo_m == 400
    with pytest.raises(ConfigError, match="unknown key"):
        ClusterConfig.from_dict({**base, "aerias": {}})
    with pytest.raises(ConfigError, match="missing routers"):
        ClusterConfig.from_dict({k: v for k, v in base.items() if k != "routers"})
    bad = tmp_path / "c.json5"
    bad.write_text("{routers: [")
    with pytest.raises(ConfigError, match="invalid json5"):
        ClusterConfig.load(bad)


def test_the_shipped_local_config_loads() -> None:
    cfg = ClusterConfig.load("deploy/cluster.local.json5")
    assert len(cfg.routers) == 2 and len(cfg.frontends) == 2 and len(cfg.table.areas) >= 4
    # Neighbouring cells never share an area: drones cross borders.
    cells = list(cfg.table.cells)
    for c in cells[:40]:
        _, s, e, n = cell_bounds(c)
        east = str(encode(np.array([e + 1e-6]), np.array([(s + n) / 2]), 5)[0])
        if east in cfg.table.cells:
            assert cfg.table.cells[east] != cfg.table.cells[c]


# --- halo and hand-over in the Area core ------------------------------------------------


def _env():
    sc = scenario([drone("d", (0, 0), (3000, 0)), drone("e", (0, 50), (3000, 50))])
    return Environment.from_scenario(sc)


def _lla(x: float, y: float) -> tuple[float, float, float]:
    p = wp(x, y)
    return (p["lng"], p["lat"], p["alt"])


def _batch(uids, xs, t: float, vel=(5.0, 0.0, 0.0)) -> TelemetryBatch:
    return TelemetryBatch(
        tuple(uids),
        np.full(len(uids), t),
        np.array([_lla(x, y) for x, y in xs]),
        np.array([vel] * len(uids)),
    )


def test_halo_drones_are_obstacles_never_commanded() -> None:
    env = _env()
    a = Area(env)
    a.register(Registration("d", np.array([_lla(0, 0), _lla(3000, 0)]), 1.0))
    a.ingest(_batch(["d", "x"], [(0, 0), (20, 0)], 1.0), owned=np.array([True, False]))
    assert a.status_of("x") == DroneStatus.HALO
    cmds = a.tick(1.0)
    assert cmds.uids == ("d",)
    # The halo drone 20 m ahead makes d slow down or turn: it is an obstacle.
    alone = Area(env)
    alone.register(Registration("d", np.array([_lla(0, 0), _lla(3000, 0)]), 1.0))
    alone.ingest(_batch(["d"], [(0, 0)], 1.0))
    assert not np.allclose(cmds.vel_enu_mps[0], alone.tick(1.0).vel_enu_mps[0])


def test_a_drone_crossing_a_border_is_commanded_every_tick_by_exactly_one_area() -> None:
    env = _env()
    west, east = Area(env), Area(env)
    border_x = 500.0
    west.register(Registration("d", np.array([_lla(0, 0), _lla(3000, 0)]), 1.0))
    commanded_by: list[set[str]] = []
    x = 300.0
    for t in range(1, 80):
        owner_west = x < border_x
        in_east_halo = x > border_x - 400
        in_west_halo = x < border_x + 400
        rows = _batch(["d"], [(x, 0)], float(t))
        by = set()
        for name, area, owned, seen in (
            ("west", west, owner_west, owner_west or in_west_halo),
            ("east", east, not owner_west, (not owner_west) or in_east_halo),
        ):
            if seen:
                area.ingest(rows, owned=np.array([owned]))
                if area.tick(float(t)).uids == ("d",):
                    by.add(name)
        commanded_by.append(by)
        # The owner sends its record to the neighbour whose halo the drone is in.
        if owner_west and in_east_halo:
            east.import_record(west.handover_record("d"))
        if not owner_west and in_west_halo:
            west.import_record(east.handover_record("d"))
        x += 5.0
    assert all(len(by) == 1 for by in commanded_by)
    assert commanded_by[0] == {"west"} and commanded_by[-1] == {"east"}
    assert east.status_of("d") == DroneStatus.ACTIVE and west.status_of("d") == DroneStatus.HALO
    assert east.record_version("d")[1] == west.record_version("d")[1]


def test_a_forgotten_halo_drone_coming_back_is_taken_over_with_its_record() -> None:
    env = _env()
    west, east = Area(env), Area(env)
    west.register(Registration("d", np.array([_lla(0, 0), _lla(3000, 0)]), 1.0))
    west.ingest(_batch(["d"], [(100, 0)], 1.0), owned=np.array([True]))
    east.ingest(_batch(["d"], [(100, 0)], 1.0), owned=np.array([False]))
    east.import_record(west.handover_record("d"))
    east.tick(200.0)  # out of sight for longer than lost_after_s: forgotten
    assert east.status_of("d") == DroneStatus.LOST
    # Back in the halo: an obstacle again at once, before any new record arrives...
    east.ingest(_batch(["d"], [(150, 0)], 201.0), owned=np.array([False]))
    assert east.status_of("d") == DroneStatus.HALO
    east.tick(201.0)
    assert east.status_of("d") == DroneStatus.HALO
    # ...and, with the record, taken over when it crosses.
    west.ingest(_batch(["d"], [(150, 0)], 201.0), owned=np.array([True]))
    west.tick(201.0)
    east.import_record(west.handover_record("d"))
    east.ingest(_batch(["d"], [(155, 0)], 202.0), owned=np.array([True]))
    cmds = east.tick(202.0)
    assert cmds.uids == ("d",) and cmds.kind.tolist() == [CommandKind.VELOCITY]


def test_an_owned_drone_without_a_record_holds_with_the_reason() -> None:
    a = Area(_env())
    a.ingest(_batch(["d"], [(0, 0)], 1.0), owned=np.array([False]))
    a.ingest(_batch(["d"], [(5, 0)], 2.0), owned=np.array([True]))
    cmds = a.tick(2.0)
    assert cmds.kind.tolist() == [CommandKind.HOLD] and "hand-over pending" in cmds.reason[0]


def test_snapshot_round_trip_gives_the_same_commands() -> None:
    env = _env()
    a = Area(env)
    a.register(Registration("d", np.array([_lla(0, 0), _lla(3000, 0)]), 1.0))
    a.register(Registration("e", np.array([_lla(0, 50), _lla(3000, 50)]), 1.0))
    for t in range(1, 6):
        a.ingest(_batch(["d", "e"], [(5 * t, 0), (5 * t, 50)], float(t)))
        a.tick(float(t))
    msg = SnapshotReply("a1", "n", 3, 7, EnvRequest({"x": 1}), a.export_state(), 5.0)
    snap = SnapshotReply.decode(msg.encode())
    b = Area(env)
    b.import_state(snap.state)
    for area in (a, b):
        area.ingest(_batch(["d", "e"], [(30, 0), (30, 50)], 6.0))
    ca, cb = a.tick(6.0), b.tick(6.0)
    assert ca.uids == cb.uids and np.allclose(ca.vel_enu_mps, cb.vel_enu_mps)
    assert b.route_of("d").length_m == pytest.approx(a.route_of("d").length_m)


# --- internal messages ------------------------------------------------------------------


def test_cluster_messages_round_trip_and_name_bad_fields() -> None:
    rows = AreaRows(
        5, 3.0, ("d", "e"), np.array([4, 5]), np.array([3.0, 3.0]),
        np.array([_lla(0, 0), _lla(5, 0)]), np.zeros((2, 3)), np.array([True, False]),
        (("a2",), ()),
    )  # fmt: skip
    back = AreaRows.decode(rows.encode())
    assert back.uids == ("d", "e") and back.owned.tolist() == [True, False]
    assert back.halo == (("a2",), ())
    cmd = CommandBatchMsg(
        "a1", "a1-a", 2, 5, 3.0, ("d",), np.array([4]), np.array([0]), np.ones((1, 3)),
        np.full((1, 3), np.nan), np.array([1]), ("",),
    )  # fmt: skip
    assert CommandBatchMsg.decode(cmd.encode()).term == 2
    import msgpack

    bad = msgpack.unpackb(rows.encode())
    bad["pos"][1][1] = float("nan")
    with pytest.raises(WireError, match=r"area_rows.pos\[1\]\[1\]"):
        AreaRows.decode(msgpack.packb(bad))
    bad = msgpack.unpackb(HandoverMsg("a1", 5, ({"uid": "d"},)).encode())
    with pytest.raises(WireError, match=r"handover.rec\[0\]: missing field"):
        HandoverMsg.decode(msgpack.packb(bad))


def test_a_hand_over_record_keeps_the_drone_class() -> None:
    from aatc.reactive.constants import APFConstants, ConstantsBook

    book = ConstantsBook(APFConstants(), {"heavy": APFConstants(repulsion=500.0)})
    env = _env()
    west, east = Area(env, constants=book), Area(env, constants=book)
    west.register(Registration("d", np.array([_lla(0, 0), _lla(3000, 0)]), 1.0, "heavy"))
    rec = west.handover_record("d")
    assert rec["cls"] == "heavy"
    HandoverMsg.decode(HandoverMsg("a1", 5, (rec,)).encode())  # valid on the wire
    east.import_record(rec)
    assert east.handover_record("d")["cls"] == "heavy"
