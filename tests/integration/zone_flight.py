"""A drone flown east by lockstep ticks while an operator adds live zones over Zenoh.

Shared by the dev node's and the cluster's live-geofence tests: the local frame the
zones are drawn in (``ZoneFrame``) and the one-drone flight (``fly_one_east``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from aatc.client.core import Client
from aatc.geo import LocalFrame


@dataclass(frozen=True)
class ZoneFrame:
    """Local metres (x east, y north) round a point, and the drawings the tests need."""

    frame: LocalFrame

    def lla(self, x: float, y: float, alt: float = 60.0) -> tuple[float, float, float]:
        lng, lat, a = self.frame.to_lnglatalt(np.array([x, y, alt]))
        return (float(lng), float(lat), float(a))

    def ring(self, *xy: tuple[float, float]) -> list[tuple[float, float]]:
        return [self.lla(x, y)[:2] for x, y in xy]

    def local(self, route: list[list[float]]) -> np.ndarray:
        lla = np.asarray(route, float)
        return self.frame.to_local(lla[:, 0], lla[:, 1], lla[:, 2])

    def scenario(self, name: str) -> dict:
        """Drone ``a`` from (0, 0) to (1000, 0)."""
        wps = [{"lng": p[0], "lat": p[1], "alt": p[2]} for p in (self.lla(0, 0), self.lla(1000, 0))]
        return {
            "name": name,
            "timeLimit": 600,
            "drones": [{"uid": "a", "startTime": 1, "waypoints": wps}],
        }


def fly_one_east(
    client: Client, zf: ZoneFrame, name: str
) -> tuple[int, Callable[[float, float], list[dict]]]:
    """Load ``zf.scenario(name)``, register drone ``a`` on its straight 1 km route; the
    session and ``tick(t, x)``: one lockstep tick with the drone at ``x``, its events
    (the drone's command checked to arrive)."""
    sess = client.load_environment(zf.scenario(name)).session
    drone = client.drone("a")
    reg = drone.register([zf.lla(0, 0), zf.lla(1000, 0)], t=0.0)
    assert reg.accepted and reg.status == "ok", reg.message
    assert reg.route_length_m == pytest.approx(1000.0, abs=1.0)

    def tick(t: float, x: float) -> list[dict]:
        seq = drone.send_telemetry(zf.lla(x, 0), (5.0, 0.0, 0.0), t)
        client.lockstep_ingest(sess, t, [("a", seq)])
        rep = client.lockstep_tick(sess, t)
        assert drone.wait_command(t, 5.0) is not None
        return rep.events

    return sess, tick
