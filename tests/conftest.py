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
