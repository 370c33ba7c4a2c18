"""``python -m loadtest`` (from the repository root): the same as ``aatc loadtest``."""

import sys

from aatc.commands.loadtest import main

sys.exit(main())
