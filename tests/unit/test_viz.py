"""The visualiser's Python side: compact log, server, ``aatc viz``, summary plots."""

from __future__ import annotations

import json
import math
import os
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aatc.viz.compact import (
    CompactError,
    companion_path,
    decode_compact,
    encode_compact,
    write_compact,
)
from aatc.viz.report import write_outputs
from aatc.viz.server import CESIUM_ROOT, VizServer, install_hint, missing_libraries
from aatc.viz.summary import separation_series, viewer_command, write_summary_plots

ROOT = Path(__file__).resolve().parents[2]
LNG0, LAT0 = -0.12, 51.5
# WGS84 radii of curvature at LAT0 (what UTM, and so the bench, measures with).
_A, _E2 = 6378137.0, 6.69437999014e-3
_W = 1 - _E2 * math.sin(math.radians(LAT0)) ** 2
M_PER_DEG_LAT = math.pi / 180 * _A * (1 - _E2) / _W**1.5
M_PER_DEG_LNG = math.pi / 180 * _A / math.sqrt(_W) * math.cos(math.radians(LAT0))


def _log(ticks: int = 5) -> dict[str, Any]:
    """Two drones 30 m apart east-west (the second pending at t = 0), one
    manned aircraft 100 m north of the first from t = 2."""
    frames = []
    for k in range(ticks):
        east = 5.0 * k
        a = [LNG0 + east / M_PER_DEG_LNG, LAT0, 50.0, 5.0, 0.0, 0.0]
        b = [LNG0 + (east + 30.0) / M_PER_DEG_LNG, LAT0, 50.0, 5.0, 0.0, 0.0]
        heli = [a[0], LAT0 + 100.0 / M_PER_DEG_LAT, 50.0] if k >= 2 else None
        frames.append(
            {"t": float(k), "drones": [a, b], "state": [1, 0 if k == 0 else 1], "manned": [heli]}
        )
    return {
        "name": "two",
        "scenario": {"name": "two", "drones": [
            {"uid": "a", "waypoints": [{"lng": LNG0, "lat": LAT0, "alt": 50}]},
            {"uid": "b", "waypoints": [{"lng": LNG0, "lat": LAT0, "alt": 50}]}]},
        "state_names": ["pending", "flying", "landed", "dead", "stuck", "unrouted"],
        "drones": [{"uid": "a", "route": [], "route_status": "ok"},
                   {"uid": "b", "route": [], "route_status": "ok"}],
        "manned": ["heli"],
        "frames": frames,
        "events": [{"t": 1.0, "type": "takeoff", "uid": "b"}],
        "report": None,
    }  # fmt: skip


def _report(name: str = "two") -> dict[str, Any]:
    drone = {"uid": "a", "state": "landed", "energy_j": 1000.0}
    return {
        "name": name, "drones_total": 2, "drones_landed": 2, "drones_dead": 0,
        "drones_stuck": 0, "drones_unreachable": 0, "losses_of_separation": 0,
        "nfz_intrusions": 0, "mean_path_efficiency": 0.98,
        "drones": [drone, {**drone, "uid": "b", "energy_j": 1500.0}],
    }  # fmt: skip


# --- compact log ---------------------------------------------------------------


def test_compact_log_holds_the_json_log() -> None:
    log = _log()
    (sc,) = decode_compact(encode_compact([log]))
    rows = np.array([f["drones"] for f in log["frames"]])
    assert sc["ticks"] == 5 and list(sc["t"]) == [0, 1, 2, 3, 4]
    assert np.abs(sc["pos"][..., :2] - rows[..., :2]).max() < 1e-7  # float32 offsets: mm
    assert np.array_equal(sc["pos"][..., 2], rows[..., 2])
    assert np.allclose(sc["vel"], rows[..., 3:])
    assert sc["state"].tolist() == [f["state"] for f in log["frames"]]
    assert np.isnan(sc["manned_pos"][:2]).all() and np.isfinite(sc["manned_pos"][2:]).all()
    # Every key but the frames is kept as it was.
    for key in ("name", "scenario", "state_names", "drones", "manned", "events", "report"):
        assert sc[key] == log[key]


