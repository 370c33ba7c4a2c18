"""The documented train/validation split covers the suite exactly once."""

from __future__ import annotations

import re
from pathlib import Path

from aatc.tune.split import TRAIN, VALIDATE

ROOT = Path(__file__).resolve().parents[2]


def test_split_partitions_the_scenario_suite() -> None:
    suite = {p.name for p in (ROOT / "scenarios").glob("*.json")}
    assert not set(TRAIN) & set(VALIDATE)
    assert set(TRAIN) | set(VALIDATE) == suite
    assert len(TRAIN) == len(set(TRAIN)) and len(VALIDATE) == len(set(VALIDATE))
    # About a third held out: enough to judge, most left to tune on.
    assert 0.25 <= len(VALIDATE) / len(suite) <= 0.4


def _braced(line: str) -> set[str]:
    """The file names of a ``scenarios/{a,b,c}.json`` brace list."""
    m = re.search(r"scenarios/\{([^}]*)\}\.json", line)
    assert m, line
    return {f"{name.strip()}.json" for name in m.group(1).split(",")}


def test_docs_give_the_same_split() -> None:
    lines = (ROOT / "docs" / "tuning.md").read_text(encoding="utf-8").splitlines()
    train_line = next(line for line in lines if line.strip().startswith("--train "))
    val_line = next(line for line in lines if line.strip().startswith("--validate "))
    assert _braced(train_line) == set(TRAIN)
    assert _braced(val_line) == set(VALIDATE)
