"""Live geofences through the cluster, over real Zenoh: ``aatc/svc/airspace`` at a frontend.

A cluster in one process (``cluster.harness.InProcessCluster``: a router, one frontend, two
area pairs, each node its own Zenoh session) on two neighbouring geohash cells of central
London, ``west`` and ``east``, with a 400 m halo.  One drone flies east in ``west``; the
operator adds a zone across its route 285 m short of the border, so the frontend passes it
to both members of both areas (``east`` steers its halo drones there), and the drone's next
route goes round it with the margin, as on the dev node.  A zone deep in ``east`` goes to
``east`` alone.  A backup that joins afterwards has the zone from the active's snapshot.  A
bad polygon, a band the wrong way round, a zone outside the region and a stale session are
refused by name and change nothing; removing works everywhere.  With one pair gone, the
other still takes a zone and the answer names the gone area.  (That a drone's credential
may not ask, and only a frontend may ask the members, is the ACL's:
``tests/integration/test_security.py`` checks both over mutual TLS.)
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
import shapely
from cluster.harness import TWO_CELLS, WEST, InProcessCluster
from zone_flight import ZoneFrame, fly_one_east

from aatc.client import connect
from aatc.client.core import ServiceError
from aatc.commands import main
from aatc.geo import LocalFrame
from aatc.geo.geohash import cell_bounds
from aatc.nodes.backend import AreaMember

_W, _S, _E, _N = cell_bounds(WEST)
#: About 1,185 m west of the border.
FRAME = LocalFrame.around(-0.105, 0.5 * (_S + _N))
MARGIN_M = 30.0  # the scenario's default nfzMarginM


ZF = ZoneFrame(FRAME)
_lla, _ring, _local = ZF.lla, ZF.ring, ZF.local


#: Across the drone's route; its east side 285 m from the border: in east's halo.
BOX_M = [(700, -100), (900, -100), (900, 100), (700, 100), (700, -100)]
BOX = _ring(*BOX_M)
BOW_TIE = _ring((700, -100), (900, 100), (900, -100), (700, 100), (700, -100))
#: Deep in east: more than the halo from the border.
FAR_EAST = _ring((2500, -100), (2700, -100), (2700, 100), (2500, 100), (2500, -100))
#: Beyond the region's west edge and its halo.
OUTSIDE = _ring((-4000, 0), (-3900, 0), (-3900, 100), (-4000, 0))


def _zones(cluster: InProcessCluster) -> dict[str, tuple[str, ...]]:
    """Every member's live zones, by member name."""
    return {
        name: tuple(m._area_core.zones) if m._area_core is not None else ()
        for name, m in cluster.members.items()
    }


