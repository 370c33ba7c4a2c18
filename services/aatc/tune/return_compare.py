"""Fly scenarios under each return term (``returnMode``) and compare them.

    python -m aatc.tune.return_compare [--constants FILE] [--json OUT] SCENARIO...

Each scenario is flown in process (as ``aatc run --inproc``) once per return
mode, with the given constants (default: the built-in set) and only
``return_mode`` changed.  Per scenario and mode it prints the drones that
reached their goals, the total energy, the losses of separation, the NFZ
intrusions and the heading reversals near no-fly zones
(``aatc.bench.oscillation``: of the commanded velocity, and of the flown one),
then the totals over the tuner's training and validation scenarios
(``aatc.tune.split``) and over everything flown.  ``docs/tuning.md`` holds
the table this printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from aatc.bench.inproc import fly_inproc
from aatc.bench.oscillation import oscillations_of_log
from aatc.reactive.constants import RETURN_MODES, APFConstants, ConstantsBook
from aatc.scenario.io import load_scenarios
from aatc.service.environment import Environment
from aatc.tune.split import TRAIN, VALIDATE

__all__ = ["compare", "main"]

_FIELDS = ("reached", "reachable", "drones", "energy_kj", "los", "nfz", "osc_cmd", "osc_flown")


def _with_mode(book: ConstantsBook, mode: str) -> ConstantsBook:
    classes = {k: replace(c, return_mode=mode) for k, c in book.classes.items()}
    return ConstantsBook(replace(book.default, return_mode=mode), classes)


def compare(
    paths: list[str], book: ConstantsBook, modes: tuple[str, ...] = RETURN_MODES, log=None
) -> list[dict[str, Any]]:
    """One row per scenario and mode (see the module docstring)."""
    rows = []
    for path in paths:
        for sc in load_scenarios(path):
            env = Environment.from_scenario(sc)
            to_local = env.frame.to_local
            for mode in modes:
                t0 = time.perf_counter()
                run = fly_inproc(sc, _with_mode(book, mode), env=env)
                wall = time.perf_counter() - t0
                r = run.report
                row = {
                    "scenario": sc.name,
                    "file": Path(path).name,
                    "mode": mode,
                    "drones": r["drones_total"],
                    "reached": r["drones_reached"],
                    "reachable": sum(not d["expect_unreachable"] for d in r["drones"]),
                    "energy_kj": r["total_energy_j"] / 1000.0,
                    "los": r["losses_of_separation"],
                    "nfz": r["nfz_intrusions"],
                    "osc_cmd": int(oscillations_of_log(run.log, env.nfz, to_local).sum()),
                    "osc_flown": int(
                        oscillations_of_log(run.log, env.nfz, to_local, velocity="flown").sum()
                    ),
                    "wall_s": round(wall, 2),
                }
                rows.append(row)
                if log is not None:
                    print(
                        f"{sc.name} [{mode}]: {row['reached']}/{row['drones']} reached, "
                        f"{row['energy_kj']:.1f} kJ, los {row['los']}, nfz {row['nfz']}, "
                        f"osc {row['osc_cmd']} (flown {row['osc_flown']}), {wall:.1f} s",
                        file=log,
                        flush=True,
                    )
    return rows


def totals(rows: list[dict[str, Any]], files: tuple[str, ...] | None) -> dict[str, dict]:
    """Per mode, the sums of ``_FIELDS`` over the rows of ``files`` (None: all)."""
    out: dict[str, dict] = {}
    for row in rows:
        if files is not None and row["file"] not in files:
            continue
        acc = out.setdefault(row["mode"], dict.fromkeys(_FIELDS, 0) | {"scenarios": 0})
        acc["scenarios"] += 1
        for k in _FIELDS:
            acc[k] += row[k]
    return out


def markdown(rows: list[dict[str, Any]]) -> str:
    head = (
        "| scenarios | returnMode | reached / reachable (of drones) | energy kJ | "
        "losses of sep. | NFZ intrusions | reversals near NFZs (command) | (flown) |\n"
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    )
    lines = [head]
    groups = [(r["scenario"], (r["file"],)) for r in rows if r["mode"] == rows[0]["mode"]]
    groups += [("**training**", TRAIN), ("**validation**", VALIDATE), ("**all**", None)]
    for name, files in groups:
        for mode, t in totals(rows, files).items():
            lines.append(
                f"| {name} | `{mode}` | {t['reached']} / {t['reachable']} ({t['drones']}) | "
                f"{t['energy_kj']:,.1f} | {t['los']} | {t['nfz']} | {t['osc_cmd']} | "
                f"{t['osc_flown']} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m aatc.tune.return_compare", description=__doc__)
    ap.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    ap.add_argument("--constants", help="constants file (default: built-in); returnMode is set")
    ap.add_argument("--json", help="write the rows here as JSON")
    args = ap.parse_args(argv)
    book = ConstantsBook.load(args.constants) if args.constants else ConstantsBook(APFConstants())
    rows = compare(args.scenarios, book, log=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
