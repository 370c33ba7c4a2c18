"""The same ``docker-compose.yml`` under the second compose tool, as a region cluster.

``test_compose.py`` runs the drills with the first tool found (``docker compose`` v2
where installed); this module brings the cluster up with the other one (Debian's
``docker-compose`` 1.29) with the region override laid over the main file
(``deploy/compose.region.yml``: the Thames Valley in the file's two areas, each planning
by its share of ``deploy/airspace.region.geojson``, the planners' store made from that
airspace by the one-shot ``precompute`` service), waits for every healthcheck, flies long
journeys through it from the host and takes it down, leaving nothing behind.  Each journey
leaves the box of the area it starts in, so its route comes from a planner replica and
is handed over with the drone.  The journeys are 4-5 km so that the flight stays short;
``make compose-region-fly`` flies ``scenarios/region/thames_valley.json`` (11-14 km,
round the Denham ATZ; figures in ``docs/benchmarks.md``).  With only one tool installed
the region is brought up with that one (CI installs both: ``.ci/run``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from composectl import ROOT, Cluster, installed_tools, skip_reason

REGION_FILES = "docker-compose.yml:deploy/compose.region.yml"
ZONES = json.loads((ROOT / "scenarios" / "region" / "thames_valley.json").read_text())["noFlyZones"]


def _wp(lng: float, lat: float, alt: float = 60.0) -> dict:
    return {"lng": lng, "lat": lat, "alt": alt}


# Across the areas' border at 0.615 W, each goal beyond its start area's box (its cells
# plus 1.4 km), head-on 40 m apart.
SCENARIO = {
    "name": "across the border",
    "timeLimit": 1500,
    "settings": {"region": True},
    "drones": [
        {"uid": "east", "startTime": 1, "waypoints": [_wp(-0.640, 51.500), _wp(-0.570, 51.500)]},
        {"uid": "west", "startTime": 5,
         "waypoints": [_wp(-0.585, 51.502, 100.0), _wp(-0.652, 51.502, 100.0)]},
    ],
    "noFlyZones": ZONES,
}  # fmt: skip


def test_the_compose_file_flies_a_region_under_the_other_compose_tool(tmp_path: Path) -> None:
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    tools = installed_tools()
    tool, compose = tools[1] if len(tools) > 1 else tools[0]
    print(f"compose tool: {tool} (of {len(tools)} installed)")
    cluster = Cluster(compose, f"aatctools{os.getpid()}", tmp_path / "certs")
    cluster.env["COMPOSE_FILE"] = REGION_FILES
    cluster.build_images()  # cached: seconds after test_compose.py
    cluster.make_certs()
    scenario = tmp_path / "across.json"
    scenario.write_text(json.dumps(SCENARIO))
    try:
        cluster.up()
        pre = cluster.run("docker", "logs", cluster.container("precompute"))
        assert "patches computed" in pre.stdout + pre.stderr, pre.stdout + pre.stderr
        argv = ["run", str(scenario), *cluster.connect_args(), "--command-deadline-s", "10",
                "--out", str(tmp_path), "--quiet"]  # fmt: skip
        run = subprocess.run(
            [sys.executable, "-m", "aatc.cli", *argv],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=900,
            check=False,
        )
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        sc = json.loads((tmp_path / "report.json").read_text())["scenarios"][0]
        assert (sc["losses_of_separation"], sc["nfz_intrusions"]) == (0, 0)
        assert sc["missed_commands"] == 0
        assert sc["drones_landed"] == sc["drones_total"] == 2
        events = json.loads((tmp_path / "events.json").read_text())["scenarios"][0]["events"]
        kinds = Counter((e["type"], e["uid"]) for e in events)
        # Both routes came from the replicas, and went with their drones to the other area.
        assert {u for (t, u) in kinds if t == "route_pending"} == {"east", "west"}, kinds
        assert {u for (t, u) in kinds if t == "handover_in"} == {"east", "west"}, kinds
        planners = {e.get("planner") for e in events if e["type"] == "route"}
        assert planners and planners <= {"planner-1", "planner-2"}, planners
    finally:
        print(cluster.down())
    assert cluster.leftovers() == [], "down -v left these behind"
