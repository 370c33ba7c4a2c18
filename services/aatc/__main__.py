"""``python -m aatc``: the ``aatc`` command line (``aatc.commands``)."""

import sys

from aatc.commands import main

if __name__ == "__main__":
    sys.exit(main())
