"""The ``aatc`` console script and ``python -m aatc.cli``: the command line itself is
``aatc.commands`` (this name is kept for the scripts and tests that use it)."""

from __future__ import annotations

import sys

from aatc.commands import main
from aatc.commands.errors import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    EXIT_UNROUTED,
    EXIT_UNSAFE,
    InputError,
    UserError,
)

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_OK",
    "EXIT_UNROUTED",
    "EXIT_UNSAFE",
    "InputError",
    "UserError",
    "main",
]

if __name__ == "__main__":
    sys.exit(main())
