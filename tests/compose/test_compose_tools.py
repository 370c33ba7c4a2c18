"""The same ``docker-compose.yml`` under the second compose tool.

``test_compose.py`` runs the drills with the first tool found (``docker compose``
v2 where installed); this module brings the cluster up with the other one
(Debian's ``docker-compose`` 1.29), waits for every healthcheck, flies the
5-drone demo through it from the host and takes it down, leaving nothing behind (the
40-drone flight through compose is test_compose.py's; here the point is the tool).
With only one tool installed it skips, saying which is missing (CI installs
both: ``.ci/run``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from composectl import ROOT, TOOLS, Cluster, installed_tools, skip_reason

DEMO = ROOT / "scenarios" / "demo.json"


def test_the_compose_file_also_flies_under_the_other_compose_tool(tmp_path: Path) -> None:
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    tools = installed_tools()
    if len(tools) < 2:
        missing = [name for name, argv in TOOLS if (name, argv) not in tools]
        pytest.skip(f"only one compose tool is installed; missing: {', '.join(missing)}")
    tool, compose = tools[1]
    print(f"compose tool: {tool}")
    cluster = Cluster(compose, f"aatctools{os.getpid()}", tmp_path / "certs")
    cluster.build_images()  # cached: seconds after test_compose.py
    cluster.make_certs()
    try:
        cluster.up()
        argv = ["run", str(DEMO), *cluster.connect_args(), "--command-deadline-s", "10",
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
        assert sc["losses_of_separation"] == 0
        assert sc["missed_commands"] == 0
        assert sc["drones_landed"] == sc["drones_total"] == 5
    finally:
        print(cluster.down())
    assert cluster.leftovers() == [], "down -v left these behind"
