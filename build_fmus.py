"""Build the six block FMUs and the SSP that wires them: ``python build_fmus.py [--out DIR]``.

The command line of the builder in :mod:`fmus.builder`: for each block (Wave Ship Gyro Motor
Sensor Controller) it packages ``fmus/<Name>.py`` as ``DIR/<Name>.fmu``
(:func:`fmus.builder.build_fmus`: pythonfmu, our ``modelDescription.xml``, the C shim), then
writes ``DIR/GyroStabilizer.ssp`` (:func:`fmus.builder.write_ssp`: the wiring and one
parameter set per thesis case).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
if str(ROOT) not in sys.path:  # imported by file path (tests, ``cosim run``): find fmus.builder
    sys.path.insert(0, str(ROOT))

from fmus.builder import (  # noqa: E402
    BASE_STEP,
    FMUS,
    START_TIME,
    STOP_TIME,
    build_all,
    build_fmu,
    build_fmus,
    model_description,
    ssd_document,
    unit_exponents,
    write_ssp,
)

__all__ = [
    "build_all",
    "build_fmu",
    "build_fmus",
    "write_ssp",
    "unit_exponents",
    "model_description",
    "ssd_document",
    "FMUS",
    "BASE_STEP",
    "START_TIME",
    "STOP_TIME",
]


# ============================================================================ entry point
def main(argv: list[str] | None = None) -> int:
    """Command line: ``python build_fmus.py [--out DIR] [--only Name ...]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build", help="output directory")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="build only these FMUs")
    args = parser.parse_args(argv)
    build_all(args.out, names=args.only)
    return 0


if __name__ == "__main__":
    sys.exit(main())
