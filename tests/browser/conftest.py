"""Browser-test fixtures: real logs from the bench, bad logs, ``aatc viz``'s
server on a free loopback port, and one headless Chromium for the session.

Chromium and chromedriver are Debian's (``apt-get install chromium
chromium-driver``); without them every test here skips, saying so (and CI's
``AATC_REQUIRE_ALL=1`` turns that into a failure).  Every test is bounded in
time by a SIGALRM watchdog as well as by selenium's own timeouts.

Screenshots go to ``out/browser-screenshots/`` (or ``$AATC_SCREENSHOTS``);
with ``AATC_DOCS_IMG=1`` the ones the documentation shows are also copied to
``docs/img/``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from aatc.bench.inproc import fly_inproc
from aatc.scenario.io import load_scenario
from aatc.viz.browser import BrowserUnavailableError, open_chromium
from aatc.viz.compact import encode_compact
from aatc.viz.report import write_outputs
from aatc.viz.server import VizServer, install_hint, missing_libraries
from aatc.viz.synthetic import big_log

ROOT = Path(__file__).resolve().parents[2]
#: The whole suite: "aatc viz plays every log the suite produces".
SCENARIOS = sorted(p.name for p in (ROOT / "scenarios").glob("*.json"))
#: Per test, unless its module sets ``TEST_TIMEOUT_S`` (live mode runs a scenario).
TEST_TIMEOUT_S = 120
#: How long a wait on page state may take: generous, since the machine may be
#: busy; waits poll the page's own state, never sleep a fixed time.
WAIT_S = 45.0
SHOTS = Path(os.environ.get("AATC_SCREENSHOTS", ROOT / "out" / "browser-screenshots"))
DOCS_IMG = ROOT / "docs" / "img"


@pytest.fixture(autouse=True)
def _bounded(request: pytest.FixtureRequest) -> Iterator[None]:
    limit = int(getattr(request.module, "TEST_TIMEOUT_S", TEST_TIMEOUT_S))

    # A hung browser must fail the test, not the whole CI job.
    def expire(signum: int, frame: Any) -> None:
        raise TimeoutError(f"browser test exceeded {limit} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(limit)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="session")
def suite_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An ``aatc run --out`` directory for the scenario suite (JSON log,
    compact log, summary plots, report)."""
    out = tmp_path_factory.mktemp("suite")
    reports, logs = [], []
    for name in SCENARIOS:
        run = fly_inproc(load_scenario(ROOT / "scenarios" / name))
        reports.append(run.report)
        logs.append(run.log)
    write_outputs(out, reports, logs)
    return out


@pytest.fixture(scope="session")
def suite_log(suite_dir: Path) -> dict[str, Any]:
    return json.loads((suite_dir / "events.json").read_text())


@pytest.fixture(scope="session")
def bad_dir(tmp_path_factory: pytest.TempPathFactory, suite_dir: Path) -> Path:
    """Logs that must give a clear message: truncated, wrong version, foreign."""
    d = tmp_path_factory.mktemp("bad")
    text = (suite_dir / "events.json").read_text()
    for name, content in {
        "truncated": text[: len(text) // 2],
        "wrong_version": text.replace('{"version": 1,', '{"version": 99,', 1),
        "foreign": json.dumps({"type": "FeatureCollection", "features": []}),
    }.items():
        sub = d / name
        sub.mkdir()
        (sub / "events.json").write_text(content)
    sub = d / "truncated_compact"
    sub.mkdir()
    data = (suite_dir / "events.aatcviz").read_bytes()
    (sub / "events.aatcviz").write_bytes(data[: len(data) * 2 // 3])
    return d


@pytest.fixture(scope="session")
def big_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A compact log of 1,000 drones over 1,000 ticks (synthetic motion)."""
    d = tmp_path_factory.mktemp("big")
    (d / "events.aatcviz").write_bytes(encode_compact([big_log(1000, 1000)]))
    return d


@pytest.fixture(scope="session")
def server(suite_dir: Path, bad_dir: Path, big_dir: Path) -> Iterator[VizServer]:
    srv = VizServer([suite_dir, bad_dir, big_dir], "127.0.0.1", 0)
    srv.start()
    yield srv
    srv.close()


def new_driver() -> Any:
    """A headless Chromium (skips, saying why, when this machine lacks one)."""
    missing = missing_libraries()
    try:
        if missing:
            raise BrowserUnavailableError(
                "needs the JavaScript libraries: " + install_hint(missing)
            )
        return open_chromium(WAIT_S)
    except BrowserUnavailableError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def driver() -> Iterator[Any]:
    drv = new_driver()
    yield drv
    drv.quit()


class Page:
    """The visualiser page under test, with the few waits the tests need."""

    def __init__(self, driver: Any, server: Any) -> None:
        self.d = driver
        self.server = server

    def open(self, query: str = "") -> Page:
        self.d.get(str(self.server.url) + query)
        self.wait("window.aatcViz && window.aatcViz.ready === true")
        return self

    def js(self, script: str, *args: Any) -> Any:
        return self.d.execute_script(script, *args)

    def wait(self, condition: str, timeout: float = WAIT_S) -> Any:
        end = time.monotonic() + timeout
        while True:
            value = self.js(f"return ({condition});")
            if value:
                return value
            if time.monotonic() > end:
                errors = [e["message"] for e in self.d.get_log("browser") if e["level"] == "SEVERE"]
                raise AssertionError(f"timed out waiting for {condition}; browser errors: {errors}")
            time.sleep(0.05)

    def log_id(self, path: Path) -> str:
        for entry in self.server.logs():
            if entry.path == path.resolve():
                return entry.id
        raise KeyError(path)

    def load(self, path: Path) -> None:
        """Pick ``path`` from the page's list of server logs."""
        from selenium.webdriver.support.ui import Select

        self.js("window.aatcViz.loadTimes = null; window.aatcViz.lastError = null;")
        Select(self.d.find_element("id", "log-select")).select_by_value(self.log_id(path))
        self.wait(
            "!window.aatcViz.loading && (window.aatcViz.loadTimes || window.aatcViz.lastError)"
        )

    def show_sim(self, k: int) -> None:
        """Click simulation ``k`` in the list."""
        self.d.find_elements("css selector", "#sim-list li")[k].click()
        self.wait(f"window.aatcViz.simIndex === {k}")

    def choose(self, select_id: str, value: str) -> None:
        """Pick ``value`` in the ``<select id=select_id>``, as a user would."""
        from selenium.webdriver.support.ui import Select

        Select(self.d.find_element("id", select_id)).select_by_value(value)

    def message(self) -> str:
        return self.js(
            "const m = document.getElementById('message'); return m.hidden ? '' : m.textContent;"
        )

    @staticmethod
    def docs_copy(src: Path, name: str) -> None:
        """Copy a picture the run made into ``docs/img`` (with ``AATC_DOCS_IMG=1``)."""
        if os.environ.get("AATC_DOCS_IMG") == "1":
            DOCS_IMG.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, DOCS_IMG / name)

    def screenshot(self, name: str, docs: bool = False) -> Path:
        SHOTS.mkdir(parents=True, exist_ok=True)
        path = SHOTS / f"{name}.png"
        self.d.save_screenshot(str(path))
        if docs:
            self.docs_copy(path, path.name)
        return path


@pytest.fixture
def page(driver: Any, server: VizServer) -> Page:
    return Page(driver, server)
