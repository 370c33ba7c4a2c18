"""``aatc bench viz`` (formerly ``viz-bench``): how fast the visualiser loads and plays a large log.

Builds a synthetic log of N drones over T ticks (``aatc.viz.synthetic``),
writes it in the compact companion format, serves it with ``aatc viz``'s own
server on a free loopback port, and drives a headless Chromium
(``aatc.viz.browser``): each run reloads the page, picks the log from the
list, and reads the page's own load timings (``window.aatcViz.loadTimes``:
fetch, decode, total); then it plays at 10x from the middle until 30 frames
are drawn and reads the gaps between frames and the draw times.  It prints
every run and the medians (``docs/benchmarks.md`` has the figures).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["run_bench"]

#: Frames drawn per run's playback measurement.
PLAY_FRAMES = 30
WAIT_S = 120.0


def run_bench(drones: int, ticks: int, runs: int, out: Any = None) -> dict[str, Any]:
    """Time ``runs`` loads and the playback; the per-run figures and their medians."""
    from aatc.viz.browser import BrowserUnavailableError, open_chromium
    from aatc.viz.compact import encode_compact
    from aatc.viz.server import VizServer, install_hint, missing_libraries
    from aatc.viz.synthetic import big_log

    def say(line: str) -> None:
        if out is not None:
            print(line, file=out, flush=True)

    missing = missing_libraries()
    if missing:
        raise BrowserUnavailableError("needs the JavaScript libraries: " + install_hint(missing))
    with tempfile.TemporaryDirectory(prefix="aatc-viz-bench-") as tmp:
        log_path = Path(tmp) / "events.aatcviz"
        t0 = time.perf_counter()
        data = encode_compact([big_log(drones, ticks)])
        log_path.write_bytes(data)
        say(
            f"log: {drones:,} drones x {ticks:,} ticks, {len(data) / 1e6:.1f} MB compact, "
            f"built in {time.perf_counter() - t0:.1f} s"
        )
        server = VizServer([Path(tmp)], "127.0.0.1", 0)
        server.start()
        driver = open_chromium(WAIT_S)
        try:
            page = _Page(driver, server.url)
            log_id = next(e.id for e in server.logs() if e.path == log_path.resolve())
            loads = []
            for k in range(runs):
                times = page.load(log_id)
                loads.append(times)
                say(
                    f"run {k + 1}: load {times['totalMs']:.0f} ms "
                    f"(fetch {times.get('fetchMs', float('nan')):.0f} ms, "
                    f"parse {times.get('parseMs', float('nan')):.0f} ms)"
                )
            gaps, renders = page.play()
        finally:
            driver.quit()
            server.close()
    result = {
        "drones": drones,
        "ticks": ticks,
        "log_mb": round(len(data) / 1e6, 2),
        "loads": loads,
        "load_total_ms_median": statistics.median(t["totalMs"] for t in loads),
        "frame_gap_ms_median": statistics.median(gaps),
        "render_ms_median": statistics.median(renders),
    }
    say(
        f"median of {runs}: load {result['load_total_ms_median']:.0f} ms; playback at 10x: "
        f"{result['frame_gap_ms_median']:.0f} ms between frames "
        f"({1000 / result['frame_gap_ms_median']:.1f} frames/s), "
        f"{result['render_ms_median']:.1f} ms to draw one"
    )
    return result


class _Page:
    """The visualiser page, with the few waits the benchmark needs (page state, never sleeps)."""

    def __init__(self, driver: Any, url: str) -> None:
        self.d = driver
        self.url = url

    def js(self, script: str) -> Any:
        return self.d.execute_script(script)

    def wait(self, condition: str) -> Any:
        end = time.monotonic() + WAIT_S
        while True:
            value = self.js(f"return ({condition});")
            if value:
                return value
            if time.monotonic() > end:
                raise RuntimeError(f"viz-bench: the page never reached {condition}")
            time.sleep(0.02)

    def load(self, log_id: str) -> dict[str, float]:
        self.d.get(self.url)
        self.wait("window.aatcViz && window.aatcViz.ready === true")
        # The list of the server's logs arrives after the page is ready.
        self.wait(f"document.querySelector('#log-select option[value=\"{log_id}\"]')")
        self.js("window.aatcViz.loadTimes = null; window.aatcViz.lastError = null;")
        # Dispatched by hand: with one log on the list its option is already selected,
        # and picking it again would fire no change event.
        self.js(
            "const s = document.getElementById('log-select');"
            f"s.value = '{log_id}'; s.dispatchEvent(new Event('change'));"
        )
        self.wait(
            "!window.aatcViz.loading && (window.aatcViz.loadTimes || window.aatcViz.lastError)"
        )
        error = self.js("return window.aatcViz.lastError")
        if error:
            raise RuntimeError(f"viz-bench: the page could not load the log: {error}")
        return dict(self.js("return window.aatcViz.loadTimes"))

    def play(self) -> tuple[list[float], list[float]]:
        from selenium.webdriver.support.ui import Select

        self.js("window.aatcViz.jump(Math.floor(window.aatcViz.sim.T / 2));")
        self.js("window.aatcViz.renderTimes = []; window.aatcViz.frameIntervals = [];")
        Select(self.d.find_element("id", "speed")).select_by_value("10")
        self.d.find_element("id", "play").click()
        self.wait(f"window.aatcViz.frameIntervals.length >= {PLAY_FRAMES}")
        self.js("window.aatcViz.pause()")
        return (
            list(self.js("return window.aatcViz.frameIntervals")),
            list(self.js("return window.aatcViz.renderTimes")),
        )
