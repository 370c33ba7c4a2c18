"""Shared test configuration.

A test that needs something a laptop may lack (Docker, Chromium, the shared
data set) skips with a clear reason.  CI sets ``AATC_REQUIRE_ALL=1``; then
every such skip is reported as a failure, so CI always runs everything.
"""

from __future__ import annotations

import os

import pytest

REQUIRE_ALL = os.environ.get("AATC_REQUIRE_ALL") == "1"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # type: ignore[no-untyped-def]
    outcome = yield
    report = outcome.get_result()
    excinfo = call.excinfo
    if REQUIRE_ALL and report.skipped and excinfo and excinfo.errisinstance(pytest.skip.Exception):
        report.outcome = "failed"
        report.longrepr = f"skipped, but AATC_REQUIRE_ALL=1 forbids skips: {excinfo.value}"


# How `make test` shares out the suite (pytest-xdist, `--dist loadgroup`).  One table, so
# the reasons sit beside the modules:
#
# - GROUPS: the tests of a module that builds something expensive once (a cluster, a
#   browser, a trained tuning run, a set of planner replicas) run on one worker, so the
#   module's fixture is built once, not once per worker that happens to draw one of them.
#   The two compose modules share a group because they bring up the same compose project
#   on the same host ports.  A module whose fixture is cheap (the Zenoh service module's
#   dev node: a second) is not grouped: its suite flights (the 200-drone one alone is
#   4 minutes beside the others) spread over the workers instead of queueing on one.
# - SERIAL: tests that measure service under real time with their own load (floods, the
#   load test, live sessions at 1 Hz, the real-time clock, the failover drills) judge
#   wall-clock deadlines; on a 2-core machine they run in a second pass of their own,
#   with nothing beside them, so a miss means the code missed and not that a neighbour
#   took the CPU.
GROUPS: dict[str, str] = {
    "tests/browser/test_globe.py": "browser",
    "tests/browser/test_playback.py": "browser",
    "tests/browser/test_viz_bench.py": "browser",
    "tests/cluster/test_cluster.py": "cluster",
    "tests/compose/test_compose.py": "compose",
    "tests/compose/test_compose_tools.py": "compose",
    "tests/fuzz/test_fuzz_planner_live.py": "planner-live",
    "tests/integration/test_planner_replicas.py": "planner-replicas",
    "tests/integration/test_long_routes.py": "long-routes",
    "tests/integration/test_region_cluster.py": "region-cluster",
    "tests/integration/test_security.py": "security",
    "tests/integration/test_tune.py": "tune",
    "tests/integration/test_tune_classes.py": "tune-classes",
    "tests/unit/test_globalnav.py": "globalnav",
    "tests/unit/test_viz_live.py": "viz-live",
}
SERIAL: tuple[str, ...] = (
    "tests/browser/test_live.py",
    "tests/fuzz/test_fuzz_zenoh.py",
    "tests/integration/test_adsb_feed.py",
    "tests/integration/test_flood.py",
    "tests/integration/test_live_ws.py",
    "tests/integration/test_loadtest.py",
    "tests/cluster/test_cluster.py::test_the_real_time_clock_answers_each_report",
    "tests/integration/test_cluster_realtime.py",
    # The failover drills judge each drone's commands against the one-tick deadline;
    # beside the other workers (a local cluster's 14 processes next to ten containers)
    # ticks before the fault ran late in a clean-clone run: they run alone.
    "tests/cluster/test_cluster.py::test_failover_drill",
    "tests/compose/test_compose.py::test_drill_",
    # The globe flies the camera after a drone through CesiumJS in software WebGL: 23 s
    # alone, and one webdriver call hung past its 120 s beside four busy workers in a
    # clean-clone run.  Alone in the second pass it judges the page, not the neighbours.
    "tests/browser/test_globe.py::test_globe_follows_a_drone_where_the_log_has_it",
    # Times page loads and playback (a benchmark of the visualiser): 8 s alone, past its
    # 120 s beside the busy workers in a clean-clone run.
    "tests/browser/test_viz_bench.py",
)


#: Started first in the parallel pass, longest first: a four-minute test drawn last would
#: hold up the pass's end while the other workers sit idle.  (Node-id prefixes; a group's
#: tests follow its first.)
LONGEST_FIRST: tuple[str, ...] = (
    "tests/cluster/test_cluster.py",
    "tests/browser/test_playback.py",
    "tests/browser/test_globe.py",
    "tests/integration/test_zenoh_service.py::test_the_suite_flies_safely_in_process_and_the_same_over_zenoh[london_real_airspace]",
    "tests/compose/test_compose.py",
    "tests/compose/test_compose_tools.py",
    "tests/fuzz/test_fuzz_planner_live.py",
    "tests/integration/test_region_cluster.py",
)


def _rank(nodeid: str) -> int:
    return next(
        (k for k, p in enumerate(LONGEST_FIRST) if nodeid.startswith(p)), len(LONGEST_FIRST)
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: _rank(item.nodeid))  # stable: the rest keep their order
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        if any(item.nodeid.startswith(prefix) for prefix in SERIAL):
            item.add_marker(pytest.mark.serial)
        elif path in GROUPS:
            item.add_marker(pytest.mark.xdist_group(GROUPS[path]))
