"""Helpers shared by the command modules: loading scenarios and constants, and the one
place that decides where the service runs (in process, an embedded dev node, or the
routers given with ``--connect``)."""

from __future__ import annotations

import argparse
import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aatc.commands.errors import ErrorRule, UserError, ask_for_the_service, map_errors

__all__ = [
    "CHECKOUT",
    "OVER_ZENOH",
    "Service",
    "add_service_arguments",
    "checkout_path",
    "environment",
    "load_constants",
    "load_scenarios",
    "load_sourced_scenarios",
    "log_to_stderr",
    "open_service",
]

#: While flying over Zenoh, a bad config is as likely a wrong router as a wrong file:
#: ``map_errors(also=OVER_ZENOH)`` adds the question to ask to its message.
OVER_ZENOH = (ErrorRule("aatc.config:ConfigError", message=ask_for_the_service),)


def load_scenarios(paths: Sequence[str]) -> list[Any]:
    """Every scenario of every file; all the files' problems in one error."""
    from aatc.scenario.io import ScenarioError
    from aatc.scenario.io import load_scenarios as load

    scenarios: list[Any] = []
    errors: list[str] = []
    for path in paths:
        try:
            scenarios.extend(load(path))
        except ScenarioError as exc:
            errors.append(str(exc))
    if errors:
        raise UserError("invalid scenario(s):\n" + "\n".join(errors))
    return scenarios


def load_sourced_scenarios(paths: Sequence[str]) -> list[tuple[str, str, Any]]:
    """Every scenario of every file as (file, JSON path prefix, scenario): the prefix is
    ``""`` for a file of one scenario, ``"[i]."`` for the i-th of an array file (as the
    loader's own messages spell it); all the files' problems in one error."""
    from aatc.scenario.io import ScenarioError
    from aatc.scenario.io import load_scenarios as load

    out: list[tuple[str, str, Any]] = []
    errors: list[str] = []
    for path in paths:
        try:
            found = load(path)
        except ScenarioError as exc:
            errors.append(str(exc))
            continue
        many = len(found) > 1 or _is_array_file(path)
        out.extend((path, f"[{i}]." if many else "", sc) for i, sc in enumerate(found))
    if errors:
        raise UserError("invalid scenario(s):\n" + "\n".join(errors))
    return out


def _is_array_file(path: str) -> bool:
    """Whether a scenario file (already read once, so readable) holds a JSON array."""
    with open(path, "rb") as fh:
        head = fh.read(4096).lstrip(b"\xef\xbb\xbf \t\r\n")
    return head.startswith(b"[")


def load_constants(path: str | None) -> Any:
    """The APF constants book of ``path`` (one set, or a default plus sets per drone
    class: ``docs/tuning.md``); the built-in one without a path."""
    from aatc.reactive.constants import ConstantsBook

    if path is None:
        return ConstantsBook()
    with map_errors():
        return ConstantsBook.load(path)


def environment(scenario: Any) -> Any:
    """The service's environment (grid, planners) of ``scenario``."""
    from aatc.service.environment import Environment

    with map_errors(f"scenario {scenario.name!r}"):
        return Environment.from_scenario(scenario)


def log_to_stderr() -> None:
    """The nodes' log lines, timestamped, on stderr."""
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )


def add_service_arguments(p: argparse.ArgumentParser, default: str) -> None:
    """``--inproc`` | ``--connect ENDPOINT...``, and ``--config``: where the service is."""
    how = p.add_mutually_exclusive_group()
    how.add_argument(
        "--inproc",
        action="store_true",
        help=f"drive the service core in this process (no Zenoh); default: {default}",
    )
    how.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="fly against the service at this router endpoint (repeat for every router), "
        "e.g. tcp/127.0.0.1:7447",
    )
    p.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")


@dataclass(frozen=True)
class Service:
    """Where a command's scenarios are flown: ``endpoints`` None is in this process."""

    endpoints: list[str] | None
    config_file: str | None
    where: str

    @property
    def inproc(self) -> bool:
        return self.endpoints is None


def open_service(args: argparse.Namespace, stack: contextlib.ExitStack) -> Service:
    """The service ``args`` asks for (``add_service_arguments``): in process with
    ``--inproc``, the routers of ``--connect``, else an embedded dev node, closed with
    ``stack``."""
    if args.inproc:
        return Service(None, None, "in process (no Zenoh)")
    if args.connect:
        return Service(list(args.connect), args.config, f"over Zenoh at {', '.join(args.connect)}")
    from aatc.nodes.devnode import DevNode

    with map_errors():
        node = stack.enter_context(DevNode.local(config_file=args.config))
    endpoints = list(node.endpoints)
    where = f"embedded dev node over Zenoh at {', '.join(endpoints)}"
    return Service(endpoints, args.config, where)


#: The repository checkout this package runs from, if it does (not from a wheel).
CHECKOUT = Path(__file__).resolve().parents[3]


def checkout_path(given: str | None, default: str, flag: str, instead: str | None = None) -> Path:
    """The file or folder the user gave, else the repository's own ``default`` (relative to
    the working directory, then to the checkout this package is in).  Installed from a
    wheel there is no checkout: the error then says exactly what to pass (``instead``,
    or ``flag PATH``)."""
    if given is not None:
        return Path(given)
    for base in (Path.cwd(), CHECKOUT):
        candidate = base / default
        if candidate.exists():
            return candidate
    raise UserError(
        f"{flag}: the default, {default}, is part of a checkout of the AATC repository and "
        f"there is none here (an installed package has no {default}): pass "
        f"{instead or flag + ' PATH'}"
    )
