"""A region cluster's airspace: each area's share of one airspace file, in its own frame.

The region of ``deploy/cluster.region.json5`` (8 areas of contiguous cells) and synthetic
zones placed relative to an area's cells: inside, in the margin, beyond it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from aatc.config import ConfigError
from aatc.geo.geohash import cell_bounds
from aatc.nodes.cluster import ClusterConfig
from aatc.scenario.io import load_scenario
from aatc.service.airspace import (
    AirspaceError,
    DeploymentAirspace,
    area_airspace,
    region_fence,
    zone_key,
)
from aatc.service.area import Area
from aatc.service.environment import GRID_MAX_SIDE_M, GRID_PADDING_M, Environment
from aatc.service.types import Registration

ROOT = Path(__file__).resolve().parents[2]
REGION = ROOT / "deploy" / "cluster.region.json5"
LONDON_OXFORD = ROOT / "scenarios" / "region" / "london_oxford.json"


def _square(lng: float, lat: float, half_deg: float, name: str, **props: object) -> dict:
    w, e, s, n = lng - half_deg, lng + half_deg, lat - half_deg / 1.6, lat + half_deg / 1.6
    ring = [[w, s], [e, s], [e, n], [w, n], [w, s]]
    return {
        "type": "Feature",
        "properties": {"name": name, **props},
        "geometry": {"type": "Polygon", "coordinates": [ring]},
    }


def _collection(*features: dict, **extra: object) -> dict:
    return {"type": "FeatureCollection", "features": list(features), **extra}


@pytest.fixture(scope="module")
def region() -> ClusterConfig:
    return ClusterConfig.load(REGION)


def _cells_box(cfg: ClusterConfig, area: str) -> tuple[float, float, float, float]:
    b = np.array([cell_bounds(c) for c, a in cfg.table.cells.items() if a == area])
    return b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()


def _share(cfg: ClusterConfig, doc: dict, area: str):
    return area_airspace(
        DeploymentAirspace.parse(doc, "test.geojson"),
        cfg.table,
        area,
        cfg.table.halo_m + GRID_PADDING_M,
        GRID_MAX_SIDE_M,
    )


def test_each_area_keeps_the_zones_of_its_cells_and_margin_only(region: ClusterConfig) -> None:
    w, s, e, n = _cells_box(region, "s2")
    mid_lng, mid_lat = (w + e) / 2, (s + n) / 2
    # 1 km beyond the east edge (inside halo + padding, 1.4 km) and 5 km beyond it.
    km_lng = 1.0 / (111.32 * np.cos(np.radians(mid_lat)))
    doc = _collection(
        _square(mid_lng, mid_lat, 0.002, "inside"),
        _square(e + 1.0 * km_lng, mid_lat, 0.001, "in the margin"),
        _square(e + 5.0 * km_lng, mid_lat, 0.001, "beyond"),
    )
    share = _share(region, doc, "s2")
    assert [z.name for z in share.zones] == ["inside", "in the margin"]
    assert share.total_zones == 3
    # The neighbour to the east holds the two near its west edge, not the inside one.
    east = _share(region, doc, "s3")
    assert [z.name for z in east.zones] == ["in the margin", "beyond"]


def test_areas_plan_in_frames_of_their_own_sharing_the_region_s_utm_zone(
    region: ClusterConfig,
) -> None:
    doc = _collection()
    shares = {a: _share(region, doc, a) for a in region.table.areas}
    # The region straddles the 0 deg meridian (UTM 30 / 31): one zone for every area,
    # so that east and north are the same directions in all of them.
    assert {sh.frame.zone_number for sh in shares.values()} == {30}
    origins = {(round(sh.frame.ref_lng, 3), round(sh.frame.ref_lat, 3)) for sh in shares.values()}
    assert len(origins) == len(shares)
    for a, sh in shares.items():
        w, s, e, n = _cells_box(region, a)
        assert w < sh.frame.ref_lng < e and s < sh.frame.ref_lat < n
        # The planning box holds the cells plus the margin, and fits one grid.
        corners = sh.frame.xy(np.array([w, e, e, w]), np.array([s, s, n, n]))
        x0, y0, x1, y1 = sh.bounds_m
        margin = region.table.halo_m + GRID_PADDING_M
        assert x0 <= corners[:, 0].min() - margin + 1 and x1 >= corners[:, 0].max() + margin - 1
        assert y0 <= corners[:, 1].min() - margin + 1 and y1 >= corners[:, 1].max() + margin - 1
        assert max(x1 - x0, y1 - y0) <= GRID_MAX_SIDE_M


def test_both_members_of_a_pair_build_the_same_state(region: ClusterConfig) -> None:
    asp = region.load_airspace()
    assert asp is not None
    one = region.area_airspace("s1", asp)
    two = region.area_airspace("s1", DeploymentAirspace.parse(
        json.loads(Path(region.airspace).read_text()), region.airspace
    ))  # fmt: skip
    assert one == two
    assert [zone_key(z) for z in one.zones] == [zone_key(z) for z in two.zones]


def test_an_area_builds_its_environment_over_its_own_box_and_routes_round_its_zones(
    region: ClusterConfig,
) -> None:
    """The shipped airspace and the London -> Oxford scenario: the area holding White
    Waltham plans a local route round it, and asks the replicas for the journeys it cannot
    hold."""
    asp = region.load_airspace()
    assert asp is not None
    scn = load_scenario(LONDON_OXFORD)
    owner = region.table.owners(np.array([-0.78]), np.array([51.50]))[0]  # White Waltham ATZ
    share = region.area_airspace(str(owner), asp)
    assert "WHITE WALTHAM" in [z.name for z in share.zones]
    local_scn = share.scenario_for(scn)
    env = Environment.over_box(local_scn, share.frame, share.bounds_m)
    assert env.grid is not None and env.bounds_m == share.bounds_m
    area = Area(env, remote_routes=True)
    zone = next(z for z in share.zones if z.name == "WHITE WALTHAM")
    ring = np.asarray(zone.exterior)
    lo_lng, hi_lng = ring[:, 0].min(), ring[:, 0].max()
    lat = float(ring[:, 1].mean())
    start = (lo_lng - 0.01, lat, 60.0)
    goal = (hi_lng + 0.01, lat, 60.0)
    res = area.register(Registration("across-the-atz", (start, goal), time_s=0.0))
    assert res.accepted and res.status == "ok", res.message
    route = np.asarray(res.route)
    assert len(route) > 2  # bent round the zone, planned here
    pts = env.frame.to_local(route[:, 0], route[:, 1], route[:, 2])
    assert env.segments_clear(pts[:-1], pts[1:]).all()
    # London -> Oxford leaves the box: the area holds it for the planner replicas.
    far = scn.drones[0]
    res = area.register(
        Registration(far.uid, tuple((w.lng, w.lat, w.alt) for w in far.waypoints), time_s=0.0)
    )
    assert res.accepted and res.status == "route_pending"
    assert [a.uid for a in area.take_route_asks()] == [far.uid]


def test_the_fence_round_the_region_keeps_routes_inside_it(region: ClusterConfig) -> None:
    """An area on the region's edge holds the fence there: a leg out of the region is
    blocked, one inside it is not; an area off the edges holds none of it."""
    asp = region.load_airspace()
    assert asp is not None
    fence = region_fence(region.table)
    assert [z.name for z in fence] == [f"outside the served region ({side})"
                                       for side in ("south", "north", "west", "east")]  # fmt: skip
    corner = region.area_airspace("s1", asp)  # the south-west corner
    assert sorted(z.name.split("(")[1][:-1] for z in corner.fence) == ["south", "west"]
    scn = load_scenario(LONDON_OXFORD)
    env = Environment.over_box(corner.scenario_for(scn), corner.frame, corner.bounds_m)
    w, s, _e, _n = _cells_box(region, "s1")
    inside = env.frame.to_local(np.array([w + 0.05, w + 0.15]), np.array([s + 0.01] * 2), 60.0)
    out = env.frame.to_local(np.array([w + 0.05, w + 0.15]), np.array([s + 0.01, s - 0.004]), 60.0)
    assert env.segments_clear(inside[:1], inside[1:]).all()
    assert not env.segments_clear(out[:1], out[1:]).any()
    assert region.area_airspace("n2", asp).fence and not [
        z for z in region.area_airspace("n2", asp).fence if "south" in z.name
    ]


def test_a_scenario_zone_the_airspace_lacks_is_refused_by_name(region: ClusterConfig) -> None:
    asp = region.load_airspace()
    assert asp is not None
    share = region.area_airspace("s2", asp)
    scn = load_scenario(LONDON_OXFORD)
    # Its zones are the airspace's, and the fence round the region where the area meets it.
    assert share.scenario_for(scn).no_fly_zones == (*share.zones, *share.fence)
    odd = _square(-0.9, 51.5, 0.01, "made up")
    doc = json.loads(LONDON_OXFORD.read_text())
    doc["noFlyZones"].append(odd)
    from aatc.scenario.io import parse_scenario

    with pytest.raises(AirspaceError, match=r"noFlyZones\[5\] \('made up'\)"):
        share.scenario_for(parse_scenario(doc))


def test_bad_airspace_files_are_clear_errors(region: ClusterConfig, tmp_path: Path) -> None:
    with pytest.raises(AirspaceError, match="FeatureCollection"):
        DeploymentAirspace.parse([], "a.geojson")
    bad_ring = _square(-0.5, 51.5, 0.01, "open")
    bad_ring["geometry"]["coordinates"][0].pop()
    with pytest.raises(AirspaceError, match=r"a.geojson: features\[1\]"):
        DeploymentAirspace.parse(_collection(_square(0, 51.5, 0.01, "ok"), bad_ring), "a.geojson")
    with pytest.raises(AirspaceError, match="coverage"):
        DeploymentAirspace.parse(_collection(coverage=[1, 2, 3]), "a.geojson")
    # A file imported for a smaller box than the region does not serve it.
    small = tmp_path / "small.geojson"
    small.write_text(json.dumps(_collection(coverage=[-0.5, 51.3, 0.25, 51.75])))
    text = REGION.read_text().replace('airspace: "airspace.region.geojson"', f'airspace: "{small}"')
    cfg_path = tmp_path / "region.json5"
    cfg_path.write_text(text)
    with pytest.raises(ConfigError, match=r"covers \[-0.5, 51.3, 0.25, 51.75\], not the whole"):
        ClusterConfig.load(cfg_path).load_airspace()
    # A missing file names itself.
    cfg_path.write_text(text.replace(str(small), str(tmp_path / "nowhere.geojson")))
    with pytest.raises(ConfigError, match=r"nowhere\.geojson: cannot read"):
        ClusterConfig.load(cfg_path).load_airspace()


def test_an_area_too_large_for_one_grid_is_refused(region: ClusterConfig) -> None:
    """The chessboard areas of the local config span the whole region each: no grid
    holds one, so a deployment airspace needs contiguous areas."""
    local = ClusterConfig.load(ROOT / "deploy" / "cluster.local.json5")
    with pytest.raises(AirspaceError, match=r"area 'a1': .* more than an area's grid holds"):
        area_airspace(
            DeploymentAirspace.parse(_collection(), "x"), local.table, "a1", 1400.0, 30_000.0
        )


def test_the_compose_region_fits_the_compose_file_s_areas_one_grid_each() -> None:
    """``deploy/compose.region.yml`` mounts ``deploy/cluster.compose-region.json5`` into
    the containers of ``docker-compose.yml``: its areas are the file's area pairs, each
    planning box fits one grid, and the Thames Valley scenario's zones are the airspace's."""
    import yaml

    cfg = ClusterConfig.load(ROOT / "deploy" / "cluster.compose-region.json5")
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    override = yaml.safe_load((ROOT / "deploy" / "compose.region.yml").read_text())
    pairs = {name[:-2] for name in compose["services"] if name.endswith(("-a", "-b"))}
    assert set(cfg.table.areas) == pairs
    # Every long-running service of the main file gets the region's config.
    long_running = {
        n for n, s in compose["services"].items()
        if s.get("restart", "unless-stopped") != "no" and "profiles" not in s
    }  # fmt: skip
    assert long_running <= set(override["services"])
    asp = cfg.load_airspace()
    assert asp is not None
    shares = {a: cfg.area_airspace(a, asp) for a in cfg.table.areas}
    for share in shares.values():
        x0, y0, x1, y1 = share.bounds_m
        assert max(x1 - x0, y1 - y0) <= GRID_MAX_SIDE_M
    assert {"WHITE WALTHAM", "WYCOMBE"} <= {z.name for z in shares["a1"].zones}
    assert "DENHAM" in {z.name for z in shares["a2"].zones}
    scn = load_scenario(ROOT / "scenarios" / "region" / "thames_valley.json")
    for share in shares.values():
        share.scenario_for(scn)  # raises on a zone the airspace does not hold
