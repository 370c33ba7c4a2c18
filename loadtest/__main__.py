"""``python -m loadtest`` (from the repository root): ``aatc bench load`` (formerly
``aatc loadtest``) under the load test's own name."""

import sys

from aatc.commands import main

sys.exit(main(["bench", "load", *sys.argv[1:]], prog="loadtest"))
