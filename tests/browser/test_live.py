"""Live mode in real browsers: two Chromium sessions on one ``aatc live``
server (the bench against the embedded dev node, over real Zenoh).

Both see the same drones; one starts the run, hijacks a drone and steers it
with the arrow keys; its path leaves its route; the other session sees it
marked hijacked and by whom; release hands it back to the service, which
flies it on; the run ends with no loss of separation.
"""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import ROOT, Page, new_driver

from aatc.bench.sim import open_bench
from aatc.client.core import Client
from aatc.harness.lockstep import LockstepLink
from aatc.nodes.devnode import DevNode
from aatc.scenario.io import load_scenario
from aatc.viz.live import LiveRun, LiveServer
from aatc.viz.server import VizServer

#: The whole demo scenario runs (at SPEED x real time) inside one test.
TEST_TIMEOUT_S = 240
SPEED = 5.0
UID = "d1"  # flies east along the north of the demo; steered north-west, away from the rest


@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[LiveServer]:
    sc = load_scenario(ROOT / "scenarios" / "demo.json")
    with contextlib.ExitStack() as stack:
        node = stack.enter_context(DevNode.local())
        client = stack.enter_context(Client(node.endpoints))
        run = LiveRun(open_bench(sc, LockstepLink(client, sc)), SPEED)
        srv = LiveServer(run, "127.0.0.1", 0, out_dir=tmp_path / "out")
        srv.start()
        stack.callback(srv.close)
        yield srv


@pytest.fixture
def second_driver(driver: Any) -> Iterator[Any]:
    # ``driver`` first: it skips, saying why, on a machine without Chromium.
    drv = new_driver()
    yield drv
    drv.quit()


def _local(p: list[float], origin: list[float]) -> tuple[float, float]:
    lat0 = math.radians(origin[1])
    return (
        (p[0] - origin[0]) * 111_320.0 * math.cos(lat0),
        (p[1] - origin[1]) * 110_540.0,
    )


def _me(page: Page) -> str:
    return page.wait("window.aatcViz.live && window.aatcViz.live.me")