def _wait(what: str, cond, timeout_s: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@pytest.fixture(scope="module")
def cluster() -> Iterator[InProcessCluster]:
    with InProcessCluster(frontends=1, doc=TWO_CELLS) as c:
        assert sorted(c.members) == ["east-a", "east-b", "west-a", "west-b"]
        yield c


def test_a_zone_reaches_both_members_of_every_area_it_touches_and_is_flown_around(
    cluster: InProcessCluster, capsys: pytest.CaptureFixture[str]
) -> None:
    with connect(cluster.endpoints) as client:
        sess, tick = fly_one_east(client, ZF, "cluster live zones")

        tick(1.0, 0.0)
        # Refused by name at the frontend, before any area sees it; nothing changes.
        with pytest.raises(ServiceError) as bad:
            client.add_zone("bad", BOW_TIE)
        assert bad.value.code == "bad_zone"
        assert "zone 'bad'" in bad.value.message and "self-intersecting" in bad.value.message
        with pytest.raises(ServiceError) as band:
            client.add_zone("bad", BOX, lower_m=80.0, upper_m=50.0)
        assert band.value.code == "bad_zone" and "upper_m 50 must be above" in band.value.message
        with pytest.raises(ServiceError) as outside:
            client.add_zone("bad", OUTSIDE)
        assert outside.value.code == "outside_region" and "zone 'bad'" in outside.value.message
        # Well formed, but for another session: every area refuses it, by name.
        with pytest.raises(ServiceError) as stale:
            client.add_zone("bad", BOX, session=sess + 1)
        assert stale.value.code == "session" and "east" in stale.value.message
        assert "west" in stale.value.message
        assert all(z == () for z in _zones(cluster).values())
        fe = next(iter(cluster.frontends.values()))
        assert "zones_added" not in fe.served

        # Across the route, in east's halo: both members of both areas take it.
        added = client.add_zone("z1", BOX, upper_m=500.0, session=sess)
        assert (added.op, added.zone_id, added.zones, added.in_force) == (
            "add", "z1", ("z1",), ("z1",),
        )  # fmt: skip
        assert added.areas == ("east", "west") and added.failed == ()
        assert all(z == ("z1",) for z in _zones(cluster).values()), _zones(cluster)
        events = tick(2.0, 5.0) + tick(3.0, 10.0)
        replans = [e for e in events if e["type"] == "replan" and e["uid"] == "a"]
        assert replans, events
        route = _local(replans[-1]["route"])
        zone = shapely.Polygon(BOX_M)
        assert shapely.LineString(route[:, :2]).distance(zone) >= MARGIN_M - 1.0
        assert replans[-1]["length_m"] > 1000.0
        # Both members of west fly the same detour.
        west = [cluster.members[n]._area_core for n in ("west-a", "west-b")]
        assert np.allclose(west[0].route_of("a").points_m, west[1].route_of("a").points_m)

        # Deep in east: east alone; the command line says which areas took it.
        ep = cluster.endpoints[0]
        polygon = ";".join(f"{lng:.7f},{lat:.7f}" for lng, lat in FAR_EAST[:-1])
        assert main(["airspace", "add", "--connect", ep, "--id", "z2", "--polygon", polygon]) == 0
        out = capsys.readouterr().out
        assert "zone 'z2' added or changed" in out and "in areas: east at" in out, out
        zones = _zones(cluster)
        assert zones["east-a"] == zones["east-b"] == ("z1", "z2")
        assert zones["west-a"] == zones["west-b"] == ("z1",)
        # Changed (moved deep into east): it leaves west, and back.
        moved = client.add_zone("z1", FAR_EAST)
        assert moved.areas == ("east",)
        assert _zones(cluster)["west-a"] == () and _zones(cluster)["west-b"] == ()
        client.add_zone("z1", BOX, upper_m=500.0)

        # A backup that joins now takes the zones with the active's snapshot.
        joined: AreaMember = cluster.start_member("west", "backup", name="west-c")
        _wait("the new backup's state", lambda: joined._area_core is not None)
        assert tuple(joined._area_core.zones) == ("z1",)
        assert joined._area_core.zones_in_force() == ("z1",)

        # Remove: from every area holding it, the new backup too; an unknown id by name.
        removed = client.remove_zone("z1")
        assert (removed.op, removed.zones, removed.in_force) == ("remove", ("z2",), ("z2",))
        assert removed.areas == ("east", "west")
        zones = _zones(cluster)
        assert zones["west-a"] == zones["west-b"] == zones["west-c"] == ()
        assert zones["east-a"] == zones["east-b"] == ("z2",)
        assert client.remove_zone("z2").areas == ("east",)
        with pytest.raises(ServiceError) as unknown:
            client.remove_zone("z1")
        assert unknown.value.code == "unknown_zone" and "'z1'" in unknown.value.message
        assert fe.served["zones_added"] == 4 and fe.served["zones_removed"] == 2
        # Routes planned afterwards are straight again.
        reg_b = client.drone("b").register([_lla(0, -20), _lla(1000, -20)], t=3.0)
        assert reg_b.accepted and reg_b.route_length_m == pytest.approx(1000.0, abs=1.0)

        # With east's pair gone, west still takes the zone, and the answer names east.
        for name in ("east-a", "east-b"):
            cluster.members.pop(name).close()
        polygon = ";".join(f"{lng:.7f},{lat:.7f}" for lng, lat in BOX[:-1])
        assert main(["airspace", "add", "--connect", ep, "--id", "z3", "--polygon", polygon]) == 1
        out, err = capsys.readouterr()
        assert "zone 'z3' added or changed in areas: west at" in out, out
        assert "area east did not take it: no live member of area east answered" in err, err
        assert _zones(cluster) == {"west-a": ("z3",), "west-b": ("z3",), "west-c": ("z3",)}
        assert client.remove_zone("z3").areas == ("west",)
