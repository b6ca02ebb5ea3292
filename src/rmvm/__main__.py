"""``python -m rmvm``: the command line (same as the ``rmvm`` script)."""

import sys

from rmvm.cli import main

if __name__ == "__main__":
    sys.exit(main())
