"""The project's own system for a command given no SSP: ``build/GyroStabilizer.ssp``.

The command line finds or builds it through the FMU builder's public function
:func:`fmus.builder.default_system` (built when missing or older than its sources); this
module is the one place the command line reaches the builder, and the co-simulation master
never does. :func:`ensure_default_system` raises :class:`~cosim.cli.errors.UsageError` when
the builder is not there (an installed package without the repository) or does not produce
the SSP.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

from .errors import UsageError

__all__ = ["REPO_ROOT", "DEFAULT_BUILD_DIR", "SSP_NAME", "DEFAULT_SET", "ensure_default_system"]


#: Repository root (the directory holding ``build_fmus.py`` and ``fmus/builder``).
REPO_ROOT = Path(__file__).resolve().parents[2]  # cosim/cli/default_system.py
#: Where a command without an SSP looks for / builds the project's system.
DEFAULT_BUILD_DIR = REPO_ROOT / "build"
#: File name of the project's system.
SSP_NAME = "GyroStabilizer.ssp"
#: Thesis default case (thesis case / SSP parameter-set name).
DEFAULT_SET = "default"


def ensure_default_system(
    build_dir: Path = DEFAULT_BUILD_DIR, *, stream: TextIO | None = None
) -> Path:
    """Return ``build_dir/GyroStabilizer.ssp``, building the FMUs first if needed.

    Parameters
    ----------
    build_dir : Path
        Build directory (default ``<repo>/build``).
    stream : text stream, optional
        Where to say that a build happens (default ``sys.stderr``).

    Raises
    ------
    UsageError
        No SSP can be had: the repository's builder is absent, or the build did not produce it.
    """
    if not (REPO_ROOT / "fmus" / "builder" / "__init__.py").is_file():
        raise UsageError(f"no SSP given and no FMU builder in {REPO_ROOT} (fmus/builder) to "
                         "build the default system")
    if str(REPO_ROOT) not in sys.path:  # the builder is the repository's, not installed
        sys.path.insert(0, str(REPO_ROOT))
    from fmus import builder

    try:
        return builder.default_system(Path(build_dir), stream=stream)
    except builder.BuildError as exc:
        raise UsageError(str(exc)) from None
