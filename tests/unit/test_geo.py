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
