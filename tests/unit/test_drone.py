"""The drone model (aatc.drone): limits, motion, link loss, closest approach, energy;
the page's copy of its numbers; and that no second copy of it creeps back in."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from aatc import constants
from aatc.drone import (
    MODEL,
    clip_norm,
    clip_speed,
    closest_approach,
    dead_reckon,
    link_loss_target,
    nearest_on_segments,
    power_w,
    step,
    track_velocity,
)
from aatc.viz.server import DRONE_MODEL_PATH, Site, VizServer, route

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "services" / "aatc"
MODEL_JS = PACKAGE / "viz" / "static" / "js" / "model.js"


# --- limits --------------------------------------------------------------------


def test_the_limits_are_the_physical_constants() -> None:
    assert MODEL.max_speed_mps == constants.MAX_SPEED_MPS
    assert MODEL.max_accel_mps2 == constants.MAX_ACCEL_MPS2
    assert MODEL.radius_m == constants.DRONE_RADIUS_M
    assert MODEL.link_loss_hold_s == constants.LINK_LOSS_HOLD_S


def test_clip_keeps_direction_and_caps_the_norm_of_every_row() -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(scale=6.0, size=(5000, 3))
    out = clip_norm(v, 5.0)
    norm, got = np.linalg.norm(v, axis=1), np.linalg.norm(out, axis=1)
    assert np.allclose(got, np.minimum(norm, 5.0))
    # Same direction: parallel and pointing the same way.
    assert np.allclose(np.cross(v, out), 0.0, atol=1e-9)
    assert (np.einsum("ij,ij->i", v, out) > 0).all()
    # Rows within the limit are returned as they were, bit for bit.
    inside = norm <= 5.0
    assert 0 < inside.sum() < len(v) and (out[inside] == v[inside]).all()


def test_clip_takes_one_limit_per_row_and_leaves_zero_alone() -> None:
    v = np.array([[3.0, 4.0, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    out = clip_norm(v, np.array([1.0, 10.0, 1.0]))
    assert np.allclose(out, [[0.6, 0.8, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    # One vector (no row axis) works too: the bench's external steering.
    assert np.allclose(clip_speed(np.array([0.0, 10.0, 0.0])), [0.0, MODEL.max_speed_mps, 0.0])


def test_step_holds_the_limits_for_random_demands() -> None:
    rng = np.random.default_rng(7)
    pos = np.zeros((1000, 3))
    vel = clip_speed(rng.normal(size=(1000, 3)))
    for _ in range(50):
        desired = rng.normal(scale=20.0, size=(1000, 3))
        new_pos, new_vel, acc = step(pos, vel, desired, 0.1)
        assert np.all(np.linalg.norm(new_vel, axis=1) <= MODEL.max_speed_mps + 1e-9)
        assert np.all(np.linalg.norm(acc, axis=1) <= MODEL.max_accel_mps2 + 1e-9)
        assert np.allclose(new_pos, pos + 0.5 * (vel + new_vel) * 0.1)
        assert np.allclose(new_vel, track_velocity(vel, clip_speed(desired), 0.1))
        pos, vel = new_pos, new_vel


def test_reaching_full_speed_takes_two_and_a_half_seconds() -> None:
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    speeds = []
    for _ in range(40):
        pos, vel, _ = step(pos, vel, np.array([[10.0, 0.0, 0.0]]), 0.1)
        speeds.append(vel[0, 0])
    assert abs(speeds[24] - MODEL.max_speed_mps) < 1e-9  # after 25 steps of 0.1 s
    assert speeds[23] < MODEL.max_speed_mps
    # distance while accelerating: a t^2 / 2 = 6.25 m, then 5 m/s
    assert abs(pos[0, 0] - (6.25 + 5.0 * 1.5)) < 1e-9


# --- link loss -----------------------------------------------------------------


def test_link_loss_flies_the_last_command_for_the_hold_time_then_hovers() -> None:
    hold = MODEL.link_loss_hold_s
    cmd = np.array([[1.0, 2.0, 0.0]] * 4)
    when = np.array([10.0, 10.0 - hold, 10.0 - hold - 0.01, np.nan])
    got = link_loss_target(cmd, when, 10.0)
    # In force up to and including the hold time; a drone never commanded hovers.
    assert got.tolist() == [[1.0, 2.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    assert (link_loss_target(cmd[:1], np.array([-np.inf]), 0.0) == 0.0).all()


def test_dead_reckoning_agrees_with_a_drone_flying_the_rule() -> None:
    # Two drones at full speed lose their link at t = 0: fly them by the model
    # (10 Hz sub-steps) and compare with what an observer predicts.
    vel0 = np.array([[5.0, 0.0, 0.0], [0.0, -3.0, 4.0]])
    pos, vel = np.zeros((2, 3)), vel0.copy()
    cmd_t = np.zeros(2)
    for k in range(60):  # 6 s: the 2 s hold, 2.5 s of braking, then a hover
        # The command decides a sub-step while it is in force at the sub-step's end.
        pos, vel, _ = step(pos, vel, link_loss_target(vel0, cmd_t, 0.1 * (k + 1)), 0.1)
        if k == 9:
            p1, v1 = dead_reckon(np.zeros((2, 3)), vel0, np.full(2, 1.0))
            assert np.allclose(p1, pos) and np.allclose(v1, vel)  # coasting
    assert np.allclose(vel, 0.0)
    stop, v_stop = dead_reckon(np.zeros((2, 3)), vel0, np.full(2, 6.0))
    # 2 s at 5 m/s, then 5^2 / (2 * 2) = 6.25 m of braking: 16.25 m along v.
    assert np.allclose(stop[0], [16.25, 0.0, 0.0])
    assert np.allclose(stop, pos, atol=1e-9) and (v_stop == 0.0).all()


# --- closest approach ----------------------------------------------------------


def test_closest_approach_catches_a_pass_between_samples() -> None:
    # Two drones swap places within one step: end points 20 m apart, but they
    # pass 2 m from each other in the middle.
    a0, a1 = np.array([[-10.0, 1.0, 0.0]]), np.array([[10.0, 1.0, 0.0]])
    b0, b1 = np.array([[10.0, -1.0, 0.0]]), np.array([[-10.0, -1.0, 0.0]])
    t, d = closest_approach(a0, a1, b0, b1, dt_s=0.1)
    assert abs(d[0] - 2.0) < 1e-12 and abs(t[0] - 0.05) < 1e-12


def test_closest_approach_matches_a_sampled_minimum_on_random_motion() -> None:
    rng = np.random.default_rng(11)
    n = 400
    a0, a1, b0, b1 = (rng.uniform(-50, 50, size=(n, 3)) for _ in range(4))
    dt = 0.5
    t, d = closest_approach(a0, a1, b0, b1, dt_s=dt)
    s = np.linspace(0.0, 1.0, 4001)[:, None, None]  # (S, 1, 1)
    gap = np.linalg.norm((a0 + s * (a1 - a0)) - (b0 + s * (b1 - b0)), axis=2)  # (S, n)
    sampled = gap.min(axis=0)
    # Never above the sampled minimum; below it by no more than one sample's motion.
    reach = np.linalg.norm((a1 - a0) - (b1 - b0), axis=1) / 4000
    assert (d <= sampled + 1e-9).all() and (d >= sampled - reach - 1e-9).all()
    assert ((t >= 0.0) & (t <= dt)).all()
    # The time is when that distance is reached.
    f = (t / dt)[:, None]
    at_t = np.linalg.norm((a0 + f * (a1 - a0)) - (b0 + f * (b1 - b0)), axis=1)
    assert np.allclose(at_t, d)


def test_closest_approach_broadcasts_over_pairs_and_sub_steps() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 6, 3))  # 4 drones, 5 sub-steps each
    b = rng.normal(size=(3, 6, 3))  # 3 aircraft
    t, d = closest_approach(a[:, None, :-1], a[:, None, 1:], b[None, :, :-1], b[None, :, 1:])
    assert d.shape == t.shape == (4, 3, 5)
    _, one = closest_approach(a[2, :-1], a[2, 1:], b[1, :-1], b[1, 1:])
    assert np.allclose(d[2, 1], one)


def test_nearest_on_segments_is_the_projection_clamped_to_the_segment() -> None:
    a = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    b = np.array([[10.0, 0.0], [10.0, 0.0], [10.0, 0.0], [1.0, 1.0]])
    p = np.array([[4.0, 3.0], [-3.0, 4.0], [13.0, -4.0], [4.0, 5.0]])
    s, d = nearest_on_segments(p, a, b)
    assert np.allclose(s, [0.4, 0.0, 1.0, 0.0]) and np.allclose(d, [3.0, 5.0, 5.0, 5.0])


# --- energy --------------------------------------------------------------------


def test_energy_against_hand_computed_powers() -> None:
    vel = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 4.0], [0.0, 0.0, -2.0], [5.0, 0.0, 0.0]])
    acc = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    got = power_w(vel, acc)
    assert got[0] == MODEL.hover_power_w == 180.0
    # |v| = 5: drag 0.6 * 125 = 75 W; climbing 4 m/s: 2 * 9.81 * 4 / 0.7;
    # speeding up (a . v = 3): 2 * 3 / 0.7.
    assert got[1] == pytest.approx(180.0 + 75.0 + 2 * 9.81 * 4 / 0.7 + 2 * 3 / 0.7)
    # Descending and braking give nothing back: hover plus drag only.
    assert got[2] == pytest.approx(180.0 + 0.6 * 8.0)
    assert got[3] == pytest.approx(180.0 + 75.0)


# --- the page reads the numbers from Python --------------------------------------


def _served_model(text: str) -> dict[str, float]:
    m = re.search(r"export const DRONE_MODEL = Object\.freeze\((\{.*?\})\);", text, re.S)
    assert m, text
    return json.loads(m.group(1))


def test_the_served_drone_model_carries_the_numbers_of_aatc_drone() -> None:
    reply = route(Site([]), DRONE_MODEL_PATH)
    assert reply.status == 200 and reply.content_type == "text/javascript"
    assert _served_model(reply.body.decode()) == dataclasses.asdict(MODEL)
    # And over HTTP, as the page fetches it.
    srv = VizServer([], "127.0.0.1", 0)
    srv.start()
    try:
        with urllib.request.urlopen(srv.url.rstrip("/") + DRONE_MODEL_PATH, timeout=5) as res:
            assert res.headers["Content-Type"].startswith("text/javascript")
            assert _served_model(res.read().decode()) == dataclasses.asdict(MODEL)
    finally:
        srv.close()


def test_the_page_imports_the_served_model_and_spells_none_of_its_numbers() -> None:
    js = MODEL_JS.read_text()
    assert f'import {{ DRONE_MODEL }} from "{DRONE_MODEL_PATH}";' in js
    # Every field the page reads exists in the served module.
    used = set(re.findall(r"\b([a-z]+(?:_[a-z0-9]+)+): \w+", js))
    assert used and used <= set(dataclasses.asdict(MODEL))
    # None of the model's distinctive numbers spelt in the page (the old copy);
    # round ones (mass 2.0, radius 1.0) would also match unrelated literals.
    literals = set(re.findall(r"(?<![\w.])\d+\.\d+(?![\w.])", js))
    for name in ("hover_power_w", "drag_w_per_mps3", "gravity_mps2", "drive_efficiency"):
        assert repr(getattr(MODEL, name)) not in literals, name


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the page's model.js")
def test_the_pages_energy_is_power_w_with_the_served_numbers(tmp_path: Path) -> None:
    # model.js as the browser runs it, only its import of the served module
    # pointed at a file (node has no server to ask).
    (tmp_path / "drone-model.mjs").write_text(route(Site([]), DRONE_MODEL_PATH).body.decode())
    js = MODEL_JS.read_text().replace(f'"{DRONE_MODEL_PATH}"', '"./drone-model.mjs"')
    (tmp_path / "model.mjs").write_text(js)
    vel = np.array([[0, 0, 0], [1, 0, 0], [3, 0, 4], [3, 0, 4], [0, 0, -2]], float)
    (tmp_path / "run.mjs").write_text(
        'import { Simulation } from "./model.mjs";\n'
        'const meta = { name: "x", scenario: {}, state_names: ["pending", "flying"],\n'
        '  drones: [{ uid: "a", route: [], route_status: "ok" }], manned: [], events: [] };\n'
        "const sim = new Simulation(meta, 1, 0);\n"
        f"{json.dumps(vel.tolist())}.forEach((v, k) => "
        "sim.appendFrame(k, [[0, 51.5, 50, ...v]], [1], []));\n"
        "sim.finish();\n"
        "console.log(JSON.stringify(sim.droneDetails(0, 4).energyJ));\n"
    )
    out = subprocess.run(
        ["node", "run.mjs"], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    # The page integrates 1 Hz frames: each frame's velocity, the change since
    # the previous frame as the acceleration, one second each.
    want = power_w(vel[1:], vel[1:] - vel[:-1]).sum()
    assert float(out.stdout) == pytest.approx(want, rel=1e-12)


# --- one home: no second copy in the package -------------------------------------

#: A norm, then within the next lines a comparison with a limit and a division by
#: that norm: scaling a vector down to a limit by hand.
_NORM = re.compile(r"^\s*(\w+)\s*=\s*(?:float\()?np\.linalg\.norm\(", re.M)
#: ``np.minimum(1, limit / |v|)`` scaling, the other way to write a clip.
_RATIO_CLIP = re.compile(r"np\.minimum\(\s*1(?:\.0)?\s*,\s*[\w.]+\s*/\s*(?:np\.linalg\.)?norm")
#: The closest-approach / projection parameter of a segment, clamped to [0, 1].
_CLAMPED_PROJECTION = re.compile(
    r"np\.clip\([^\n]*(?:einsum|np\.dot|@)[^\n]*/[^\n]*,\s*0(?:\.0)?\s*,\s*1(?:\.0)?\s*\)"
)
#: A time compared with the link-loss hold: deciding by hand whether a command
#: is still in force.
_HOLD_TEST = re.compile(r"(?:<=?|>=?)\s*(?:LINK_LOSS_HOLD_S|\w*\.link_loss_hold_s)\b")


def _hand_clips(text: str) -> list[int]:
    """Line numbers (1-based) of hand-written norm clips in ``text``."""
    lines = text.splitlines()
    found = []
    for m in _NORM.finditer(text):
        name = m.group(1)
        row = text.count("\n", 0, m.start())
        after = " ".join(lines[row + 1 : row + 4])
        # Compared with a limit (not with zero or a tiny guard) and divided by.
        compared = re.search(rf"\b{name}\s*>=?\s*(?!0\b|0\.0\b|1e-)[A-Za-z_]", after)
        divided = re.search(rf"/\s*(?:np\.maximum\(\s*)?{name}\b", after)
        if compared and divided:
            found.append(row + 1)
    return found


def duplicates_of_the_drone_model(root: Path) -> list[str]:
    """``path:line: what`` for every copy of the model's rules outside aatc/drone.py."""
    out = []
    for path in sorted(root.rglob("*.py")):
        if path.name == "drone.py" and path.parent == root:
            continue
        text = path.read_text()
        rel = path.relative_to(root)
        out += [f"{rel}:{n}: speed/acceleration clip" for n in _hand_clips(text)]
        for pattern, what in (
            (_RATIO_CLIP, "speed/acceleration clip"),
            (_CLAMPED_PROJECTION, "closest approach"),
            (_HOLD_TEST, "link-loss rule"),
        ):
            for m in pattern.finditer(text):
                out.append(f"{rel}:{text.count(chr(10), 0, m.start()) + 1}: {what}")
        if re.search(r"^class TokenBucket\b", text, re.M) and rel != Path("wire/guard.py"):
            out.append(f"{rel}: a second TokenBucket (use aatc.wire.guard's)")
    return out


