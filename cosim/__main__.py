"""``python -m cosim``: the co-simulation master's command line (see :mod:`cosim.cli`)."""

import signal
import sys

from .cli import main


def _is_run(argv: list[str]) -> bool:
    """Whether the command line names the ``run`` command (as :func:`cosim.cli.main` reads
    it: the first argument that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None) == "run"


def _exit_now(status: int) -> None:
    """End the process as Python's exit would, less the teardown of every module (0.1-0.4 s
    with numpy, scipy, lxml and the FMUs' modules loaded): other threads joined, the
    ``atexit`` handlers run (the temporary directories removed, the children joined), the
    standard streams flushed (a failed flush is exit status 120, as Python's own). Only for
    ``run``, whose files are all written and closed and whose FMUs are all freed by now."""
    import atexit
    import os
    import threading

    for thread in threading.enumerate():
        if thread is not threading.main_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        status = status or 120
    os._exit(status)


if __name__ == "__main__":
    status = main()
    # The command is over and its files are written. Python's finalisation resets handlers
    # written in Python to SIG_DFL (not SIG_IGN), so a late SIGINT/SIGTERM would kill the
    # clean-up (temp dirs, the worker) and change the exit status: ignore them from here on.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if _is_run(sys.argv[1:]):
        _exit_now(status)
    sys.exit(status)
