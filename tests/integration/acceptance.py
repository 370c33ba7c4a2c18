"""The engine's acceptance check for one flown scenario, shared by the tests that fly the suite.

Every scenario flies with zero losses of separation and zero NFZ intrusions, every
reachable drone lands at its goal along a route close to the shortest, and the
unreachable goal is reported as such.
"""

from __future__ import annotations

from typing import Any


def assert_flew_safely(scenario_file: str, rep: dict[str, Any]) -> None:
    """``rep``: one scenario's report (``fly_inproc(...).report``); ``scenario_file`` its name."""
    assert rep["losses_of_separation"] == 0, rep
    assert rep["nfz_intrusions"] == 0
    assert rep["drones_dead"] == 0 and rep["drones_stuck"] == 0 and rep["drones_timeout"] == 0
    for d in rep["drones"]:
        if d["route_status"] == "ok":
            assert d["reached"], d
            assert d["path_efficiency"] is not None and 0.5 < d["path_efficiency"] < 1.05
        else:
            assert d["route_status"] == "unreachable" and d["route_message"]
    if scenario_file == "unreachable_goal.json":
        assert rep["drones_unreachable"] == 1
    else:
        assert rep["drones_unreachable"] == 0
