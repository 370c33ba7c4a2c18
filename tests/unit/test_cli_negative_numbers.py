"""Flags take negative numbers in the natural spelling (``--bbox -0.4,51.3,0.2,51.7``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from aatc.commands import build_parser
from aatc.commands.parsing import NumberFriendlyParser


@pytest.mark.parametrize(
    "argv",
    [
        ["import", "airspace", "f.yaml", "--bbox", "-0.4,51.3,0.2,51.7", "-o", "x"],
        ["import", "adsb", "f.json", "--bbox", "-0.4,-51.3,-0.2,-51.1", "-o", "x"],
        ["route", "--store", "s", "--from", "-0.1,51.5", "--to", "-0.12,-51.49"],
        ["synth-nfz", "--bbox", "-1e-1,51.3,0.2,51.7", "--out", "x"],
    ],
)
def test_negative_number_lists_are_values(argv: list[str]) -> None:
    args = build_parser(argv).parse_args(argv)
    flag = argv.index("--bbox") if "--bbox" in argv else argv.index("--from")
    value = argv[flag + 1]
    assert value in (getattr(args, "bbox", None), getattr(args, "start", None))


def test_flags_are_still_flags() -> None:
    p = NumberFriendlyParser(prog="t")
    p.add_argument("--bbox")
    p.add_argument("-o", "--output")
    assert p.parse_args(["--bbox", "-5", "-o", "y"]).output == "y"
    with pytest.raises(SystemExit):  # "-x,1" is not a number list: a flag, and unknown
        p.parse_args(["--bbox", "-x,1"])
    assert p.parse_args(["--bbox", "-0.5:-0.25"]).bbox == "-0.5:-0.25"


def test_the_command_line_reads_a_negative_bbox(tmp_path: Path) -> None:
    src = tmp_path / "a.geojson"
    sq = "[[-0.2,51.5],[-0.19,51.5],[-0.19,51.51],[-0.2,51.51],[-0.2,51.5]]"
    src.write_text(
        '{"type":"FeatureCollection","features":[{"type":"Feature","properties":'
        '{"name":"z","type":"R"},"geometry":{"type":"Polygon","coordinates":[' + sq + "]}}]}"
    )
    out = tmp_path / "o.geojson"
    proc = subprocess.run(
        [sys.executable, "-m", "aatc.cli", "import", "airspace", str(src),
         "--bbox", "-0.4,51.3,0.2,51.7", "-o", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "1 no-fly zone(s) written" in proc.stdout
