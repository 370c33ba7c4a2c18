"""Moving AI benchmarks (aatc.planning.movingai) and the planning sub-commands."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from aatc.cli import main
from aatc.planning.movingai import MovingAIError, Problems, read_map, read_scen, run_problems

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
MOVINGAI = DATA / "movingai"
ROOT = Path(__file__).resolve().parents[2]


def _data(name: str) -> Path:
    path = MOVINGAI / name
    if not path.exists():
        pytest.skip(f"Moving AI data not found at {path} (the shared data set, ../shared/data)")
    return path


def _subset(p: Problems, step: int) -> Problems:
    k = slice(None, None, step)
    return Problems(
        p.bucket[k], p.width[k], p.height[k], p.start_rc[k], p.goal_rc[k], p.optimal[k],
        p.printed_tolerance[k],
    )  # fmt: skip


def test_read_map_and_scen(tmp_path: Path) -> None:
    m = tmp_path / "t.map"
    m.write_text("type octile\nheight 2\nwidth 3\nmap\n.@G\nTS.\n")
    assert read_map(m).tolist() == [[True, False, True], [False, True, True]]
    s = tmp_path / "t.scen"
    s.write_text("version 1\n0\tt.map\t3\t2\t0\t0\t2\t1\t3.00000000\n")
    p = read_scen(s)
    assert p.start_rc.tolist() == [[0, 0]] and p.goal_rc.tolist() == [[1, 2]]
    assert p.printed_tolerance[0] == pytest.approx(0.5e-8)
    m.write_text("type octile\nheight 2\nwidth 3\nmap\n.@G\n.S.\n")
    # (0,0) -> (1,0) -> (1,1) -> (1,2): the diagonal past the blocked cell is a cut corner.
    out = run_problems(read_map(m), p, "astar")
    assert out["solved"] == out["matched"] == 1 and out["max_abs_error"] < 1e-8
    bad = {
        "type octile\nheight 2\nwidth 3\nmap\n.@\nTS.\n": "width is 3",
        "type octile\nheight 3\nwidth 3\nmap\n.@.\nTS.\n": "header says height 3",
        "type octile\nheight 2\nwidth 3\nmap\n.@X\nTS.\n": "unknown terrain 'X'",
        "type square\nheight 1\nwidth 1\nmap\n.\n": "octile",
        "type octile\nwidth 1\nmap\n.\n": "height",
    }
    for text, msg in bad.items():
        m.write_text(text)
        with pytest.raises(MovingAIError, match=msg):
            read_map(m)
    with pytest.raises(MovingAIError, match="cannot read"):
        read_map(tmp_path / "missing.map")
    s.write_text("version 1\n0\tt.map\t3\t2\t0\t0\t2\n")
    with pytest.raises(MovingAIError, match="9 fields"):
        read_scen(s)
    s.write_text("version 1\n0\tt.map\t4\t2\t0\t0\t2\t1\t2.4\n")
    m.write_text("type octile\nheight 2\nwidth 3\nmap\n.@G\nTS.\n")
    with pytest.raises(MovingAIError, match="made for a 4 x 2 map"):
        run_problems(read_map(m), read_scen(s))
    s.write_text("version 1\n0\tt.map\t3\t2\t1\t0\t2\t1\t2.4\n")
    with pytest.raises(MovingAIError, match="blocked cell"):
        run_problems(read_map(m), read_scen(s))


def test_arena_every_problem() -> None:
    trav = read_map(_data("arena.map"))
    problems = read_scen(_data("arena.map.scen"))
    a = run_problems(trav, problems, "astar")
    # Every optimal length matched: to 1e-6 relative, or to the 6 significant digits arena
    # prints (its max_rel_error is that rounding, 3.9e-6).
    assert a["problems"] == a["solved"] == a["matched"] == 160
    assert a["max_abs_error"] <= problems.printed_tolerance.max() + 1e-9
    for alg in ("theta", "lazy-theta"):
        r = run_problems(trav, problems, alg)
        assert r["solved"] == 160
        assert r["mean_ratio"] < 1.0
        # At or below optimal, up to the file's rounding of the optimum.
        assert r["max_ratio"] <= 1.0 + 1e-5


@pytest.mark.parametrize("name", ["London_0_1024.map", "Berlin_0_1024.map"])
def test_street_maps_sample(name: str) -> None:
    # Every 100th problem here (all buckets, short to 1600-cell paths); `aatc grid-bench` runs
    # all of them (docs/benchmarks.md).
    trav = read_map(_data(name))
    problems = _subset(read_scen(_data(name + ".scen")), 100)
    a = run_problems(trav, problems, "astar")
    assert a["solved"] == a["matched"] == len(problems)
    assert a["max_rel_error"] <= 1e-6
    r = run_problems(trav, _subset(problems, 4), "lazy-theta")
    # At or below optimal, up to the file's 8-decimal rounding of the optimum.
    assert r["mean_ratio"] < 1.0 and r["max_ratio"] <= 1.0 + 1e-8


def test_grid_bench_command(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    m, s = _data("arena.map"), _data("arena.map.scen")
    assert main(["grid-bench", "--map", str(m), "--scen", str(s), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["problems"] == out["solved"] == out["matched"] == 160
    for key in ("max_abs_error", "max_rel_error", "mean_ratio", "seconds"):
        assert isinstance(out[key], float)
    assert main(["grid-bench", "--map", str(m), "--scen", str(s), "--algorithm", "theta"]) == 0
    assert "160/160 solved" in capsys.readouterr().out
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 1\nwidth 2\nmap\n.\n")
    assert main(["grid-bench", "--map", str(bad), "--scen", str(s)]) == 2
    assert "width is 2" in capsys.readouterr().err


def test_plan_bench_command(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png = tmp_path / "p.png"
    plot = ["--plot", str(png)] if importlib.util.find_spec("matplotlib") else []
    demo = str(ROOT / "scenarios" / "demo.json")
    # A 4 km area keeps this quick; the 40 km study is `aatc plan-bench` (docs/benchmarks.md).
    args = ["plan-bench", demo, "--runs", "1", "--no-targets", "--area-km", "4", "--json", *plot]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    names = [c["case"] for c in out["cases"]]
    assert len(names) == 2 and names[1].startswith("hard")
    for case in out["cases"]:
        assert case["grid_shape"] == [400, 400]
        rows = {r["algorithm"]: r for r in case["algorithms"]}
        assert set(rows) == {"exact", "astar", "theta", "lazy-theta"}
        assert rows["exact"]["ratio_to_exact"] == 1.0
        for r in rows.values():
            assert r["failed"] == 0 and r["ratio_to_exact"] >= 1.0 - 1e-9
        assert rows["astar"]["ratio_to_exact"] >= rows["lazy-theta"]["ratio_to_exact"]
    if plot:
        assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["plan-bench", str(tmp_path / "none.json"), "--no-targets"]) == 2
    assert main(["plan-bench", demo, "--runs", "0"]) == 2
    assert main(["plan-bench", demo, "--area-km", "100"]) == 2
