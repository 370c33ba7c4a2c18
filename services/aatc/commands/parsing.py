"""The argument parser of ``aatc``: argparse, except that flags take negative numbers."""

from __future__ import annotations

import argparse
import re
from typing import Any

__all__ = ["NumberFriendlyParser"]


class NumberFriendlyParser(argparse.ArgumentParser):
    """An ArgumentParser that reads ``--bbox -0.4,51.3,0.2,51.7`` and ``--from -0.1,51.5``.

    argparse takes any word starting with ``-`` for a flag unless it is a plain
    negative number, so a comma list starting with one was "expected one
    argument".  Here a word that is a negative number followed by more numbers
    (``,``, ``:`` or ``;`` separated: ``--polygon -0.13,51.5;...``) counts as a value
    too; no flag of ours looks like that.  Sub-parsers inherit the class
    (``add_subparsers`` uses the parent's).
    """

    _NUMBERS = re.compile(
        r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?([,:;][-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)*$"
    )

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NUMBERS
