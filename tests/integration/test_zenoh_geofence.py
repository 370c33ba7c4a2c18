"""Live geofences over real Zenoh: the operator's ``aatc/svc/airspace`` on a dev node.

A dev node (router + service, lockstep) flies one drone east; the operator adds a zone
across its route through the client and the drone's next route (its ``replan`` event)
goes around it with the margin.  A bad polygon gets ``bad_zone`` (a malformed one
``invalid``) and changes nothing; removing works, and a route planned afterwards is
straight again.  ``aatc airspace add|remove --connect`` does the same from the command
line.
"""

from __future__ import annotations

import pytest
import shapely
from zone_flight import ZoneFrame, fly_one_east

from aatc.client import connect
from aatc.client.core import ServiceError
from aatc.commands import main
from aatc.geo import LocalFrame
from aatc.nodes.devnode import DevNode

FRAME = LocalFrame.around(-0.1276, 51.5072)
MARGIN_M = 30.0  # the scenario's default nfzMarginM


ZF = ZoneFrame(FRAME)
_lla, _ring, _local = ZF.lla, ZF.ring, ZF.local


BOX_M = [(400, -100), (600, -100), (600, 100), (400, 100), (400, -100)]
BOX = _ring(*BOX_M)
#: Its corners crossed over: a bow tie, no simple polygon.
BOW_TIE = _ring((400, -100), (600, 100), (600, -100), (400, 100), (400, -100))


def _scenario() -> dict:
    return ZF.scenario("live zones")


@pytest.fixture(scope="module")
def devnode():
    with DevNode.local() as node:
        yield node


def test_a_zone_added_over_zenoh_is_flown_around_and_removed(devnode: DevNode) -> None:
    with connect(devnode.endpoints) as client:
        sess, tick = fly_one_east(client, ZF, "live zones")

        tick(1.0, 0.0)
        # A bad polygon: the named error, and nothing changes.
        with pytest.raises(ServiceError) as bad:
            client.add_zone("bad", BOW_TIE)
        assert bad.value.code == "bad_zone"
        assert "zone 'bad'" in bad.value.message and "self-intersecting" in bad.value.message
        with pytest.raises(ServiceError) as open_ring:
            client.add_zone("bad", BOX[:-1])
        assert open_ring.value.code == "bad_zone" and "not closed" in open_ring.value.message
        with pytest.raises(ServiceError) as band:
            client.add_zone("bad", BOX, lower_m=80.0, upper_m=50.0)
        assert band.value.code == "bad_zone" and "upper_m" in band.value.message
        with pytest.raises(ServiceError) as form:
            client.add_zone("bad", [(*BOX[0][:1], 95.0), *BOX[1:]])
        assert form.value.code == "invalid" and "airspace.poly[0][1]" in form.value.message
        with pytest.raises(ServiceError) as stale:
            client.add_zone("bad", BOX, session=sess + 1)
        assert stale.value.code == "session"
        assert "zones_added" not in client.status().served

        # A zone across the route: the next route goes around it, the margin kept.
        added = client.add_zone("z1", BOX, upper_m=500.0, session=sess)
        assert (added.op, added.zone_id, added.zones, added.in_force) == (
            "add", "z1", ("z1",), ("z1",),
        )  # fmt: skip
        events = tick(2.0, 5.0) + tick(3.0, 10.0)
        replans = [e for e in events if e["type"] == "replan" and e["uid"] == "a"]
        assert replans, events
        route = _local(replans[-1]["route"])
        zone = shapely.Polygon(BOX_M)
        assert shapely.LineString(route[:, :2]).distance(zone) >= MARGIN_M - 1.0
        assert replans[-1]["length_m"] > 1000.0
        assert client.status().served["zones_added"] == 1

        # Remove: an unknown id is refused by name; z1 goes, and new routes are straight.
        with pytest.raises(ServiceError) as unknown:
            client.remove_zone("nope")
        assert unknown.value.code == "unknown_zone" and "'nope'" in unknown.value.message
        removed = client.remove_zone("z1")
        assert (removed.op, removed.zones, removed.in_force) == ("remove", (), ())
        reg_b = client.drone("b").register([_lla(0, -20), _lla(1000, -20)], t=3.0)
        assert reg_b.accepted and reg_b.route_length_m == pytest.approx(1000.0, abs=1.0)


def test_aatc_airspace_add_and_remove_on_the_command_line(
    devnode: DevNode, capsys: pytest.CaptureFixture[str]
) -> None:
    ep = devnode.endpoints[0]
    with connect(devnode.endpoints) as client:
        client.load_environment(_scenario())
    polygon = ";".join(f"{lng:.7f},{lat:.7f}" for lng, lat in BOX[:-1])  # closed for you
    assert main(["airspace", "add", "--connect", ep, "--id", "z2", "--polygon", polygon,
                 "--start-s", "5", "--end-s", "50"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "zone 'z2' added or changed" in out and "live zones: z2 (in force: none)" in out
    bow = ";".join(f"{lng:.7f},{lat:.7f}" for lng, lat in BOW_TIE)
    assert main(["airspace", "add", "--connect", ep, "--id", "z3", "--polygon", bow]) == 2
    err = capsys.readouterr().err
    assert "the service refused it: zone 'z3'" in err and "self-intersecting" in err
    assert main(["airspace", "remove", "--connect", ep, "--id", "z2"]) == 0
    assert "zone 'z2' removed" in capsys.readouterr().out
    assert main(["airspace", "remove", "--connect", ep, "--id", "z2"]) == 2
    assert "no such live zone" in capsys.readouterr().err
