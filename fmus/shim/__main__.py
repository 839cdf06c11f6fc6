"""``python -m fmus.shim X.fmu [Y.fmu ...]``: install the C shim into zipped FMUs in place."""

import sys
from pathlib import Path

from .build import shim_fmu_archive


def main(argv: list[str]) -> int:
    """Shim every FMU named in ``argv``; exit status 1 if any could not be shimmed."""
    status = 0
    for argument in argv:
        done = shim_fmu_archive(Path(argument))
        print(f"{argument}: {'shim installed' if done else 'NOT shimmed'}")
        status |= not done
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
