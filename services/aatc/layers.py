"""The layers of ``aatc``, bottom first, and the check that every import points down.

A module may import modules of its own floor and of the floors below it, never of a
floor above: the low layers know nothing of those that use them, and no library package
knows the command line (``commands`` is the top floor).  The check reads the source with
``ast``: imports at module level and inside functions alike, absolute and relative
(``tests/unit/test_layers.py`` runs it over the whole package).

    commands  cli  __main__      the command line: parses, calls, prints
    harness                      drills, the bench's link over Zenoh
    loadgen                      the load generator
    nodes                        Zenoh processes: router, service, cluster nodes
    security                     CA, certificates, ACL, secured Zenoh configs
    client                       the drone client library
    viz                          the visualiser, a run's pictures
    tune                         the genetic algorithm over the bench
    bench                        the simulated drones and their report
    service                      the service core (``Area``) and its environment
    planning                     global planners, patch store, planner benchmarks
    scenario                     scenario files, airspace and ADS-B importers
    wire                         messages, key expressions, the guard
    reactive                     the APF and its constants
    geo                          frames, bands, geohash, areas
    aatc constants config drone progress layers   no project imports (or only these)
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["LAYERS", "Violation", "check_source", "check_tree", "floor_of", "imports_of"]

#: The floors, bottom first; the names are ``aatc``'s subpackages and top-level modules
#: (``aatc`` itself is the package's ``__init__``).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("aatc", "constants", "config", "drone", "progress", "layers"),
    ("geo",),
    ("reactive",),
    ("wire",),
    ("scenario",),
    ("planning",),
    ("service",),
    ("bench",),
    ("tune",),
    ("viz",),
    ("client",),
    ("security",),
    ("nodes",),
    ("loadgen",),
    ("harness",),
    ("commands", "cli", "__main__"),
)

_FLOOR: dict[str, int] = {name: i for i, floor in enumerate(LAYERS) for name in floor}


@dataclass(frozen=True)
class Violation:
    """An import against the layering: ``path:line: importer -> imported (why)``."""

    path: str
    line: int
    importer: str
    imported: str
    why: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.importer} -> {self.imported} ({self.why})"


def _unit(module: str) -> str | None:
    """The layered unit of a dotted ``aatc`` module name: its subpackage, or ``aatc``."""
    parts = module.split(".")
    if parts[0] != "aatc":
        return None
    return parts[1] if len(parts) > 1 else "aatc"


def floor_of(module: str) -> int | None:
    """The floor of an ``aatc`` module (None: not ``aatc``, or a unit with no floor)."""
    unit = _unit(module)
    return None if unit is None else _FLOOR.get(unit)


def imports_of(source: str, module: str, is_package: bool = False) -> Iterator[tuple[int, str]]:
    """``(line, imported module)`` for every import of ``source`` (the text of ``module``,
    an ``__init__`` if ``is_package``), at any depth, relative ones made absolute;
    ``from pkg import name`` yields ``pkg.name`` (``name`` may be a submodule)."""
    here = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)] if node.level > 1 else here
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            for alias in node.names:
                yield node.lineno, target if alias.name == "*" else f"{target}.{alias.name}"


def check_source(
    source: str, module: str, path: str = "<source>", is_package: bool = False
) -> list[Violation]:
    """Every import of ``source`` (module ``module``) that goes up a floor."""
    mine = floor_of(module)
    if mine is None:
        return [Violation(path, 1, module, module, "its unit is on no floor of aatc.layers")]
    out = []
    for line, imported in imports_of(source, module, is_package):
        theirs = floor_of(imported)
        if theirs is None and _unit(imported) is not None:
            # ``from aatc import name``: ``name`` is no unit, an attribute of the package
            theirs = _FLOOR["aatc"]
        if theirs is None or theirs <= mine:
            continue
        unit = _unit(imported)
        why = (
            "a library package imports the command line"
            if unit in LAYERS[-1]
            else f"floor {mine} ({_unit(module)}) imports floor {theirs} ({unit})"
        )
        out.append(Violation(path, line, module, imported, why))
    return out


def check_tree(root: Path) -> list[Violation]:
    """Check every module of the package at ``root`` (the ``aatc`` folder)."""
    out = []
    for file in sorted(root.rglob("*.py")):
        rel = file.relative_to(root.parent).with_suffix("")
        is_package = rel.name == "__init__"
        parts = rel.parts[:-1] if is_package else rel.parts
        out += check_source(
            file.read_text(encoding="utf-8"), ".".join(parts), str(file), is_package
        )
    return out
