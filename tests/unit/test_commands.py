"""The command line's wing: groups, old spellings, errors, the cost of ``--help``."""

from __future__ import annotations

import importlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

import aatc
from aatc.commands import (
    ALIASES,
    COMMANDS,
    Command,
    Group,
    build_parser,
    common,
    main,
    resolve_aliases,
)
from aatc.commands.errors import (
    ERROR_TABLE,
    EXIT_BAD_INPUT,
    ErrorRule,
    InputError,
    UserError,
    map_errors,
    translate,
)
from aatc.progress import Progress

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "services")}

#: The fewest arguments each aliased command parses with.
MINIMAL: dict[tuple[str, ...], list[str]] = {
    ("bench", "suite"): ["s.json"],
    ("bench", "grid"): ["--map", "m.map", "--scen", "m.scen"],
    ("bench", "plan"): [],
    ("bench", "global"): ["--store", "d", "--nfz", "n.geojson", "--bbox", "0,0,1,1"],
    ("bench", "region"): ["london-oxford", "--synthetic", "--out", "o"],
    ("bench", "viz"): [],
    ("bench", "load"): [],
    ("node", "frontend"): ["--config", "c.json5"],
    ("node", "backend"): ["--config", "c.json5", "--area", "a1", "--role", "active"],
    ("node", "planner"): [],
    ("node", "router"): ["--config", "c.json5", "--index", "0"],
    ("node", "probe"): ["--config", "c.json5", "router", "0"],
    ("cluster", "drill"): ["kill-active"],
}


def _parse(argv: list[str]):  # type: ignore[no-untyped-def]
    argv = resolve_aliases(argv)
    return build_parser(argv).parse_args(argv)


@pytest.mark.parametrize("old", sorted(ALIASES), ids=lambda k: " ".join(k))
def test_an_old_spelling_reaches_the_same_handler_with_the_same_arguments(
    old: tuple[str, ...],
) -> None:
    new = ALIASES[old]
    extra = MINIMAL[new]
    assert resolve_aliases([*old, *extra]) == [*new, *extra]
    by_old, by_new = _parse([*old, *extra]), _parse([*new, *extra])
    assert by_old.func is by_new.func
    drop = ("group_parser",)  # a parser object of each build
    assert {k: v for k, v in vars(by_old).items() if k not in drop} == {
        k: v for k, v in vars(by_new).items() if k not in drop
    }


def test_every_alias_names_a_command_of_the_table() -> None:
    assert set(ALIASES.values()) == set(MINIMAL)
    for group, sub in ALIASES.values():
        entry = COMMANDS[group]
        assert isinstance(entry, Group) and sub in entry.commands


def test_every_command_of_the_table_sets_up_its_parser() -> None:
    for name, entry in COMMANDS.items():
        subs = entry.commands.items() if isinstance(entry, Group) else [("", entry)]
        for sub, cmd in subs:
            assert isinstance(cmd, Command)
            module = importlib.import_module(f"aatc.commands.{cmd.module}")
            assert callable(getattr(module, cmd.setup)), f"{name} {sub}: {cmd.setup}"


def test_aliases_leave_other_command_lines_alone() -> None:
    assert resolve_aliases(["run", "drill"]) == ["run", "drill"]
    assert resolve_aliases(["cluster", "up"]) == ["cluster", "up"]
    assert resolve_aliases([]) == []


def test_the_cluster_actions_old_order_with_options_first_still_parses() -> None:
    old = ["cluster", "--config", "c.json5", "--logs", "L", "status"]
    assert resolve_aliases(old) == ["cluster", "status", "--config", "c.json5", "--logs", "L"]
    args = build_parser(resolve_aliases(old)).parse_args(resolve_aliases(old))
    assert (args.config, args.logs) == ("c.json5", "L")
    assert args.func is build_parser(["cluster", "status"]).parse_args(["cluster", "status"]).func


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"aatc {aatc.__version__}"


