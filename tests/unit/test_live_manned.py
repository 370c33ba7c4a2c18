"""Live manned traffic: the wire message, extrapolation, staleness, and the area's use of it."""

from __future__ import annotations

import math

import pytest
from builders import FRAME, drone, scenario

from aatc.nodes.adsb_feed import live_report
from aatc.scenario.formats.sbs import Report
from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.live_manned import STALE_AFTER_S, LiveManned
from aatc.wire.live_manned import LiveReport, decode_live, encode_live
from aatc.wire.messages import WireError

T = 1_700_000_000.0


def _at(x: float, y: float, alt: float, t: float, vel=None, icao: str = "abc") -> LiveReport:
    lng, lat, _ = FRAME.to_lnglatalt([x, y, alt])
    return LiveReport(icao, "CALL", t, float(lng), float(lat), alt, vel)


def test_the_wire_round_trips_and_refuses_bad_rows() -> None:
    reps = [_at(0, 0, 300, T, (50.0, 0.0, -2.0)), _at(100, 0, 300, T + 1)]
    src, back = decode_live(encode_live("feed-1", reps))
    assert src == "feed-1" and back == reps
    bad = encode_live("f", [LiveReport("abc", "", T, 200.0, 51.0, 300.0, None)])
    with pytest.raises(WireError, match=r"ac\[0\]\.lng"):
        decode_live(bad)
    with pytest.raises(WireError, match="malformed"):
        decode_live(b"\xc1")


def test_extrapolation_finite_difference_and_staleness() -> None:
    live = LiveManned(FRAME)
    live.update([_at(0, 0, 300, T, (10.0, 0.0, 0.0))])  # first report: its own velocity
    p = live.positions(T + 2)["abc"]
    assert p == pytest.approx([20, 0, 300], abs=0.5)
    # Positions disagreeing with the reported track: the positions win.
    live.update([_at(0, 100, 300, T + 2, (10.0, 0.0, 0.0))])
    p = live.positions(T + 3)["abc"]
    assert p == pytest.approx([0, 150, 300], abs=0.5)
    live.update([_at(0, 0, 300, T + 1)])  # older than the last: ignored
    assert live.old == 1
    pred = live.prediction(T + 3, 10.0)
    assert pred.track_m.shape == (1, 6, 3) and pred.vel_mps[0] == pytest.approx([0, 50, 0], abs=0.1)
    assert live.positions(T + 2 + STALE_AFTER_S - 0.1)
    assert live.positions(T + 2 + STALE_AFTER_S + 0.1) == {} and not live.aircraft
    # A report from well in the future (a feed with a wrong clock) is no obstacle.
    live.update([_at(0, 0, 300, T + 100)])
    assert live.positions(T + 100 - STALE_AFTER_S - 1) == {}


def test_the_area_avoids_live_aircraft_beside_the_scenario_ones() -> None:
    sc = scenario([drone("d1", (0, 0), (500, 0))])
    area = Area(Environment.from_scenario(sc))
    assert len(area._manned_prediction(0.0, 40.0).track_m) == 0
    area.live_manned = LiveManned(area.env.frame)
    area.live_epoch_s = T
    area.live_manned.update([_at(-400, 0, 60, T, (20.0, 0.0, 0.0))])
    pred = area._manned_prediction(5.0, 40.0)
    assert len(pred.track_m) == 1
    lng, lat, _ = area.env.frame.to_lnglatalt(pred.track_m[0, 0])
    assert FRAME.xy(lng, lat) == pytest.approx([-300, 0], abs=1.0)
    assert len(area._manned_prediction(5.0 + STALE_AFTER_S + 1, 40.0).track_m) == 0


def test_a_decoded_position_becomes_a_report_in_metres() -> None:
    r = live_report(Report(T, "abc", "C", -0.1, 51.5, 1000.0, 100.0, 90.0, 600.0))
    assert r.alt_m == pytest.approx(304.8)
    assert r.vel_enu == pytest.approx((100 * 1852 / 3600, 0.0, 3.048), abs=1e-6)
    assert live_report(Report(T, "a", "", 0, 51, 500.0)).vel_enu is None
    assert math.isfinite(live_report(Report(T, "a", "", 0, 51, 500.0), T + 1).t_s)


@pytest.mark.parametrize(
    ("args", "match"),
    [(["--connect", "tcp/127.0.0.1:1"], "give one source"),
     (["--sbs", "nohost", "--connect", "tcp/127.0.0.1:1"], "HOST:PORT")],
)  # fmt: skip
def test_adsb_feed_bad_arguments_exit_2(args: list[str], match: str) -> None:
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "adsb-feed", *args],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and match in proc.stderr and "Traceback" not in proc.stderr