def test_two_browsers_watch_one_hijack_steer_release_and_nobody_is_hurt(
    driver: Any, second_driver: Any, live_server: LiveServer, tmp_path: Path
) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    a, b = Page(driver, live_server), Page(second_driver, live_server)
    a.open()
    b.open()
    # The page does not connect on load: Connect does.
    for page in (a, b):
        assert "press Connect" in page.d.find_element("id", "live-info").text
        assert page.js("return window.aatcViz.live.ws === undefined")
        page.d.find_element("id", "live-connect").click()
    me_a, me_b = _me(a), _me(b)
    assert me_a != me_b
    # Both see the same drones before the start, in the waiting state.
    uids = a.js("return window.aatcViz.sim.uids")
    assert uids == b.js("return window.aatcViz.sim.uids") and UID in uids
    assert "waiting for Start" in b.d.find_element("id", "live-info").text
    a.screenshot("live-waiting")

    # Anyone may press Start; everyone sees the run go.
    a.d.find_element("id", "live-start").click()
    b.wait("window.aatcViz.live.started && window.aatcViz.sim.T > 6")
    i = uids.index(UID)
    b.wait(f"window.aatcViz.sim.statusOf({i}, window.aatcViz.sim.T - 1) === 'flying'")
    # The same frame holds the same positions in both pages.
    t = a.wait("window.aatcViz.sim.T > 5 && window.aatcViz.sim.times[5]")
    b.wait(f"window.aatcViz.sim.frameAt({t}) < window.aatcViz.sim.T")
    pos = "return window.aatcViz.sim.uids.map((u, i) => window.aatcViz.sim.dronePos(i, 5))"
    assert a.js(pos) == b.js(pos)

    # A selects d1 on the map (a real click) and hijacks it.
    snap = a.js("window.aatcViz.pause(); return window.aatcViz.snapshot()")
    target = next(d for d in snap["drones"] if d["uid"] == UID)
    m = a.d.find_element("id", "map2d")
    size = m.size
    ActionChains(a.d).move_to_element_with_offset(
        m, int(target["x"] - size["width"] / 2), int(target["y"] - size["height"] / 2)
    ).click().perform()
    a.wait(f"window.aatcViz.selected && window.aatcViz.selected.index === {i}")
    a.js("window.aatcViz.play()")  # follow the live frames again
    a.wait("!document.getElementById('hijack').disabled")
    a.d.find_element("id", "hijack").click()
    a.wait(f"window.aatcViz.live.controlled === '{UID}'")
    assert "mine" in a.d.find_element("id", "live-control").get_attribute("class")
    # Steer: north-west, with the arrow keys held down.
    ActionChains(a.d).key_down(Keys.ARROW_UP).key_down(Keys.ARROW_LEFT).perform()
    f0 = b.wait(f"window.aatcViz.live.holders['{UID}'] === '{me_a}' && window.aatcViz.sim.T")

    # B sees it hijacked, and by whom; its path leaves its route.
    b.wait(f"window.aatcViz.sim.statusOf({i}, window.aatcViz.sim.T - 1) === 'hijacked'")
    # Turning round takes a few seconds (2 m/s² at most), and the steering starts when
    # the page's first steer message is flown, not when the hold is granted: wait until
    # the drone flies north-west at full speed, then 12 ticks more (60 m at 5 m/s).
    nw = (
        f"(v => v[0] < -2.0 && v[1] > 2.0 && Math.abs(Math.hypot(v[0], v[1]) - 5.0) < 0.3)"
        f"(window.aatcViz.sim.droneVel({i}, window.aatcViz.sim.T - 1))"
    )
    f_nw = b.wait(f"{nw} && window.aatcViz.sim.T")
    b.wait(f"window.aatcViz.sim.T >= {f_nw + 12}")
    b.js(f"window.aatcViz.select({{kind: 'drone', index: {i}}})")
    details = b.d.find_element("id", "details").text
    assert f"by {me_a}" in details and "hijacked" in details
    assert "by you" in a.d.find_element("id", "details").text
    # Its path leaves its route: the route led east-south-east from where it was taken
    # (round the zone), the drone is now well north-west of that point.  (Not the
    # distance to the route's line: north-west from the route's first leg runs back
    # along that leg, near the line, for the first 100 m.)
    route, p0, p = b.js(
        f"const s = window.aatcViz.sim;"
        f"return [s.routeAt({i}, {f0} - 1), s.dronePos({i}, {f0} - 1), s.dronePos({i}, s.T - 1)]"
    )
    east, north = _local(p, p0)
    assert (north - east) / math.sqrt(2.0) > 30.0, (p0, p, route)
    ahead = _local(route[-1], p0)
    assert ahead[0] > 0.0, route  # the route itself went east from there
    v = b.js(f"return window.aatcViz.sim.droneVel({i}, window.aatcViz.sim.T - 1)")
    assert v[0] < -2.0 and v[1] > 2.0 and abs(math.hypot(*v) - 5.0) < 0.3, v  # NW, full speed
    assert b.js("return window.aatcViz.snapshot().drones[arguments[0]].status", i) == "hijacked"
    a.screenshot("live-hijacked-mine", docs=True)
    b.screenshot("live-hijacked-other", docs=True)
    b.js("window.aatcViz.select(null)")

    # Release: the service has it back, and it flies the service's commands.
    ActionChains(a.d).key_up(Keys.ARROW_UP).key_up(Keys.ARROW_LEFT).perform()
    a.d.find_element("id", "release").click()
    f1 = b.wait(f"!window.aatcViz.live.holders['{UID}'] && window.aatcViz.sim.T")
    assert a.js("return window.aatcViz.live.controlled") is None
    b.wait(f"window.aatcViz.sim.T >= {f1 + 8}")
    cmd, vel = b.js(
        f"const s = window.aatcViz.sim, f = s.T - 1;"
        f"return [s.lastCommand({i}, f - 1), s.droneVel({i}, f)]"
    )
    assert cmd["kind"] == "velocity"
    assert math.dist(cmd["vel"], vel) < 1.5, (cmd, vel)
    assert b.js(f"return window.aatcViz.sim.statusOf({i}, window.aatcViz.sim.T - 1)") != "hijacked"

    # The run ends; both pages say so; nobody lost separation.
    for page in (a, b):
        page.wait("window.aatcViz.live.finished", timeout=TEST_TIMEOUT_S)
    report = b.js("return window.aatcViz.live.report")
    assert report["losses_of_separation"] == 0 and report["drones_dead"] == 0, report
    # The selected drone's whole path: out along its route, away north-west, back.
    a.js(f"window.aatcViz.select({{kind: 'drone', index: {i}}})")
    a.screenshot("live-finished", docs=True)
    # The log the run wrote has the hijack and the service's rogue flag; the
    # drones the service flew never entered a no-fly zone (where the user
    # steered d1 is the user's business).
    log_path = live_server.log_path
    assert log_path is not None and log_path.exists()
    events = json.loads(log_path.read_text())["scenarios"][0]["events"]
    mine = [e["type"] for e in events if e["uid"] == UID]
    assert {"hijack_start", "hijack_end", "rogue"} <= set(mine), mine
    assert not [e for e in events if e["type"] == "nfz_intrusion" and e["uid"] != UID]
    # Save session: the server writes a scenario with d1's hijack as moves
    # (and wrote one at the run's end); both load.
    a.d.find_element("id", "live-save").click()
    saved = a.wait("window.aatcViz.live.saved && window.aatcViz.live.saved.path")
    sessions = sorted(Path(live_server.out_dir or "").glob("session-*.json"))
    assert Path(saved) in sessions, sessions
    for path in sessions:
        sd = {d.uid: d for d in load_scenario(path).drones}
        assert any(act.action == "move" for act in sd[UID].actions)
    errors = [e["message"] for e in b.d.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors

    # That log plays back in `aatc viz`: the hijack shows, and the commands.
    viz = VizServer([log_path.parent], "127.0.0.1", 0)
    viz.start()
    try:
        p = Page(a.d, viz).open()  # a single log opens at once
        p.wait("window.aatcViz.sims.length === 1 && window.aatcViz.sim.T > 10")
        start = next(e for e in events if e["type"] == "hijack_start" and e["uid"] == UID)
        f = p.js(f"return window.aatcViz.sim.frameAt({start['t']}) + 3")
        p.js(f"window.aatcViz.jump({f})")
        shown = p.js("return window.aatcViz.snapshot().drones[arguments[0]].status", i)
        assert shown == "hijacked"
        cmd = p.js(f"return window.aatcViz.sim.lastCommand({i}, {f})")
        assert cmd["kind"] == "velocity" and cmd["frame"] == f
    finally:
        viz.close()

    # The saved session replays: `aatc run` flies it (over its own dev node, as the live
    # run was), d1 takes the hijack's path again, as moves, and the replay opens in the
    # visualiser (the picture in docs/visualiser.md).
    replay_dir = tmp_path / "replay"
    run = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "run", saved, "--out", str(replay_dir), "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    replay = json.loads((replay_dir / "events.json").read_text())["scenarios"][0]
    live = json.loads(log_path.read_text())["scenarios"][0]
    end = next(e for e in events if e["type"] == "hijack_end" and e["uid"] == UID)
    live_at = {fr["t"]: fr["drones"][i] for fr in live["frames"]}
    origin = live["frames"][0]["drones"][i]
    gaps = [
        math.dist(_local(fr["drones"][i], origin), _local(live_at[fr["t"]], origin))
        for fr in replay["frames"]
        if start["t"] <= fr["t"] <= end["t"] and fr["t"] in live_at
    ]
    assert len(gaps) >= 5 and max(gaps) < 1.0, gaps
    moved = [e["type"] for e in replay["events"] if e["uid"] == UID]
    assert "move_start" in moved and "hijack_start" not in moved, moved
    viz = VizServer([replay_dir], "127.0.0.1", 0)
    viz.start()
    try:
        p = Page(a.d, viz).open()
        p.wait("window.aatcViz.sims.length === 1 && window.aatcViz.sim.T > 10")
        p.js("window.aatcViz.pause(); window.aatcViz.jump(window.aatcViz.sim.T - 1)")
        p.js(f"window.aatcViz.select({{kind: 'drone', index: {i}}})")
        p.screenshot("live-session-replayed", docs=True)
        errors = [e["message"] for e in a.d.get_log("browser") if e["level"] == "SEVERE"]
        assert not errors, errors
    finally:
        viz.close()
