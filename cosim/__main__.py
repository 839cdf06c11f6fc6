"""``python -m cosim``: the co-simulation master's command line (see :mod:`cosim.cli`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