def test_no_command_or_a_group_alone_prints_help_and_exits_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main([]) == EXIT_BAD_INPUT
    assert "benchmarks:" in capsys.readouterr().out
    assert main(["bench"]) == EXIT_BAD_INPUT
    assert "suite" in capsys.readouterr().out


def test_a_user_error_is_one_line_and_its_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cluster", "drill", "no-such-drill"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("aatc: error: unknown drill 'no-such-drill'")
    assert err.count("\n") == 1


def test_python_m_aatc_answers_help_and_the_old_module_too() -> None:
    for module in ("aatc", "aatc.cli"):
        res = subprocess.run(
            [sys.executable, "-m", module, "--help"], capture_output=True, text=True, env=ENV
        )
        assert res.returncode == 0, res.stderr
        assert "operate a cluster:" in res.stdout and "bench plan" in res.stdout


def test_help_loads_none_of_the_heavy_libraries() -> None:
    code = (
        "import sys\n"
        "from aatc.commands import build_parser\n"
        "for argv in ([], ['--help'], ['bench'], ['node', '--help']):\n"
        "    build_parser(argv).format_help()\n"
        "heavy = {'numba', 'zenoh', 'scipy', 'numpy', 'shapely', 'matplotlib'}\n"
        "loaded = sorted(heavy & set(sys.modules))\n"
        "assert not loaded, loaded\n"
        "mine = sorted(m for m in sys.modules if m.startswith('aatc.') and\n"
        "              m not in ('aatc.commands', 'aatc.commands.errors',\n"
        "                        'aatc.commands.parsing'))\n"
        "assert not mine, mine\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV)
    assert res.returncode == 0, res.stderr


def test_a_command_imports_only_its_own_module() -> None:
    code = (
        "import sys\n"
        "from aatc.commands import build_parser\n"
        "build_parser(['validate', 'x.json'])\n"
        "mods = {m for m in sys.modules if m.startswith('aatc.commands.')}\n"
        "want = {'aatc.commands.errors', 'aatc.commands.parsing', 'aatc.commands.fly',\n"
        "        'aatc.commands.common'}\n"
        "assert mods == want, mods\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV)
    assert res.returncode == 0, res.stderr


# --- the error table ---------------------------------------------------------------------


def _instance(cls: type[BaseException]) -> BaseException:
    from aatc.scenario.io import ScenarioError, ScenarioIssue

    if issubclass(cls, ScenarioError):
        return cls([ScenarioIssue("drones[0]", "boom")], "s.json")
    try:
        return cls("boom")
    except TypeError:  # WireError, ServiceError: (code, message)
        return cls("bad_thing", "boom")


@pytest.mark.parametrize("rule", ERROR_TABLE, ids=lambda r: r.where)
def test_map_errors_turns_each_library_exception_into_its_message_and_code(
    rule: ErrorRule,
) -> None:
    module_name, _, name = rule.where.partition(":")
    cls = getattr(importlib.import_module(module_name), name)
    exc = _instance(cls)
    with pytest.raises(UserError) as caught, map_errors():
        raise exc
    assert caught.value.exit_code == rule.exit_code
    assert str(caught.value) == rule.message(exc)
    assert "boom" in str(caught.value)
    with pytest.raises(UserError) as caught, map_errors("scenario 'x'"):
        raise exc
    assert str(caught.value) == f"scenario 'x': {rule.message(exc)}"


def test_the_messages_that_say_more_than_the_exception() -> None:
    from aatc.client.core import ConnectError, ServiceError

    assert str(translate(ConnectError("no router at tcp/h:1"))) == (
        "no router at tcp/h:1 (is `aatc serve` running there?)"
    )
    assert str(translate(ServiceError("bad_env", "no such area"))) == (
        "the service refused it: no such area"
    )


def test_map_errors_lets_everything_else_through_and_is_a_decorator() -> None:
    with pytest.raises(RuntimeError), map_errors():
        raise RuntimeError("a bug stays a traceback")
    with pytest.raises(UserError, match=r"^as it was$"), map_errors("ignored"):
        raise UserError("as it was")

    @map_errors(also=(ErrorRule("builtins:ValueError", exit_code=5),))
    def parse() -> None:
        raise ValueError("not a number")

    with pytest.raises(UserError) as caught:
        parse()
    assert caught.value.exit_code == 5 and str(caught.value) == "not a number"


def test_a_rule_of_a_module_not_loaded_matches_nothing_and_imports_nothing() -> None:
    rule = ErrorRule("aatc.no_such_module:Nope")
    assert rule.exception_class() is None
    assert "aatc.no_such_module" not in sys.modules
    assert InputError is UserError


def test_a_default_of_a_checkout_says_what_to_pass_when_absent(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(common, "CHECKOUT", tmp_path)
    with pytest.raises(UserError, match="pass --zones-from PATH"):
        common.checkout_path(None, "scenarios", "--zones-from")
    assert common.checkout_path("mine", "scenarios", "--zones-from") == Path("mine")
    (tmp_path / "scenarios").mkdir()
    assert common.checkout_path(None, "scenarios", "--zones-from") == tmp_path / "scenarios"


def test_the_repository_defaults_are_found_from_anywhere_in_a_checkout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    found = common.checkout_path(None, "deploy/cluster.local.json5", "--config")
    assert found == ROOT / "deploy" / "cluster.local.json5"


# --- the progress bar --------------------------------------------------------------------


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_quiet_off_a_terminal_unless_asked_for_lines() -> None:
    quiet = io.StringIO()
    bar = Progress("job", 20, "steps", quiet)
    for _ in range(20):
        bar.advance()
    bar.close()
    assert quiet.getvalue() == ""

    log = io.StringIO()
    bar = Progress("job", 20, "steps", log, log_lines=True)
    for _ in range(20):
        bar.advance()
    lines = log.getvalue().splitlines()
    assert 10 <= len(lines) <= 12 and lines[-1].startswith("job [" + "#" * 30 + "] 20/20 steps")


def test_progress_redraws_one_line_on_a_terminal_and_steps_aside_for_output(
    capsys: pytest.CaptureFixture[str],
) -> None:
    tty = _Terminal()
    bar = Progress("aatc run", 2, "scenarios", tty)
    bar.note("crossing")
    bar.print("a table")
    bar.advance()
    bar.advance(extra="done")
    out = tty.getvalue()
    assert out.count("\r\x1b[K") >= 3 and out.endswith("2/2 scenarios, done\n")
    assert "1/2 scenarios" in out
    assert capsys.readouterr().out == "a table\n"


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["run", "scenarios/demo.json", "--command-deadline-s", "0"], "--command-deadline-s"),
        (["run", "scenarios/demo.json", "--command-deadline-s", "nan"], "--command-deadline-s"),
        (["cluster", "drill", "kill-active", "--after-fault-s", "-5"], "--after-fault-s"),
    ],
)
def test_a_deadline_or_window_that_is_not_positive_is_refused_by_name(
    argv: list[str], flag: str, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert flag in err and "> 0" in err, err


def test_the_health_probe_reads_its_endpoints_without_the_heavy_libraries() -> None:
    # Every container runs the probe every few seconds: it must not pay for numpy, the
    # assignment table or cryptography (about 0.9 s of CPU a probe before, 0.3 s after).
    code = (
        "import sys\n"
        "from aatc.nodes.endpoints import read_endpoints\n"
        "routers, security = read_endpoints('deploy/cluster.compose.json5')\n"
        "assert routers and all(r.startswith('tls/') for r in routers), routers\n"
        "assert security is not None\n"
        "loaded = sorted({'numpy', 'cryptography', 'shapely', 'aatc.geo'} & set(sys.modules))\n"
        "assert not loaded, loaded\n"
    )
    root = Path(__file__).resolve().parents[2]
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=root
    )
    assert res.returncode == 0, res.stderr