def test_the_drone_model_lives_in_aatc_drone_only() -> None:
    # The package and the load-test tools beside it.
    assert duplicates_of_the_drone_model(PACKAGE) == []
    assert duplicates_of_the_drone_model(ROOT / "loadtest") == []


def test_the_duplicate_check_finds_each_kind_of_copy(tmp_path: Path) -> None:
    # The copies this module replaced, as they were written, must each be caught.
    (tmp_path / "drone.py").write_text("x = 1\n")
    (tmp_path / "copies.py").write_text(
        "import numpy as np\n"
        "def a(v, reach):\n"
        "    n = np.linalg.norm(v, axis=1, keepdims=True)\n"
        "    return np.where(n > reach, v * (reach / np.maximum(n, 1e-12)), v)\n"
        "def b(v, MAX_SPEED_MPS):\n"
        "    speed = float(np.linalg.norm(v))\n"
        "    if speed > MAX_SPEED_MPS:\n"
        "        v = v * (MAX_SPEED_MPS / speed)\n"
        "    return v\n"
        "def c(r0, dr, dd):\n"
        '    return np.clip(-np.einsum("ij,ij->i", r0, dr) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)\n'
        "def d(t, cmd_time, LINK_LOSS_HOLD_S):\n"
        "    return (t - cmd_time) > LINK_LOSS_HOLD_S\n"
        "def e(vel, MAX_SPEED_MPS):\n"
        "    return vel * np.minimum(1.0, MAX_SPEED_MPS / np.linalg.norm(vel, axis=1))[:, None]\n"
        "class TokenBucket:\n"
        "    pass\n"
    )
    # A unit vector or a full-speed direction is not a clip.
    (tmp_path / "fine.py").write_text(
        "import numpy as np\n"
        "def unit(v):\n"
        "    norm = np.linalg.norm(v, axis=-1, keepdims=True)\n"
        "    return np.where(norm > 1e-12, v / np.where(norm > 1e-12, norm, 1.0), 0.0)\n"
        "def full(d, MAX_SPEED_MPS):\n"
        "    norm = float(np.linalg.norm(d))\n"
        "    return d / norm * MAX_SPEED_MPS if norm > 0 else 0 * d\n"
    )
    found = duplicates_of_the_drone_model(tmp_path)
    assert found == [
        "copies.py:3: speed/acceleration clip",
        "copies.py:6: speed/acceleration clip",
        "copies.py:15: speed/acceleration clip",
        "copies.py:11: closest approach",
        "copies.py:13: link-loss rule",
        "copies.py: a second TokenBucket (use aatc.wire.guard's)",
    ]
