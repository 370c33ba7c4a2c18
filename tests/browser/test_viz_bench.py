"""``aatc viz-bench`` drives a real headless Chromium and reports what it measured."""

from __future__ import annotations

import pytest

from aatc.viz.bench import run_bench
from aatc.viz.browser import BrowserUnavailableError


def test_viz_bench_times_every_load_and_the_playback() -> None:
    try:
        result = run_bench(drones=50, ticks=60, runs=2)
    except BrowserUnavailableError as exc:
        pytest.skip(str(exc))
    assert result["drones"] == 50 and result["ticks"] == 60
    assert len(result["loads"]) == 2
    for times in result["loads"]:
        assert times["bytes"] > 0 and times["totalMs"] >= times["fetchMs"] >= 0
    assert result["frame_gap_ms_median"] > 0 and result["render_ms_median"] > 0