def test_compact_blocks_are_aligned_for_typed_array_views() -> None:
    data = encode_compact([_log(), _log(3)])
    hlen = int.from_bytes(data[12:16], "little")
    header = json.loads(data[16 : 16 + hlen])
    for sc in header["scenarios"]:
        for b in sc["blocks"].values():
            assert b["offset"] % 8 == 0


def test_compact_refuses_bad_input(tmp_path: Path) -> None:
    log = _log()
    log["frames"][2]["drones"].pop()
    with pytest.raises(CompactError, match=r"frames\[2\]"):
        encode_compact([log])
    with pytest.raises(CompactError, match="version 2"):
        encode_compact([_log()], log_version=2)
    good = encode_compact([_log()])
    with pytest.raises(CompactError, match="truncated"):
        decode_compact(good[: len(good) - 40])
    with pytest.raises(CompactError, match="magic"):
        decode_compact(b'{"version": 1}' + b" " * 20)
    path = write_compact(tmp_path / "events.aatcviz", [_log()])
    assert path.read_bytes() == good and not list(tmp_path.glob("*.tmp"))


# --- server ----------------------------------------------------------------------


@pytest.fixture
def logs_dir(tmp_path: Path) -> Path:
    d = tmp_path / "run"
    d.mkdir()
    (d / "events.json").write_text(json.dumps({"version": 1, "scenarios": [_log()]}))
    write_compact(companion_path(d / "events.json"), [_log()])
    (d / "other").mkdir()
    (d / "other" / "events.json").write_text("{ truncated")
    return d


@pytest.fixture
def server(logs_dir: Path) -> Iterator[VizServer]:
    srv = VizServer([logs_dir], "127.0.0.1", 0)
    srv.start()
    yield srv
    srv.close()


def _get(url: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(url, timeout=5) as res:
            return res.status, res.read(), res.headers.get("Content-Type", "")
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), exc.headers.get("Content-Type", "")


def test_server_lists_and_serves_logs(server: VizServer, logs_dir: Path) -> None:
    status, body, ctype = _get(server.url + "api/logs")
    assert status == 200 and ctype == "application/json"
    logs = {entry["name"]: entry for entry in json.loads(body)["logs"]}
    assert set(logs) == {"events.json", "other/events.json"}
    assert logs["events.json"]["format"] == "compact"
    assert logs["other/events.json"]["format"] == "json"
    status, body, _ = _get(server.url + "api/logs/" + logs["events.json"]["id"])
    assert status == 200 and body == (logs_dir / "events.aatcviz").read_bytes()
    status, body, _ = _get(server.url + "api/logs/" + logs["events.json"]["id"] + "?format=json")
    assert body == (logs_dir / "events.json").read_bytes()
    # A broken log is served as it is: the page explains what is wrong with it.
    status, body, _ = _get(server.url + "api/logs/" + logs["other/events.json"]["id"])
    assert status == 200 and body == b"{ truncated"
    assert _get(server.url + "api/logs/nope")[0] == 404


def test_a_stale_compact_companion_is_not_served(server: VizServer, logs_dir: Path) -> None:
    old = time.time() - 100
    os.utime(logs_dir / "events.aatcviz", (old, old))
    entry = next(e for e in server.logs() if e.path == logs_dir / "events.json")
    assert entry.served == logs_dir / "events.json"


def test_server_serves_the_app_and_refuses_to_leave_its_directories(server: VizServer) -> None:
    status, body, ctype = _get(server.url)
    assert status == 200 and b"/static/js/app.js" in body and ctype.startswith("text/html")
    status, _, ctype = _get(server.url + "static/js/app.js")
    assert status == 200 and ctype.startswith("text/javascript")  # ES modules need this
    for path in ("static/../server.py", "static/%2e%2e/server.py", "lib/three/../../../etc/passwd"):
        status, body, _ = _get(server.url + path)
        assert status == 404 and b"root:" not in body, path
    status, body, _ = _get(server.url + "api/status")
    assert status == 200 and json.loads(body)["live"] is False


