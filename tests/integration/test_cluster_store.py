"""``aatc cluster store``: a region cluster's patch store, made from its airspace.

What compose's one-shot ``precompute`` service runs (``deploy/compose.region.yml``) and
``aatc cluster up`` does first: the store covers the region, holds the airspace's zones
and the fence round the region, and a second run keeps every finished patch.  A config
that names no airspace is refused in one line.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from aatc.cli import main
from aatc.commands.errors import EXIT_BAD_INPUT
from aatc.geo.areas import block_areas
from aatc.planning.store import PatchStore

BBOX = (-0.20, 51.48, -0.10, 51.52)


def _config(tmp: Path, **extra: object) -> Path:
    zone = {
        "type": "Feature",
        "properties": {"name": "lake", "lowerM": 0.0, "upperM": 500.0},
        "geometry": {"type": "Polygon", "coordinates": [[
            [-0.152, 51.498], [-0.148, 51.498], [-0.148, 51.502], [-0.152, 51.502],
            [-0.152, 51.498],
        ]]},
    }  # fmt: skip
    (tmp / "airspace.geojson").write_text(
        json.dumps({"type": "FeatureCollection", "coverage": list(BBOX), "features": [zone]})
    )
    doc = {
        "routers": ["tcp/127.0.0.1:7999"],
        "frontends": ["fe-1"],
        "planners": ["planner-1"],
        "precision": 6,
        "bbox": list(BBOX),
        "halo_m": 400,
        "areas": block_areas(BBOX, 6, 3500.0),
        **extra,
    }
    path = tmp / "cluster.json5"
    path.write_text(json.dumps(doc))
    return path


def test_the_store_is_made_from_the_airspace_and_the_fence_and_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = tmp_path / "store"
    cfg = _config(tmp_path, airspace="airspace.geojson", store=str(store))
    assert main(["cluster", "store", "--config", str(cfg), "--quiet"]) == 0
    first = re.search(r"(\d+) patches computed, (\d+) already stored", capsys.readouterr().out)
    assert first is not None and int(first.group(1)) >= 1 and first.group(2) == "0"
    with PatchStore.open_reader(store) as st:
        zones = st.nfz()
        boxes = st.boxes()
    assert len(zones) == 1 + 4  # the lake and the fence's four strips
    assert any(  # the region's whole box
        b[0] <= BBOX[0] and b[1] <= BBOX[1] and b[2] >= BBOX[2] and b[3] >= BBOX[3] for b in boxes
    ), boxes
    # A second run: nothing to compute.
    assert main(["cluster", "store", "--config", str(cfg), "--quiet"]) == 0
    again = re.search(r"(\d+) patches computed, (\d+) already stored", capsys.readouterr().out)
    assert again is not None and again.groups() == ("0", first.group(1))


def test_a_config_without_an_airspace_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _config(tmp_path, store=str(tmp_path / "store"))
    assert main(["cluster", "store", "--config", str(cfg)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert "names no airspace" in err and str(cfg) in err and "\n" not in err
    assert not (tmp_path / "store").exists()
