"""Every import of ``aatc`` points down the floors of ``aatc.layers``."""

from __future__ import annotations

from pathlib import Path

import aatc
from aatc.layers import LAYERS, check_source, check_tree, floor_of, imports_of

PACKAGE = Path(aatc.__file__).resolve().parent


def test_no_import_goes_up_a_floor() -> None:
    problems = check_tree(PACKAGE)
    assert not problems, "imports against aatc.layers:\n" + "\n".join(map(str, problems))


def test_every_unit_of_the_package_is_on_a_floor() -> None:
    units = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    units |= {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    on_floors = {name for floor in LAYERS for name in floor}
    assert units <= on_floors, f"not on any floor of aatc.layers: {sorted(units - on_floors)}"


def test_the_check_sees_every_kind_of_import() -> None:
    src = (
        "import aatc.viz.summary\n"
        "from aatc.commands import main\n"
        "def later():\n"
        "    from aatc.nodes import devnode\n"
        "    from ..client.core import Client\n"
        "from . import physics\n"
    )
    found = sorted(imports_of(src, "aatc.bench.report"))
    assert found == [
        (1, "aatc.viz.summary"),
        (2, "aatc.commands.main"),
        (4, "aatc.nodes.devnode"),
        (5, "aatc.client.core.Client"),
        (6, "aatc.bench.physics"),
    ]


def test_a_planted_violation_is_caught_with_file_line_and_arrow() -> None:
    src = (
        "from aatc.geo.frame import LocalFrame\n"  # down: fine
        "\n"
        "def draw():\n"
        "    from aatc.viz.summary import write_summary_plots\n"  # up, inside a function
        "    from ..commands.errors import UserError\n"  # relative, to the command line
    )
    problems = check_source(src, "aatc.bench.report", "bench/report.py")
    assert [(p.line, p.imported) for p in problems] == [
        (4, "aatc.viz.summary.write_summary_plots"),
        (5, "aatc.commands.errors.UserError"),
    ]
    text = [str(p) for p in problems]
    assert text[0].startswith("bench/report.py:4: aatc.bench.report -> aatc.viz.summary")
    assert "a library package imports the command line" in text[1]


def test_the_same_floor_and_the_commands_may_import_freely() -> None:
    assert not check_source("from aatc.planning.exact import ExactPlanner\n", "aatc.commands.data")
    assert not check_source("from aatc.constants import TICK_S\n", "aatc.config")
    assert not check_source("from aatc import __version__\n", "aatc.commands")
    assert not check_source("from .grid import Grid\n", "aatc.planning", is_package=True)


def test_a_unit_on_no_floor_is_reported() -> None:
    assert floor_of("aatc.nowhere.module") is None
    (problem,) = check_source("import os\n", "aatc.nowhere.module", "nowhere/module.py")
    assert "no floor" in problem.why
