"""A drone flooding its own telemetry at 10,000 messages/s does not slow the others.

200 drones fly real time for 20 s against a dev node, twice in one test:
quiet, then with one more registered drone publishing 10,000 reports a second
on its own telemetry key (``loadtest --flood-hz``).  Both times every report
of the others gets its command; the flood is rate limited (the service counts
the drops); the others' p99 latency with the flood stays within twice the
quiet run's plus 100 ms.  No absolute wall-clock figure is asserted: the
machine may be shared.  Bounded: about 2 x 35 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DRONES = 200
DURATION_S = 20
FLOOD_HZ = 10_000


def _loadtest(out: Path, *extra: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "loadtest", "-n", str(DRONES), "--duration", str(DURATION_S),
         "--seed", "3", "--box-km", "6", "--out", str(out), "--quiet", *extra],
        cwd=ROOT, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads((out / "loadtest.json").read_text())


def test_a_flooding_drone_leaves_the_others_served(tmp_path: Path) -> None:
    quiet = _loadtest(tmp_path / "quiet")["summary"]
    flood_run = _loadtest(tmp_path / "flood", "--flood-hz", str(FLOOD_HZ))
    flood = flood_run["summary"]
    for s in (quiet, flood):
        assert s["drones"] == DRONES and s["registration_failures"] == {}
        assert s["missed"] == 0
        assert s["commands_answered"] == s["telemetry_sent"]
    fl = flood["flood"]
    assert fl and "error" not in fl and fl["registered"], fl
    # The flood really ran (at least a few thousand a second; the flooder shares the
    # machine), and the service shed it by rate limit, not by decoding it.
    assert fl["sent"] >= 0.3 * FLOOD_HZ * DURATION_S, fl
    drops = flood["service_drops"] or {}
    assert drops.get("rate_limited", 0) >= 0.5 * fl["sent"], (drops, fl)
    assert not (quiet["service_drops"] or {}).get("rate_limited")
    print(
        f"others' p99: quiet {quiet['p99_ms']} ms, with a {fl['rate_hz']}/s flood "
        f"{flood['p99_ms']} ms; service drops {drops}"
    )
    assert flood["p99_ms"] <= 2 * quiet["p99_ms"] + 100, (quiet["p99_ms"], flood["p99_ms"])