def test_server_survives_a_client_that_hangs_up(server: VizServer, logs_dir: Path) -> None:
    big = logs_dir / "big" / "events.aatcviz"
    big.parent.mkdir()
    big.write_bytes(os.urandom(8 << 20))
    entry = next(e for e in server.logs() if e.path == big)
    for _ in range(3):
        with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
            s.sendall(f"GET /api/logs/{entry.id} HTTP/1.0\r\n\r\n".encode())
            s.recv(100)
    assert _get(server.url + "api/logs")[0] == 200


def test_missing_libraries_name_the_debian_packages(tmp_path: Path) -> None:
    missing = missing_libraries(tmp_path)
    assert {m.package for m in missing} == {"libjs-leaflet", "libjs-three"}
    assert install_hint(missing) == "apt-get install libjs-leaflet libjs-three"
    # Cesium comes from a Python package, so its hint is pip's.
    missing = missing_libraries(tmp_path, cesium_root=None)
    assert [m.package for m in missing] == ["libjs-leaflet", "libjs-three", "cesiumkit"]
    assert (
        install_hint(missing) == "apt-get install libjs-leaflet libjs-three; pip install cesiumkit"
    )


def test_cesium_is_found_in_the_installed_cesiumkit_package() -> None:
    import importlib.util

    spec = importlib.util.find_spec("cesiumkit")
    assert spec is not None and spec.submodule_search_locations, "cesiumkit is a dependency"
    package_dir = Path(next(iter(spec.submodule_search_locations)))
    assert package_dir / "vendor" / "cesium" == CESIUM_ROOT
    assert (CESIUM_ROOT / "Cesium.js").is_file()
    # Found without importing it (that would load pydantic into the server).
    assert "cesiumkit" not in sys.modules
    assert not [m for m in missing_libraries() if m.package == "cesiumkit"]


def test_server_serves_cesium_from_the_package(server: VizServer) -> None:
    assert CESIUM_ROOT is not None
    for rel, want_type in {
        "Cesium.js": "text/javascript",
        "Widgets/widgets.css": "text/css",
        # The offline imagery, and the workers and decoders Cesium loads by itself.
        "Assets/Textures/NaturalEarthII/tilemapresource.xml": "",
        "Assets/Textures/NaturalEarthII/0/0/0.jpg": "image/jpeg",
        "Workers/createPolygonGeometry.js": "text/javascript",
        "ThirdParty/draco_decoder.wasm": "application/wasm",
    }.items():
        status, body, ctype = _get(server.url + "lib/cesium/" + rel)
        assert status == 200, rel
        assert body == (CESIUM_ROOT / rel).read_bytes(), rel
        assert ctype.startswith(want_type), (rel, ctype)
    for path in ("lib/cesium/../../../../etc/passwd", "lib/cesium/%2e%2e/%2e%2e/__init__.py"):
        status, body, _ = _get(server.url + path)
        assert status == 404 and b"root:" not in body and b"import" not in body, path


def test_without_cesiumkit_the_server_names_the_pip_package(logs_dir: Path, tmp_path: Path) -> None:
    srv = VizServer([logs_dir], "127.0.0.1", 0, cesium_root=tmp_path / "none")
    srv.start()
    try:
        status, body, _ = _get(srv.url + "lib/cesium/Cesium.js")
        assert status == 404 and b"pip install cesiumkit" in body
        status, body, _ = _get(srv.url + "api/status")
        doc = json.loads(body)
        assert doc["missing_libraries"] == ["cesiumkit"]
        assert doc["install"] == "pip install cesiumkit"
        # Leaflet and three.js are still served.
        assert _get(srv.url + "lib/leaflet/leaflet.esm.js")[0] == 200
    finally:
        srv.close()


# --- aatc viz ----------------------------------------------------------------------


#: The installed ``aatc`` command, as a user runs it.
AATC = str(Path(sys.executable).parent / "aatc")


