"""The live ADS-B feed end to end: an SBS server replays a real flight at 10x, ``AdsbFeed``
publishes it over Zenoh, the service (dev node, real-time clock) avoids it as a manned
obstacle, and drones flying under its path keep their separation.

A 10x replay is the same flight flown ten times faster: its times are compressed onto
the wall clock and its speeds multiplied by ten, so every message is consistent (position,
time and velocity), as a live receiver's are.  Loopback only, bounded in time (~35 s).
"""

from __future__ import annotations

import gzip
import json
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from aatc.client import connect
from aatc.client.fleet import Fleet
from aatc.constants import SEPARATION_M
from aatc.geo.frame import LocalFrame
from aatc.loadgen.sim import DroneSim
from aatc.nodes.adsb_feed import AdsbFeed
from aatc.nodes.devnode import DevNode
from aatc.reactive.constants import APFConstants
from aatc.scenario.formats.sbs import Report, format_sbs

ROOT = Path(__file__).resolve().parents[2]
TRACK = ROOT.parent / "shared" / "data" / "london_heathrow_adsb.json.gz"
SPEEDUP = 10.0
#: The flight's lowest pass over the London box (156 ft at 13:06:20 UTC, 2018-01-12),
#: from 150 s before it to 60 s after: 21 s of wall time at 10x.
T_LOW = 1_515_803_180.0
WINDOW = (T_LOW - 150.0, T_LOW + 60.0)
FT_M = 0.3048


def _window() -> list[dict]:
    if not TRACK.exists():
        pytest.skip(f"real data not found at {TRACK} (../shared/data relative to the repository)")
    recs = json.loads(gzip.decompress(TRACK.read_bytes()))
    out = [r for r in recs if WINDOW[0] <= r["timestamp"] / 1000 <= WINDOW[1]]
    assert len(out) > 30
    return out


class ReplayServer(threading.Thread):
    """An SBS-1 server on 127.0.0.1: sends each record at its (compressed) time."""

    def __init__(self, recs: list[dict]) -> None:
        super().__init__(daemon=True)
        self.recs = recs
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.start_wall = 0.0
        self.sent = 0
        self.stop = threading.Event()

    def wall(self, t_orig: float) -> float:
        return self.start_wall + (t_orig - WINDOW[0]) / SPEEDUP

    def run(self) -> None:
        self.sock.settimeout(10.0)
        conn, _ = self.sock.accept()
        with conn:
            self.start_wall = time.time() + 0.5
            for r in self.recs:
                t = self.wall(r["timestamp"] / 1000)
                while (d := t - time.time()) > 0 and not self.stop.is_set():
                    time.sleep(min(d, 0.05))
                if self.stop.is_set():
                    return
                rep = Report(t, r["icao24"], r["callsign"], r["longitude"], r["latitude"],
                             r["altitude"], r["groundspeed"] * SPEEDUP, r["track"],
                             r["vertical_rate"] * SPEEDUP)  # fmt: skip
                conn.sendall("".join(line + "\r\n" for line in format_sbs(rep)).encode())
                self.sent += 1
            self.stop.wait(30.0)  # keep the connection until the test is done


def _truth(recs: list[dict], frame: LocalFrame, server: ReplayServer):
    """The aircraft's true position (local metres) at a wall time, linear between reports."""
    t = np.array([server.wall(r["timestamp"] / 1000) for r in recs])
    xyz = frame.to_local(
        np.array([r["longitude"] for r in recs]), np.array([r["latitude"] for r in recs]),
        np.array([r["altitude"] for r in recs]) * FT_M,
    )  # fmt: skip

    def at(w: float) -> np.ndarray | None:
        if not t[0] <= w <= t[-1]:
            return None
        return np.array([np.interp(w, t, xyz[:, k]) for k in range(3)])

    return at


