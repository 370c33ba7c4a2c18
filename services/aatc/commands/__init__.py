"""The ``aatc`` command line: every sub-command, grouped the way people look for them.

* people flying scenarios: ``run``, ``validate``, ``viz``, ``live``, ``serve``,
  ``tune``, ``import airspace|adsb|bluesky``, ``export``, ``adsb-feed``,
  ``airspace add|remove`` (live no-fly zones), ``scenario generate``;
* global navigation: ``precompute``, ``route``, ``synth-nfz``;
* operators: ``cluster up|down|status|drill``, ``node
  frontend|backend|planner|router|probe``, ``certs``;
* benchmarks: ``bench suite|grid|plan|global|region|viz|load``.

Each group's code is a module of this package (``fly``, ``viz``, ``data``, ``formats``,
``navigation``, ``tune``, ``cluster``, ``security``, ``bench``, ``loadtest``,
``airspace``);
``COMMANDS`` says which module sets up which command, and only the module of the
command being run is imported, so ``aatc --help`` loads none of the libraries.
The spellings of before the groups keep working: ``ALIASES`` rewrites them
(``aatc grid-bench`` is ``aatc bench grid``, ``aatc frontend`` is ``aatc node
frontend``...).

Commands only parse arguments, call the library and print; every expected
failure becomes one line and an exit code (``aatc.commands.errors``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import textwrap
from collections.abc import Sequence
from typing import NamedTuple

from aatc import __version__
from aatc.commands.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, UserError, map_errors
from aatc.commands.parsing import NumberFriendlyParser

__all__ = ["ALIASES", "COMMANDS", "Command", "Group", "build_parser", "main", "resolve_aliases"]


class Command(NamedTuple):
    """A sub-command: ``aatc.commands.<module>.<setup>(parser)`` adds its arguments and
    sets ``func(args) -> int``."""

    module: str
    setup: str
    help: str

    def configure(self, parser: argparse.ArgumentParser) -> None:
        module = importlib.import_module(f"aatc.commands.{self.module}")
        getattr(module, self.setup)(parser)


class Group(NamedTuple):
    """A command of sub-commands (``aatc bench ...``)."""

    help: str
    commands: dict[str, Command]


#: Every command, in the sections ``aatc --help`` shows.
SECTIONS: dict[str, dict[str, Command | Group]] = {
    "fly scenarios and look at them": {
        "run": Command(
            "fly", "add_run", "fly scenarios through the bench; print and write the report"
        ),
        "validate": Command("fly", "add_validate", "check scenario files; print every problem"),
        "viz": Command("viz", "add_viz", "serve the visualiser: play event logs in 2D and 3D"),
        "live": Command(
            "viz", "add_live", "fly a scenario in real time, watched in the visualiser"
        ),
        "serve": Command("fly", "add_serve", "a Zenoh router and the drone service in one process"),
        "tune": Command("tune", "add_tune", "tune the APF constants with the genetic algorithm"),
        "import": Group(
            "import real airspace or ADS-B traffic",
            {
                "airspace": Command(
                    "data", "add_airspace", "airspace file -> no-fly zones (GeoJSON)"
                ),
                "adsb": Command(
                    "data", "add_adsb", "ADS-B tracks -> mannedAviation entries (JSON)"
                ),
                "bluesky": Command(
                    "formats", "add_bluesky", "BlueSky .scn traffic -> mannedAviation entries"
                ),
            },
        ),
        "export": Command(
            "formats", "add_export", "flown tracks or a scenario out, for GIS and simulators"
        ),
        "adsb-feed": Command(
            "formats", "add_adsb_feed", "publish a receiver's live ADS-B traffic to the service"
        ),
        "airspace": Group(
            "live no-fly zones of a running service (the operator's)",
            {
                "add": Command(
                    "airspace", "add_add", "add or change a live no-fly zone at run time"
                ),
                "remove": Command("airspace", "add_remove", "remove a live no-fly zone"),
            },
        ),
        "scenario": Group(
            "make scenarios",
            {
                "generate": Command("data", "add_generate", "delivery missions over real airspace"),
            },
        ),
    },
    "global navigation": {
        "precompute": Command(
            "navigation", "add_precompute", "patch-edge cost matrices of a box into a store"
        ),
        "route": Command("navigation", "add_route", "one long-range route from a patch store"),
        "synth-nfz": Command(
            "navigation", "add_synth", "write a reproducible synthetic NFZ GeoJSON"
        ),
    },
    "operate a cluster": {
        "cluster": Group(
            "start, stop, inspect or drill the local cluster",
            {
                "up": Command("cluster", "add_up", "start every node of the cluster config"),
                "down": Command("cluster", "add_down", "stop the nodes cluster up started"),
                "store": Command(
                    "cluster", "add_store", "precompute a region cluster's patch store"
                ),
                "status": Command(
                    "cluster", "add_status", "the nodes cluster up started, alive or not"
                ),
                "drill": Command(
                    "cluster", "add_drill", "fly a scenario against the cluster with a fault"
                ),
            },
        ),
        "node": Group(
            "run one node of a cluster",
            {
                "frontend": Command("cluster", "add_frontend", "a geo frontend of the cluster"),
                "backend": Command(
                    "cluster", "add_backend", "one member of an area pair of the cluster"
                ),
                "planner": Command(
                    "cluster", "add_planner", "a global planner replica over a patch store"
                ),
                "router": Command(
                    "cluster", "add_router", "one router of the cluster (serves the table)"
                ),
                "probe": Command(
                    "cluster", "add_probe", "health check of one cluster node (exit 0: up)"
                ),
            },
        ),
        "certs": Command("security", "add_certs", "the CA, certificates, ACL and Zenoh configs"),
    },
    "benchmarks": {
        "bench": Group(
            "benchmarks of the bench, planners, visualiser and service",
            {
                "suite": Command("fly", "add_bench_suite", "wall time of the in-process bench"),
                "grid": Command(
                    "bench", "add_grid", "Moving AI maps: every problem against its optimum"
                ),
                "plan": Command("bench", "add_plan", "the 2017 planner study on a 40 km grid"),
                "global": Command(
                    "navigation", "add_global_bench", "a precomputed region's routes vs exact"
                ),
                "region": Command("navigation", "add_global_region", "a named region end to end"),
                "viz": Command("bench", "add_viz_bench", "the visualiser loading an N-drone log"),
                "load": Command(
                    "loadtest", "add_loadtest", "real-time load test: N drones at 1 Hz"
                ),
            },
        ),
    },
}

#: Every top-level command by name.
COMMANDS: dict[str, Command | Group] = {
    name: entry for section in SECTIONS.values() for name, entry in section.items()
}

#: The spellings of before the groups (scripts, docker-compose.yml and the docs use
#: them): the words an old command line starts with -> the words they stand for.
ALIASES: dict[tuple[str, ...], tuple[str, ...]] = {
    ("bench-suite",): ("bench", "suite"),
    ("grid-bench",): ("bench", "grid"),
    ("plan-bench",): ("bench", "plan"),
    ("global-bench",): ("bench", "global"),
    ("global-region",): ("bench", "region"),
    ("viz-bench",): ("bench", "viz"),
    ("loadtest",): ("bench", "load"),
    ("frontend",): ("node", "frontend"),
    ("backend",): ("node", "backend"),
    ("planner",): ("node", "planner"),
    ("cluster-router",): ("node", "router"),
    ("probe",): ("node", "probe"),
    ("drill",): ("cluster", "drill"),
}


#: ``aatc cluster`` took its action as a positional argument once, so its options could
#: come first (``aatc cluster --config X up``); the action is a sub-command now.
_CLUSTER_ACTIONS = ("up", "down", "status")


def resolve_aliases(argv: Sequence[str]) -> list[str]:
    """``argv`` in today's spelling: an old command's words replaced by the new ones."""
    args = list(argv)
    if args[:1] == ["cluster"] and len(args) > 2 and args[1].startswith("-"):
        at = next((i for i, a in enumerate(args) if a in _CLUSTER_ACTIONS), None)
        if at is not None:
            return ["cluster", args[at], *args[1:at], *args[at + 1 :]]
    for old in sorted(ALIASES, key=len, reverse=True):
        if tuple(args[: len(old)]) == old:
            return [*ALIASES[old], *args[len(old) :]]
    return args


def _chosen(argv: Sequence[str]) -> tuple[str, ...]:
    """The command ``argv`` names: (top,), (group, sub), or () for none."""
    words = [a for a in argv if not a.startswith("-")]
    if not words or words[0] not in COMMANDS:
        return ()
    entry = COMMANDS[words[0]]
    if isinstance(entry, Command):
        return (words[0],)
    rest = [a for a in argv[argv.index(words[0]) + 1 :] if a in entry.commands]
    return (words[0], rest[0]) if rest else (words[0],)


def _overview() -> str:
    lines = []
    for title, entries in SECTIONS.items():
        lines.append(f"{title}:")
        for name, entry in entries.items():
            if isinstance(entry, Group):
                for child, cmd in entry.commands.items():
                    lines.append(f"  {name + ' ' + child:<20} {cmd.help}")
            else:
                lines.append(f"  {name:<20} {entry.help}")
        lines.append("")
    old = ", ".join(f"{' '.join(k)} (= {' '.join(v)})" for k, v in ALIASES.items())
    lines += textwrap.wrap(f"The older spellings still work: {old}.", 88)
    lines.append("`aatc COMMAND --help` describes each command.")
    return "\n".join(lines)


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser of ``aatc``; only the command ``argv`` names gets its arguments (the
    others' modules are not imported)."""
    chosen = _chosen(argv)
    parser = NumberFriendlyParser(
        prog="aatc",
        usage="aatc [-h] [--version] COMMAND ...",
        description="Autonomous air traffic control for drones",
        epilog=_overview(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"aatc {__version__}")
    sub = parser.add_subparsers(metavar="COMMAND", help=argparse.SUPPRESS)
    for name, entry in COMMANDS.items():
        p = sub.add_parser(name, prog=f"aatc {name}", help=entry.help, description=entry.help)
        if isinstance(entry, Command):
            if chosen == (name,):
                entry.configure(p)
            continue
        p.set_defaults(group_parser=p)
        group = p.add_subparsers(metavar="WHAT")
        for child, cmd in entry.commands.items():
            cp = group.add_parser(
                child, prog=f"aatc {name} {child}", help=cmd.help, description=cmd.help
            )
            if chosen == (name, child):
                cmd.configure(cp)
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "aatc") -> int:
    """Run one command line; the exit code (2 and one line on stderr for bad input)."""
    args_in = resolve_aliases(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_in)
    args = parser.parse_args(args_in)
    func = getattr(args, "func", None)
    if func is None:
        (getattr(args, "group_parser", None) or parser).print_help()
        return EXIT_BAD_INPUT
    try:
        with map_errors():
            return int(func(args))
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