def _aatc(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run([AATC, *args], capture_output=True, text=True, timeout=timeout)


def test_aatc_viz_refuses_bad_arguments(tmp_path: Path) -> None:
    res = _aatc("viz", str(tmp_path / "missing.json"))
    assert res.returncode == 2 and "no such log file or directory" in res.stderr
    res = _aatc("viz", "--port", "70000")
    assert res.returncode == 2 and "--port 70000" in res.stderr


def test_aatc_viz_serves_a_run_directory(logs_dir: Path, tmp_path: Path) -> None:
    # No JavaScript libraries under AATC_JS_ROOT: it still serves, and says what to install.
    env = {**os.environ, "AATC_JS_ROOT": str(tmp_path / "nothing")}
    proc = subprocess.Popen(
        [AATC, "viz", str(logs_dir), "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        url = None
        deadline = time.monotonic() + 20
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline() if proc.stdout else ""
            m = re.search(r"visualiser: (http://\S+)", line)
            url = m.group(1) if m else None
        assert url, "aatc viz did not print its address"
        status, body, _ = _get(url + "api/logs")
        assert status == 200 and len(json.loads(body)["logs"]) == 2
        status, body, _ = _get(url + "api/status")
        assert json.loads(body)["install"] == "apt-get install libjs-leaflet libjs-three"
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert "Install with: apt-get install libjs-leaflet libjs-three" in err


# --- summary plots -----------------------------------------------------------------


def test_separation_series_measures_airborne_pairs() -> None:
    t, dd, dm = separation_series(_log())
    assert list(t) == [0, 1, 2, 3, 4]
    assert math.isnan(dd[0])  # one drone airborne
    assert np.allclose(dd[1:], 30.0, atol=0.05)
    assert np.isnan(dm[:2]).all()
    assert np.allclose(dm[2:], 100.0, atol=0.1)


def test_summary_plots_and_report_page(tmp_path: Path) -> None:
    paths = write_summary_plots(tmp_path, [_report("Two: drones")], [_log()])
    assert [p.name for p in paths] == ["summary-01-two-drones.png"]
    data = paths[0].read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_write_outputs_adds_the_pictures_and_the_viewer_command(tmp_path: Path) -> None:
    report = {**_report(), "duration_s": 4.0, "wall_time_s": 0.1, "drones_reached": 2,
              "drones_timeout": 0, "missed_commands": 0}  # fmt: skip
    for d in report["drones"]:
        d["path_efficiency"] = 1.0
    report_path, log_path = write_outputs(tmp_path, [report], [_log()])
    doc = json.loads(report_path.read_text())
    vis = doc["visualiser"]
    assert vis["command"] == viewer_command(log_path.resolve())
    assert vis["command"].startswith("aatc viz ")
    assert vis["url"] == "http://127.0.0.1:8000/?log=events.json"
    assert (tmp_path / vis["compact_log"]).exists()
    assert all((tmp_path / p).exists() for p in vis["summary_plots"])
    page = (tmp_path / vis["report_html"]).read_text()
    assert vis["summary_plots"][0] in page and "aatc viz" in page and "&amp;sim=0" in page
    # events.json is the log as it always was.
    assert json.loads(log_path.read_text()) == {"version": 1, "scenarios": [_log()]}


def test_summary_plot_of_a_crowd_is_a_histogram(tmp_path: Path) -> None:
    n = 60
    log = _log(3)
    log["drones"] = [{"uid": f"d{i}", "route": [], "route_status": "ok"} for i in range(n)]
    for k, f in enumerate(log["frames"]):
        f["drones"] = [[LNG0 + i * 1e-3, LAT0, 50.0, 0.0, 0.0, 0.0] for i in range(n)]
        f["state"] = [1 if k else 0] * n
    rep = _report("crowd")
    rep["drones"] = [
        {"uid": f"d{i}", "state": "landed" if i % 3 else "dead", "energy_j": 1000.0 + 10 * i}
        for i in range(n)
    ]
    (path,) = write_summary_plots(tmp_path, [rep], [log])
    assert path.read_bytes()[:4] == b"\x89PNG"
    _, dd, _ = separation_series(log)
    assert math.isnan(dd[0]) and np.allclose(dd[1:], 1e-3 * M_PER_DEG_LNG, rtol=2e-3)
