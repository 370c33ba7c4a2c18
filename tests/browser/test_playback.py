"""The visualiser in a real browser: logs, simulations, playback, the 2D and
3D views, events, details, bad logs, and the scale of a 1,000-drone log.

Positions are read from what the 2D view drew (``aatcViz.snapshot()``) and
compared with ``events.json`` itself, so the whole chain (compact writer,
server, loader, model, view) is under test.
"""

from __future__ import annotations

import json
import re
import urllib.request
from pathlib import Path
from typing import Any

from conftest import SCENARIOS, Page

from aatc.viz.server import VizServer


def _sim_index(log: dict[str, Any], prefix: str) -> int:
    return next(k for k, s in enumerate(log["scenarios"]) if s["name"].startswith(prefix))


def _assert_matches_frame(snap: dict[str, Any], sc: dict[str, Any], tick: int) -> None:
    frame = sc["frames"][tick]
    assert snap["t"] == frame["t"]
    assert [d["uid"] for d in snap["drones"]] == [d["uid"] for d in sc["drones"]]
    for shown, row, code in zip(snap["drones"], frame["drones"], frame["state"], strict=True):
        # The compact log keeps float32 offsets from the origin: millimetres.
        assert abs(shown["lng"] - row[0]) < 1e-6, (shown, row)
        assert abs(shown["lat"] - row[1]) < 1e-6, (shown, row)
        assert abs(shown["alt"] - row[2]) < 1e-3, (shown, row)
        base = sc["state_names"][code]
        # The display state refines "flying" into rogue / silent.
        assert shown["status"] == base or (
            base == "flying" and shown["status"] in ("rogue", "silent")
        )


def test_load_log_lists_its_simulations(page: Page, suite_dir: Path, suite_log: dict) -> None:
    page.open()
    page.load(suite_dir / "events.json")
    names = page.js(
        "return [...document.querySelectorAll('#sim-list li')].map(li => li.textContent)"
    )
    assert len(names) == len(suite_log["scenarios"])
    for shown, sc in zip(names, suite_log["scenarios"], strict=True):
        assert shown.startswith(sc["name"])
        assert f"{len(sc['drones'])} drones" in shown
    assert page.js("return window.aatcViz.sim.name") == suite_log["scenarios"][0]["name"]
    # Served as the compact companion, which is what makes big logs fast.
    assert page.js("return window.aatcViz.loadTimes.bytes") == (
        (suite_dir / "events.aatcviz").stat().st_size
    )
    assert page.message() == ""
    # Playback, not live: no live bar, no live controls.
    assert not page.d.find_element("id", "live-bar").is_displayed()
    assert not page.d.find_element("id", "live-control").is_displayed()
    page.show_sim(_sim_index(suite_log, "Demo"))
    page.screenshot("overview-demo", docs=True)
    # OpenStreetMap tiles are an option (offline here: they just fail to load).
    page.d.find_element("id", "tiles").click()
    assert page.js("return !!window.aatcViz.views[0].tiles._map")
    page.d.find_element("id", "tiles").click()
    assert page.js("return !window.aatcViz.views[0].tiles._map")