def test_drones_under_a_live_replayed_flight_keep_their_separation() -> None:
    recs = _window()
    low = min(recs, key=lambda r: r["altitude"])
    frame = LocalFrame.around(low["longitude"], low["latitude"])
    # Six drones at 30 m cross under the ground track, where the aircraft is lowest and on
    # its way down: each from 40 m on one side of the track to 200 m on the other.
    heading = np.radians(low["track"])
    along = np.array([np.sin(heading), np.cos(heading)])
    side = np.array([along[1], -along[0]])
    lows = sorted(recs, key=lambda r: r["altitude"])[:6]
    starts, goals = [], []
    for r in lows:
        c = frame.xy(r["longitude"], r["latitude"])
        starts.append([*(c - 40 * side), 30.0])
        goals.append([*(c + 200 * side), 30.0])
    starts_m, goals_m = np.array(starts), np.array(goals)
    uids = [f"feedtest-{k}" for k in range(len(starts))]

    def lla(xyz: np.ndarray) -> list[dict]:
        return [{"lng": float(a), "lat": float(b), "alt": float(c)}
                for a, b, c in frame.to_lnglatalt(xyz)]  # fmt: skip

    doc = {
        "name": "under the live flight",
        "timeLimit": 600,
        "drones": [{"uid": u, "startTime": 0, "waypoints": lla(np.array([s, g]))}
                   for u, s, g in zip(uids, starts_m, goals_m, strict=True)],
    }  # fmt: skip
    server = ReplayServer(recs)
    server.start()
    with DevNode.local() as node, connect(node.endpoints) as client:
        client.load_environment(doc, clock="realtime")
        env_t0 = time.monotonic()  # the service's real-time clock starts at the load
        # The service's frame is its own (around the drones): compare in lng/lat -> ours.
        fleet = Fleet(client, "feedtest-", uids)
        replies = fleet.register(
            np.arange(len(uids)),
            [frame.to_lnglatalt(np.array([s, g])) for s, g in zip(starts_m, goals_m, strict=True)],
        )
        assert all(not isinstance(r, Exception) for r in replies), replies
        feed = AdsbFeed(client.session, sbs=("127.0.0.1", server.port))
        sim = DroneSim(starts_m)
        sim.airborne[:] = True
        try:
            min_d = np.inf
            min_d_live = np.inf
            stray = 0.0
            pred_err: list[float] = []
            deadline = time.monotonic() + 40.0
            while server.start_wall == 0.0 and time.monotonic() < deadline:
                time.sleep(0.05)
            truth = _truth(recs, frame, server)  # now that the replay's clock is set
            end_wall = server.wall(WINDOW[1]) + 1.0
            last, next_tel = time.time(), 0.0
            while time.time() < end_wall and time.monotonic() < deadline:
                now = time.time()
                sim.step(now - last, now)
                last = now
                if now >= next_tel:  # telemetry once a second, as a drone reports
                    next_tel = now + 1.0
                    fleet.send_telemetry(np.arange(len(uids)), frame.to_lnglatalt(sim.pos_m),
                                         sim.vel_mps, time.monotonic() - env_t0)  # fmt: skip
                got = fleet.drain()
                sim.take_commands(got.index, got.kind, got.vel_enu_mps, now)
                p = truth(now)
                if p is not None:
                    d = np.linalg.norm(sim.pos_m - p, axis=1)
                    min_d = min(min_d, float(d.min()))
                    area = node.service._area  # the worker's; read-only glance for the test
                    live = area.live_manned.positions(now) if area and area.live_manned else {}
                    if live:
                        (q,) = live.values()
                        q_lla = area.env.frame.to_lnglatalt(q)
                        q_ours = frame.to_local(q_lla[0], q_lla[1], q_lla[2])
                        pred_err.append(float(np.linalg.norm(q_ours - p)))
                        min_d_live = min(min_d_live, float(d.min()))
                # How far the drones stray from their straight lines (start -> goal).
                off = (sim.pos_m[:, :2] - starts_m[:, :2]) @ along
                stray = max(
                    stray, float(np.abs(off).max()), float(np.abs(sim.pos_m[:, 2] - 30).max())
                )
                time.sleep(0.02)
        finally:
            feed.close()
            server.stop.set()
        st = node.service.served
        speed = max(r["groundspeed"] for r in recs) * SPEEDUP * 1852 / 3600
        print(f"stray {stray:.1f} m; closest approach {min_d:.1f} m; median prediction error "
              f"{np.median(pred_err) if pred_err else -1:.0f} m at {speed:.0f} m/s")  # fmt: skip
        assert server.sent == len(recs)
        assert feed.published >= len(recs) - 2 and feed.bad_lines == 0
        assert st["live_manned"] >= len(recs) - 2
        # The service's extrapolated aircraft stays within half a second of flight of the
        # truth (it is a few metres: reports are 0.5 s apart and the pass is straight).
        assert pred_err and float(np.median(pred_err)) < 0.5 * speed
        # No loss of separation (SEPARATION_M, 3-D) between any drone and the aircraft; more:
        # the service steered them off their straight lines and kept them beyond the APF's
        # manned safe distance.  (Without the feed they fly straight, stray 0 m, and come
        # within about 24 m: the aircraft's lowest point is 17.5 m above them.)
        assert min_d > SEPARATION_M, min_d
        assert stray > 5.0, stray
        assert min_d > APFConstants().manned_safe_distance_m, min_d
