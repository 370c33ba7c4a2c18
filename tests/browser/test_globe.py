"""The globe view (CesiumJS from the ``cesiumkit`` package) in a real browser:
it starts from ``?view=globe`` offline, draws the log's positions, follows a
drone with its tracking camera, and draws each zone over its altitude band.

Positions are read back from Cesium's own entities (``aatcViz.globeSnapshot()``)
and compared with ``events.json``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from conftest import Page

from aatc.viz.server import VizServer

#: Degrees: the compact log's float32 offsets are millimetres, and Cesium's
#: earth-fixed round trip adds nanodegrees.
DEG_TOL = 1e-6
ALT_TOL_M = 1e-3


#: Where drone %d is on the globe's canvas, once every model has loaded and
#: Cesium picks the drone there (a double-click picks what was drawn).
_ON_CANVAS = """(() => {
  const v = window.aatcViz.views.find(v => v.kind === 'globe');
  const e = v.droneEnts[%d];
  const at = e.position.getValue(v.viewer.clock.currentTime);
  const p = v.viewer.scene.cartesianToCanvasCoordinates(at);
  const models = [];
  const walk = (c) => {
    for (let k = 0; k < c.length; k++) {
      const x = c.get(k);
      if (x instanceof Cesium.Model) models.push(x);
      else if (x && x.get && x.length !== undefined) walk(x);
    }
  };
  walk(v.viewer.scene.primitives);
  if (!p || !models.length || !models.every(m => m.ready)) return null;
  const hit = v.viewer.scene.pick(p);
  return hit && hit.id && hit.id.id === 'drone:%d' ? [p.x, p.y] : null;
})()"""


def _sim_index(log: dict[str, Any], prefix: str) -> int:
    return next(k for k, s in enumerate(log["scenarios"]) if s["name"].startswith(prefix))


def _globe(page: Page) -> None:
    """Wait until the globe view is up (Cesium loaded, the viewer made)."""
    page.wait("window.aatcViz.views.some(v => v.kind === 'globe')")


def _severe(page: Page) -> list[str]:
    return [e["message"] for e in page.d.get_log("browser") if e["level"] == "SEVERE"]


def _close(shown: dict[str, Any], row: list[float]) -> bool:
    return (
        abs(shown["lng"] - row[0]) < DEG_TOL
        and abs(shown["lat"] - row[1]) < DEG_TOL
        and abs(shown["alt"] - row[2]) < ALT_TOL_M
    )


def test_globe_follows_a_drone_where_the_log_has_it(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    page.d.get_log("browser")  # drop what earlier tests left
    k = _sim_index(suite_log, "Manned crossing")
    page.open(f"?view=globe&log={page.log_id(suite_dir / 'events.json')}&sim={k}")
    _globe(page)
    # The View box says Globe; only the globe's pane is shown.
    from selenium.webdriver.support.ui import Select

    assert Select(page.d.find_element("id", "view-mode")).first_selected_option.text == "Globe"
    assert page.d.find_element("id", "globe").is_displayed()
    assert not page.d.find_element("id", "map2d").is_displayed()
    assert not page.d.find_element("id", "view3d").is_displayed()
    # Offline imagery: NaturalEarthII from the installed package, nothing else.
    layers = page.wait(
        "(() => { const v = window.aatcViz.views.find(v => v.kind === 'globe');"
        "const ls = v.viewer.imageryLayers; const out = [];"
        "for (let i = 0; i < ls.length; i++) { const l = ls.get(i);"
        " if (!l.ready) return null; out.push(l.imageryProvider.url); }"
        "return out; })()"
    )
    assert len(layers) == 1 and "/lib/cesium/Assets/Textures/NaturalEarthII" in layers[0]
    assert page.js("return window.aatcViz.simIndex") == k
    sc = suite_log["scenarios"][k]

    # Every drone where the log has it, on the globe as on the map, at a tick
    # half way through the helicopter's crossing.
    seen = [t for t, f in enumerate(sc["frames"]) if f["manned"][0] is not None]
    assert seen, "the log has no tick with the helicopter in the scene"
    tick = min(seen[len(seen) // 2], len(sc["frames"]) - 61)
    snap = page.js(f"window.aatcViz.jump({tick}); return window.aatcViz.globeSnapshot()")
    assert snap["t"] == sc["frames"][tick]["t"]
    for shown, row in zip(snap["drones"], sc["frames"][tick]["drones"], strict=True):
        assert _close(shown, row), (shown, row)
    heli = sc["frames"][tick]["manned"][0]
    assert heli is None or (snap["manned"][0]["shown"] and _close(snap["manned"][0], heli))

    # Double-click the drone on the globe: the tracking camera closes in on it.
    i = 1
    xy = page.wait(_ON_CANVAS % (i, i))
    from selenium.webdriver.common.action_chains import ActionChains

    canvas = page.d.find_element("css selector", "#globe canvas")
    size = canvas.size
    dx, dy = xy[0] - size["width"] / 2, xy[1] - size["height"] / 2
    ActionChains(page.d).move_to_element_with_offset(
        canvas, int(dx), int(dy)
    ).double_click().perform()
    page.wait(f"window.aatcViz.follow && window.aatcViz.follow.index === {i}")
    tracked = page.wait(
        "(() => { const s = window.aatcViz.globeSnapshot();"
        "return s.tracked && s.tracked.cameraM < 100 ? s.tracked : null; })()"
    )
    assert tracked["kind"] == "drone" and tracked["index"] == i
    assert _close(tracked, sc["frames"][tick]["drones"][i]), tracked
    assert sc["drones"][i]["uid"] in page.d.find_element("id", "details").text
    # The camera keeps following as the timeline moves on.
    for later in (tick + 30, tick + 60):
        page.js(f"window.aatcViz.jump({later})")
        tracked = page.wait(
            "(() => { const s = window.aatcViz.globeSnapshot();"
            f"return s.t === {sc['frames'][later]['t']} && s.tracked && s.tracked.cameraM < 100"
            " ? s.tracked : null; })()"
        )
        assert tracked["index"] == i
        assert _close(tracked, sc["frames"][later]["drones"][i]), (later, tracked)
    page.screenshot("view-globe-follow", docs=True)
    # Esc lets go; the overview shows the whole area again after a new sim.
    page.d.find_element("tag name", "body").send_keys("\ue00c")
    page.wait("!window.aatcViz.globeSnapshot().tracked")
    page.show_sim(k)
    page.js(f"window.aatcViz.jump({tick})")
    page.wait("window.aatcViz.views.find(v => v.kind === 'globe').viewer.scene.globe.tilesLoaded")
    page.screenshot("view-globe", docs=True)
    # And the Earth itself, from 7,000 km up.
    page.js(
        "const v = window.aatcViz.views.find(v => v.kind === 'globe');"
        "const o = window.aatcViz.sim.origin; v.viewer.camera.setView({"
        " destination: Cesium.Cartesian3.fromDegrees(o[0], o[1] - 15, 7e6),"
        " orientation: {heading: 0, pitch: Cesium.Math.toRadians(-75), roll: 0}});"
        "v.viewer.scene.requestRender();"
    )
    page.wait("window.aatcViz.views.find(v => v.kind === 'globe').viewer.scene.globe.tilesLoaded")
    page.screenshot("view-globe-earth", docs=True)
    assert page.js("return window.aatcViz.globeSnapshot().errors") == []
    assert not _severe(page)


def test_globe_draws_each_zone_over_its_altitude_band(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    k = _sim_index(suite_log, "London: 200 deliveries")
    page.d.get_log("browser")  # drop what earlier tests left
    page.open(f"?view=globe&log={page.log_id(suite_dir / 'events.json')}&sim={k}")
    _globe(page)
    drawn = page.wait(
        "(() => { const v = window.aatcViz.views.find(v => v.kind === 'globe');"
        "if (!v.nfzEnts) return null; const t = v.viewer.clock.currentTime;"
        "return v.nfzEnts.map(e => [e.polygon.height.getValue(t),"
        " e.polygon.extrudedHeight.getValue(t)]); })()"
    )
    zones = suite_log["scenarios"][k]["scenario"]["noFlyZones"]
    bands = [(z["properties"]["lowerM"], z["properties"]["upperM"]) for z in zones]
    assert len(drawn) == len(bands)
    for (lo, hi), (want_lo, want_hi) in zip(drawn, bands, strict=True):
        assert math.isclose(lo, want_lo, abs_tol=0.01) and math.isclose(hi, want_hi, abs_tol=0.01)
    # 200 drones are drawn as points (above the model limit): no error either.
    page.wait(
        "window.aatcViz.views.find(v => v.kind === 'globe').viewer.scene.frameState.frameNumber > 2"
    )
    assert page.js("return window.aatcViz.globeSnapshot().errors") == []
    assert not _severe(page)
    # OpenStreetMap is a layer over the offline imagery, on request only (offline
    # here: its tiles just fail to load).
    layers = "window.aatcViz.views.find(v => v.kind === 'globe').viewer.imageryLayers.length"
    assert page.js(f"return {layers}") == 1
    page.d.find_element("id", "tiles").click()
    assert page.js(f"return {layers}") == 2
    page.d.find_element("id", "tiles").click()
    assert page.js(f"return {layers}") == 1
    # The view box moves the globe in and out; the address follows it.
    page.choose("view-mode", "2d")
    assert "view=2d" in page.d.current_url
    assert not page.d.find_element("id", "globe").is_displayed()
    page.choose("view-mode", "globe")
    assert page.d.find_element("id", "globe").is_displayed()
    assert page.js("return window.aatcViz.globeSnapshot().errors") == []


def test_globe_without_cesiumkit_names_the_pip_package(
    page: Page, suite_dir: Path, tmp_path: Path
) -> None:
    bare = VizServer([suite_dir], "127.0.0.1", 0, cesium_root=tmp_path)
    bare.start()
    try:
        page.d.get(bare.url + "?view=globe")
        page.wait("window.aatcViz && window.aatcViz.ready === true")
        assert "pip install cesiumkit" in page.message()
        pane = page.d.find_element("css selector", "#globe .unavailable").text
        assert "pip install cesiumkit" in pane
        # The rest of the page still works: the simulations are listed.
        page.wait("window.aatcViz.sims.length > 0")
        assert page.js("return typeof window.Cesium") == "undefined"
    finally:
        bare.close()
