"""Local metric frame: round trips, distances, and a UTM zone boundary."""

from __future__ import annotations

import numpy as np
import pytest

from aatc.geo import LocalFrame
from aatc.geo.track import PolylineTracks


def test_round_trip_is_millimetre_exact() -> None:
    frame = LocalFrame.around(-0.1276, 51.5072)
    rng = np.random.default_rng(1)
    lng = -0.1276 + rng.uniform(-0.3, 0.3, 500)
    lat = 51.5072 + rng.uniform(-0.18, 0.18, 500)
    alt = rng.uniform(0, 500, 500)
    xyz = frame.to_local(lng, lat, alt)
    back = frame.to_lnglatalt(xyz)
    again = frame.to_local(back[:, 0], back[:, 1], back[:, 2])
    assert np.max(np.abs(again - xyz)) < 1e-3
    assert np.allclose(back[:, 2], alt)


def test_origin_is_the_reference_point() -> None:
    frame = LocalFrame.around(2.35, 48.85)
    assert np.allclose(frame.to_local(2.35, 48.85, 10.0), [0.0, 0.0, 10.0], atol=1e-6)


def test_distances_match_the_ellipsoid_within_utm_scale_error() -> None:
    frame = LocalFrame.around(-0.1, 51.5)
    a, b = frame.to_local(np.array([-0.1, -0.1]), np.array([51.5, 51.59]), 0.0)
    # 0.09 deg of latitude at 51.5 N is about 10,010 m on WGS84.
    assert abs(np.linalg.norm(b - a) - 10_010) < 15


def test_a_scenario_across_the_zone_boundary_stays_continuous() -> None:
    # London straddles 0 deg: zone 30 to the west, zone 31 to the east.
    frame = LocalFrame.around(-0.01, 51.5)
    lng = np.linspace(-0.02, 0.02, 41)
    xyz = frame.to_local(lng, np.full(41, 51.5), 0.0)
    steps = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    # 0.001 deg of longitude at 51.5 N is about 69.4 m; no jump at 0 deg.
    assert np.allclose(steps, steps.mean(), rtol=1e-3)
    assert 69.0 < steps.mean() < 70.0
    back = frame.to_lnglatalt(xyz)
    assert np.allclose(back[:, 0], lng, atol=1e-7)  # utm's inverse series: ~0.5 mm


@pytest.mark.parametrize("lng,lat", [(float("nan"), 0.0), (0.0, 89.0), (200.0, 10.0)])
def test_bad_reference_points_are_refused(lng: float, lat: float) -> None:
    with pytest.raises(ValueError):
        LocalFrame.around(lng, lat)


def test_polyline_track_positions_velocities_and_airborne() -> None:
    tracks = PolylineTracks.build(
        ["heli", "late"],
        [np.array([[0, 0, 50], [100, 0, 50], [100, 100, 50]]), np.array([[0, 0, 0], [0, 10, 0]])],
        [0.0, 5.0],
        [10.0, 1.0],
    )
    pos, vel, air = tracks.state_at(15.0)
    assert np.allclose(pos[0], [100, 50, 50])
    assert np.allclose(vel[0], [0, 10, 0])
    assert np.allclose(pos[1], [0, 10, 0]) and air[1]
    pos, _, air = tracks.state_at(np.array([-1.0, 25.0]))
    assert not air[0, 0] and not air[1, 0] and not air[1, 1]
    assert np.allclose(tracks.end_time_s, [20.0, 15.0])


def _utm_scale(lng: np.ndarray, lat: np.ndarray, central_lng: float) -> np.ndarray:
    """The UTM point scale factor by its series (Snyder, Map Projections, 8-25), to A^4."""
    k0, e2 = 0.9996, 0.00669438
    ep2 = e2 / (1.0 - e2)
    phi = np.radians(lat)
    a = np.radians(lng - central_lng) * np.cos(phi)
    c = ep2 * np.cos(phi) ** 2
    t = np.tan(phi) ** 2
    return k0 * (1 + (1 + c) * a**2 / 2 + (5 - 4 * t + 42 * c + 13 * c**2 - 28 * ep2) * a**4 / 24)


def test_the_scale_factor_is_utms_least_on_the_central_meridian_and_grows_off_it() -> None:
    frame = LocalFrame.around(-0.69, 51.6)
    assert frame.zone_name == "30N" and frame.central_lng == -3.0
    lng = np.array([-3.0, -1.5, 0.0, 2.0, 4.0])
    lat = np.array([0.0, 30.0, 51.5, 60.0, 51.5])
    k = frame.scale_factor(lng, lat)
    # (to 1e-7: the series left out its A^6 term, a few 1e-8 at 7 degrees off the meridian)
    assert np.allclose(k, _utm_scale(lng, lat, -3.0), rtol=0, atol=1e-7)
    assert k[0] == pytest.approx(0.9996, abs=1e-9)
    south = LocalFrame.around(151.2, -33.9)  # Sydney: zone 56, southern
    assert south.zone_name == "56S"
    assert south.scale_factor(153.0, -33.9) == pytest.approx(0.9996, abs=1e-9)


def test_the_scale_range_of_a_box_finds_the_central_meridian_and_the_far_edge() -> None:
    frame = LocalFrame.around(-2.0, 51.5)  # zone 30, central meridian -3
    lo, hi = frame.scale_range(-4.0, 51.0, 0.5, 52.0)
    assert lo == pytest.approx(0.9996, abs=1e-9)  # the meridian crosses the box
    assert hi == pytest.approx(float(_utm_scale(np.array(0.5), np.array(51.0), -3.0)), abs=1e-8)
    lo2, hi2 = frame.scale_range(-1.26, 51.45, -0.13, 51.76)  # London to Oxford
    assert 0.9996 < lo2 < hi2 < 1.0002
