"""What the command line says when something goes wrong, and with which exit code.

A command never shows a traceback for a failure the user can fix.  It raises
``UserError`` (one line, exit code 2 unless the error says otherwise), or lets a
library exception escape a ``map_errors`` block, which turns it into a
``UserError`` by the one table below, ``ERROR_TABLE``: each library exception
class, the exit code and how its message reads.

The table names classes by ``"module:Class"`` and never imports them: an
exception can only be an instance of a class whose module is already loaded, so
``map_errors`` looks only at modules in ``sys.modules`` and ``aatc --help``
loads none of the libraries.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import NamedTuple

__all__ = [
    "ERROR_TABLE",
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_UNROUTED",
    "EXIT_UNSAFE",
    "OS_ERRORS",
    "ErrorRule",
    "InputError",
    "UserError",
    "ask_for_the_service",
    "map_errors",
    "translate",
]

EXIT_OK = 0
#: The run completed but a drone died or entered a no-fly zone.
EXIT_UNSAFE = 1
#: Bad input: the scenario, constants or arguments are wrong.
EXIT_BAD_INPUT = 2
#: The run was safe, but a drone had no route and the scenario did not expect that.
EXIT_UNROUTED = 3
#: Ctrl-C or SIGTERM (the shell's 128 + SIGINT).
EXIT_INTERRUPTED = 130


class UserError(Exception):
    """A failure the user can fix: printed as one clear line, exit code ``exit_code``."""

    def __init__(self, message: str, exit_code: int = EXIT_BAD_INPUT) -> None:
        super().__init__(message)
        self.exit_code = exit_code


#: The name the command modules and their tests have always used.
InputError = UserError


def _message(exc: BaseException) -> str:
    return str(exc)


def ask_for_the_service(exc: BaseException) -> str:
    """A failure to reach the service, with the question to ask oneself."""
    return f"{exc} (is `aatc serve` running there?)"


def _refused(exc: BaseException) -> str:
    return f"the service refused it: {getattr(exc, 'message', exc)}"


def _needs_a_store(exc: BaseException) -> str:
    return (
        f"{exc}: fly it with aatc run --inproc --store STORE (the long-range planner over a "
        "patch store; built from the scenario when STORE holds none)"
    )


def _os_error(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    return str(exc)


class ErrorRule(NamedTuple):
    """One library exception class (``"module:Class"``, subclasses included) and what
    the user is told: ``message(exc)``, with exit code ``exit_code``."""

    where: str
    exit_code: int = EXIT_BAD_INPUT
    message: Callable[[BaseException], str] = _message

    def exception_class(self) -> type[BaseException] | None:
        """The class if its module is loaded (else no exception can be one of it)."""
        module_name, _, name = self.where.partition(":")
        module = sys.modules.get(module_name)
        cls = getattr(module, name, None) if module is not None else None
        return cls if isinstance(cls, type) and issubclass(cls, BaseException) else None


#: Every library failure a command lets through, first match wins (subclasses first).
ERROR_TABLE: tuple[ErrorRule, ...] = (
    # inputs: scenarios, constants, areas, airspace and traffic files
    ErrorRule("aatc.scenario.io:ScenarioError"),
    ErrorRule("aatc.reactive.constants:ConstantsError"),
    ErrorRule("aatc.service.environment:RegionTooLargeError", message=_needs_a_store),
    ErrorRule("aatc.planning.grid:GridError"),
    ErrorRule("aatc.scenario.airspace:AirspaceError"),
    ErrorRule("aatc.scenario.adsb:AdsbError"),
    ErrorRule("aatc.scenario.generate:GenerateError"),
    # configuration and the wire (SecurityError is a ConfigError)
    ErrorRule("aatc.config:ConfigError"),
    ErrorRule("aatc.wire.messages:WireError"),
    # reaching the service
    ErrorRule("aatc.client.core:ConnectError", message=ask_for_the_service),
    ErrorRule("aatc.client.core:ServiceUnavailableError", message=ask_for_the_service),
    ErrorRule("aatc.client.core:ServiceError", message=_refused),
    # global navigation and the planner benchmarks
    ErrorRule("aatc.planning.movingai:MovingAIError"),
    ErrorRule("aatc.planning.nfzset:NfzError"),
    ErrorRule("aatc.planning.store:StoreError"),
    # tuning, security, the visualiser's benchmark, the load test
    ErrorRule("aatc.tune.runner:TuneError"),
    ErrorRule("aatc.security.identities:IdentityError"),
    ErrorRule("aatc.security.bundle:BundleError"),
    ErrorRule("aatc.viz.browser:BrowserUnavailableError"),
    ErrorRule("aatc.loadgen.engine:LoadError"),
    ErrorRule("aatc.loadgen.missions:MissionError"),
)

#: For blocks that read or write files the user named: the file and the reason.
OS_ERRORS = ErrorRule("builtins:OSError", message=_os_error)


def translate(
    exc: BaseException, rules: Sequence[ErrorRule] = ERROR_TABLE, context: str | None = None
) -> UserError | None:
    """The ``UserError`` the first rule matching ``exc`` gives, or None."""
    if isinstance(exc, UserError):
        return None
    for rule in rules:
        cls = rule.exception_class()
        if cls is not None and isinstance(exc, cls):
            text = rule.message(exc)
            return UserError(f"{context}: {text}" if context else text, rule.exit_code)
    return None


@contextmanager
def map_errors(
    context: str | None = None,
    *,
    rules: Sequence[ErrorRule] = ERROR_TABLE,
    also: Sequence[ErrorRule] = (),
) -> Iterator[None]:
    """Within the block, a library exception of ``rules`` (the table) or ``also`` (rules
    of this block only, tried first) becomes a ``UserError``, its message after
    ``context + ": "`` when a context is given.  Usable as a decorator too."""
    try:
        yield
    except Exception as exc:
        mapped = translate(exc, (*also, *rules), context)
        if mapped is None:
            raise
        raise mapped from None