def test_every_simulation_of_the_suite_plays(page: Page, suite_dir: Path, suite_log: dict) -> None:
    page.d.get_log("browser")  # drop what earlier tests left (e.g. offline tile requests)
    # Both encodings: the compact log the server prefers, and the JSON log.
    for query in ("", "?format=json"):
        page.open(query)
        page.load(suite_dir / "events.json")
        assert page.message() == ""
        for k, sc in enumerate(suite_log["scenarios"]):
            page.show_sim(k)
            last = len(sc["frames"]) - 1
            ticks = [0, 1, last // 2, last]
            snaps = page.js(
                "return arguments[0].map(t => { window.aatcViz.jump(t); "
                "return window.aatcViz.snapshot(); });",
                ticks,
            )
            for tick, snap in zip(ticks, snaps, strict=True):
                _assert_matches_frame(snap, sc, tick)
    errors = [e["message"] for e in page.d.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors


def test_play_to_a_tick_shows_the_logged_positions(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    page.open()
    page.load(suite_dir / "events.json")
    k = _sim_index(suite_log, "Manned crossing")
    page.show_sim(k)
    page.choose("speed", "30")
    page.d.find_element("id", "play").click()
    page.wait("window.aatcViz.ft >= 110")
    page.d.find_element("id", "play").click()  # pause: stops on a whole tick
    page.wait("!window.aatcViz.playing")
    snap = page.js("return window.aatcViz.snapshot()")
    tick = round(snap["ft"])
    assert snap["ft"] == tick >= 110
    _assert_matches_frame(snap, suite_log["scenarios"][k], tick)
    assert f"tick {tick}" in page.d.find_element("id", "clock").text
    # The manned aircraft is drawn where the log has it.  On a busy machine the pause can
    # land after the helicopter has left the scene: then look at the last tick it is in.
    frames = suite_log["scenarios"][k]["frames"]
    seen = [t for t, f in enumerate(frames) if f["manned"][0] is not None]
    assert seen, "the log has no tick with the helicopter in the scene"
    if frames[tick]["manned"][0] is None:
        tick = max(t for t in seen if t <= tick) if seen[0] <= tick else seen[0]
        page.js(f"window.aatcViz.jump({tick})")
    heli = frames[tick]["manned"][0]
    shown = page.js(f"return window.aatcViz.sim.mannedAt(0, {tick})")
    assert abs(shown[0] - heli[0]) < 1e-6 and abs(shown[1] - heli[1]) < 1e-6
    page.screenshot("manned-crossing", docs=True)
    page.docs_copy(
        next(suite_dir.glob("summary-*-manned-crossing-*.png")), "summary-manned-crossing.png"
    )

    # Scrub: a click half way along the timeline goes half way through the run.
    from selenium.webdriver.common.action_chains import ActionChains

    scrub = page.d.find_element("id", "scrub")
    ActionChains(page.d).move_to_element(scrub).click().perform()
    page.wait("!window.aatcViz.playing")
    half = (len(suite_log["scenarios"][k]["frames"]) - 1) / 2
    assert abs(page.js("return window.aatcViz.ft") - half) <= 0.03 * half + 1
    page.js(f"window.aatcViz.jump({tick})")

    # Step forward and back, tick by tick.
    page.d.find_element("id", "step-fwd").click()
    _assert_matches_frame(
        page.js("return window.aatcViz.snapshot()"), suite_log["scenarios"][k], tick + 1
    )
    page.d.find_element("id", "step-back").click()
    page.d.find_element("id", "step-back").click()
    _assert_matches_frame(
        page.js("return window.aatcViz.snapshot()"), suite_log["scenarios"][k], tick - 1
    )


def test_click_a_drone_for_details_double_click_to_follow(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    page.open()
    page.load(suite_dir / "events.json")
    k = _sim_index(suite_log, "Demo")
    page.show_sim(k)
    sc = suite_log["scenarios"][k]
    page.js("window.aatcViz.jump(40)")
    snap = page.js("return window.aatcViz.snapshot()")
    target = snap["drones"][1]
    m = page.d.find_element("id", "map2d")
    size = m.size
    # Selenium offsets are from the element's centre.
    dx, dy = target["x"] - size["width"] / 2, target["y"] - size["height"] / 2
    ActionChains(page.d).move_to_element_with_offset(m, int(dx), int(dy)).click().perform()
    page.wait("window.aatcViz.selected && window.aatcViz.selected.kind === 'drone'")
    details = page.d.find_element("id", "details").text
    assert target["uid"] in details
    row = sc["frames"][40]["drones"][1]
    assert f"{row[0]:.6f}" in details and f"{row[1]:.6f}" in details
    assert "next waypoint" in details and "kJ" in details
    ActionChains(page.d).move_to_element_with_offset(m, int(dx), int(dy)).double_click().perform()
    page.wait("window.aatcViz.follow && window.aatcViz.follow.index === 1")
    page.js("window.aatcViz.jump(70)")
    # Following keeps the drone in the middle of the map.
    after = page.js("return window.aatcViz.snapshot()")["drones"][1]
    assert abs(after["x"] - size["width"] / 2) < 3 and abs(after["y"] - size["height"] / 2) < 3
    page.screenshot("details-follow", docs=True)


def test_clicking_an_event_jumps_the_timeline(page: Page, suite_dir: Path, suite_log: dict) -> None:
    page.open()
    page.load(suite_dir / "events.json")
    k = _sim_index(suite_log, "Rogue drone")
    page.show_sim(k)
    events = suite_log["scenarios"][k]["events"]
    idx, rogue = next((i, e) for i, e in enumerate(events) if e["type"] == "rogue")
    item = page.d.find_element("css selector", f'#event-list li[data-index="{idx}"]')
    assert item.text.split()[2:4] == ["rogue", rogue["uid"]]
    item.click()
    page.wait("!window.aatcViz.playing")
    frames = suite_log["scenarios"][k]["frames"]
    tick = next(i for i, f in enumerate(frames) if f["t"] >= rogue["t"])
    assert page.js("return window.aatcViz.ft") == tick
    assert page.d.find_element("id", "scrub").get_attribute("value") == str(tick)
    assert f"tick {tick}" in page.d.find_element("id", "clock").text
    assert "rogue" in page.d.find_element("id", "details").text
    _assert_matches_frame(
        page.js("return window.aatcViz.snapshot()"), suite_log["scenarios"][k], tick
    )
    # The scripted rogue flight shows as "rogue" on the drone while it lasts.
    uid = rogue["uid"]
    status = page.js(
        "return window.aatcViz.snapshot().drones.find(d => d.uid === arguments[0]).status", uid
    )
    assert status == "rogue"
    page.screenshot("rogue-event", docs=True)


def test_3d_view_draws_the_same_moment(page: Page, suite_dir: Path, suite_log: dict) -> None:
    page.open()
    page.load(suite_dir / "events.json")
    k = _sim_index(suite_log, "Demo")
    page.show_sim(k)
    page.js("window.aatcViz.jump(45)")
    view = page.js(
        "const v = window.aatcViz.views.find(v => v.kind === '3d');"
        "return v && {n: v.dronePos.length / 3, pos: Array.from(v.dronePos.slice(0, 3))};"
    )
    assert view, "the 3D view did not start (WebGL?)"
    sc = suite_log["scenarios"][k]
    assert view["n"] == len(sc["drones"])
    # Scene x/z are local metres east/south of the origin, y the altitude.
    row = sc["frames"][45]["drones"][0]
    assert abs(view["pos"][1] - row[2]) < 1e-3
    # The WebGL canvas holds a picture, not a blank clear colour.  Polled: on a
    # loaded machine the software rasteriser may not have a frame ready the
    # first time it is asked (the canvas can still be resizing).
    distinct = page.wait(
        # Drawn and read in one task: WebGL keeps no picture between tasks.
        "(() => { window.aatcViz.views.find(v => v.kind === '3d').render(window.aatcViz.ft);"
        "const c = document.getElementById('canvas3d'); const g = document.createElement('canvas');"
        "g.width = 64; g.height = 64; const x = g.getContext('2d'); x.drawImage(c, 0, 0, 64, 64);"
        "const d = x.getImageData(0, 0, 64, 64).data; const s = new Set();"
        "for (let i = 0; i < d.length; i += 4) s.add(d[i] << 16 | d[i+1] << 8 | d[i+2]);"
        "return s.size > 20 ? s.size : 0; })()"
    )
    assert distinct > 20
    page.choose("view-mode", "3d")
    page.screenshot("view-3d", docs=True)
    page.choose("view-mode", "2d")
    page.screenshot("view-2d", docs=True)


def test_the_3d_view_draws_each_zone_over_its_altitude_band(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    """A zone with ``lowerM``/``upperM`` (the real London airspace: surface to 1,100 ft
    and more) is a prism over that band, not from the ground to the sky."""
    page.open()
    page.load(suite_dir / "events.json")
    k = _sim_index(suite_log, "London: 200 deliveries")
    page.show_sim(k)
    page.choose("view-mode", "3d")
    drawn = page.wait(
        "(() => { const v = window.aatcViz.views.find(v => v.kind === '3d');"
        "if (!v || !v.nfzMeshes || !v.nfzMeshes.length) return null;"
        "return v.nfzMeshes.map(m => { m.geometry.computeBoundingBox();"
        "const b = m.geometry.boundingBox; return [b.min.y, b.max.y]; }); })()"
    )
    zones = suite_log["scenarios"][k]["scenario"]["noFlyZones"]
    bands = [(z["properties"]["lowerM"], z["properties"]["upperM"]) for z in zones]
    assert len(drawn) == len(bands)
    for (lo, hi), (want_lo, want_hi) in zip(drawn, bands, strict=True):
        assert abs(lo - want_lo) < 0.01 and abs(hi - want_hi) < 0.01, (drawn, bands)
    page.choose("view-mode", "2d")


def test_a_log_picked_from_disk_plays_the_same(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    # The file picker reads the JSON log itself (not the compact companion).
    page.open()
    page.js("window.aatcViz.loadTimes = null;")
    page.d.find_element("id", "file-input").send_keys(str(suite_dir / "events.json"))
    page.wait("window.aatcViz.loadTimes && !window.aatcViz.loading")
    assert page.js("return window.aatcViz.sims.length") == len(suite_log["scenarios"])
    k = _sim_index(suite_log, "Rogue drone")
    page.show_sim(k)
    page.js("window.aatcViz.jump(50)")
    _assert_matches_frame(
        page.js("return window.aatcViz.snapshot()"), suite_log["scenarios"][k], 50
    )


def test_bad_logs_say_what_is_wrong_and_the_server_keeps_serving(
    page: Page, server: VizServer, bad_dir: Path, suite_dir: Path
) -> None:
    page.open()
    expected = {
        "truncated": "truncated",
        "wrong_version": "version 99",
        "foreign": "not an AATC event log",
        "truncated_compact": "truncated compact log",
    }
    for name, phrase in expected.items():
        path = next((bad_dir / name).iterdir())
        page.load(path)
        msg = page.message()
        assert phrase in msg, (name, msg)
        if name == "foreign":
            page.screenshot("bad-log", docs=True)
        # The server still answers.
        with urllib.request.urlopen(server.url + "api/logs", timeout=5) as res:
            assert res.status == 200 and json.load(res)["logs"]
    # And a good log still opens afterwards, clearing the message.
    page.load(suite_dir / "events.json")
    assert page.message() == ""
    assert page.js("return window.aatcViz.sims.length") == len(SCENARIOS)


def test_a_thousand_drones_over_a_thousand_ticks_load_and_play(page: Page, big_dir: Path) -> None:
    page.open()
    page.load(big_dir / "events.aatcviz")
    assert page.message() == ""
    times = page.js("return window.aatcViz.loadTimes")
    assert page.js("return [window.aatcViz.sim.N, window.aatcViz.sim.T]") == [1000, 1000]
    # Speed is a benchmark figure (docs/benchmarks.md), not a test assertion:
    # this machine is shared.  The test checks the load is complete and timed.
    print("1000 x 1000 load:", times)
    assert times["totalMs"] > 0, times
    page.js("window.aatcViz.jump(500); window.aatcViz.renderTimes = [];")
    page.js("window.aatcViz.frameIntervals = [];")
    page.choose("speed", "10")
    page.d.find_element("id", "play").click()
    # Wait on frames actually drawn, not on a fixed time (a busy machine draws fewer).
    page.wait("window.aatcViz.frameIntervals.length >= 30")
    # Pausing from script: a WebDriver click on a busy page costs seconds.
    page.js("window.aatcViz.pause()")
    gaps = sorted(page.js("return window.aatcViz.frameIntervals"))
    renders = sorted(page.js("return window.aatcViz.renderTimes"))
    assert len(gaps) >= 10, gaps
    gap, render = gaps[len(gaps) // 2], renders[len(renders) // 2]
    print(f"1000 x 1000 playback: median {gap:.0f} ms between frames, {render:.1f} ms to draw")
    # Playing moved the timeline on from where it was put.
    assert page.js("return window.aatcViz.ft") > 500
    page.screenshot("scale-1000-drones", docs=True)


def test_missing_libraries_are_named_with_the_apt_get_line(
    page: Page, suite_dir: Path, tmp_path: Path
) -> None:
    bare = VizServer([suite_dir], "127.0.0.1", 0, js_root=tmp_path)
    bare.start()
    try:
        page.d.get(bare.url)
        page.wait("window.aatcViz && window.aatcViz.ready === true")
        assert "apt-get install libjs-leaflet libjs-three" in page.message()
        panes = page.js(
            "return [...document.querySelectorAll('.view .unavailable')].map(e => e.textContent)"
        )
        assert len(panes) == 2 and "apt-get install libjs-leaflet" in panes[0]
        # The rest of the page still works: the simulations are listed.
        page.wait("window.aatcViz.sims.length > 0")
        page.screenshot("missing-libraries")
    finally:
        bare.close()


def test_details_show_the_last_command_and_the_map_the_current_route(
    page: Page, suite_dir: Path, suite_log: dict
) -> None:
    page.open()
    page.load(suite_dir / "events.json")
    # A simulation with a replan whose route the log carries (in-process runs).
    k, ev = next(
        (k, e)
        for k, sc in enumerate(suite_log["scenarios"])
        for e in sc["events"]
        if e["type"] == "replan" and e.get("route")
    )
    sc = suite_log["scenarios"][k]
    page.show_sim(k)
    i = [d["uid"] for d in sc["drones"]].index(ev["uid"])
    frame = next(f for f, fr in enumerate(sc["frames"]) if fr["t"] >= ev["t"])
    before, after = page.js(
        "const s = window.aatcViz.sim; return [s.routeAt(arguments[0], arguments[1] - 1),"
        " s.routeAt(arguments[0], arguments[1])];",
        i,
        frame,
    )
    assert before == sc["drones"][i]["route"] and after == ev["route"] != before
    # The details panel: the command the drone heard at that tick.
    page.js(f"window.aatcViz.jump({frame}); window.aatcViz.select({{kind: 'drone', index: {i}}})")
    text = page.d.find_element("id", "details").text
    names = sc["command_kinds"]
    last = next(
        f for f in range(frame, -1, -1) if sc["frames"][f]["cmd_kind"][i] >= 0
    )  # the latest tick at or before this one with a command
    kind = sc["frames"][last]["cmd_kind"][i]
    assert f"last command {names[kind]}" in text.replace("\n", " ")
    if names[kind] == "velocity":
        shown = re.search(r"velocity \((-?\d+\.\d), (-?\d+\.\d),", text)
        assert shown, text
        logged = sc["frames"][last]["cmd_vel"][i]
        # One decimal shown, from centimetres per second in the compact log.
        assert abs(float(shown[1]) - logged[0]) <= 0.06 and abs(float(shown[2]) - logged[1]) <= 0.06
    assert "replanned" in text
    page.screenshot("replanned-route")
