"""Command line of the co-simulation master: ``python -m cosim {run,info,validate,...}``.

Commands
--------
``run [SSP] [options]``
    Simulate a system, write ``DIR/results.csv``, ``DIR/summary.json`` and PNG plots
    (``roll.png``, ``precession.png``, ``current.png``, ``spectra.png``), and print the run
    summary. Without ``SSP`` the project's own ``build/GyroStabilizer.ssp`` is used (built
    first when missing or older than its sources) with the thesis default case: identified
    rig, LQR, 1000 rpm, Pierson-Moskowitz sea, 180 s, controller on at 40 s. Unless
    ``--no-baseline``, the same system and set is run a second time with ``controller.mode =
    "off"`` (the undamped roll in the same sea), which the FFT-area ratio needs.
``info SSP``
    Components and their FMUs, variables (inputs / outputs / parameters with units and start
    values), connections, parameter sets and the default experiment.
``validate SSP``
    Load and validate; print every problem; exit status 2 if there is any.
``export`` / ``report`` / ``sweep`` / ``tune`` / ``size``
    Forwarded to ``cosim.ssp.export.main`` and the thesis studies ``cosim.studies.<name>.main``
    when those modules exist (their own ``--help`` describes them).

Exit status: 0 success, 1 simulation error, 2 usage error or invalid system, 130 / 143 when
``run`` was stopped by SIGINT / SIGTERM (at the next step boundary; the rows up to there are
kept in ``results.csv`` and ``summary.json`` says ``interrupted``). Errors are one line naming
the instance and variable; ``--debug`` adds the Python traceback.

This module dispatches; the parts are :mod:`cosim.cli.args` (parser, ``--param``),
:mod:`cosim.cli.errors` (exit statuses, one-line errors), :mod:`cosim.cli.run` (the ``run``
command) with :mod:`cosim.cli.baseline` (its baseline run), :mod:`cosim.cli.info` (``info``,
``validate``) and :mod:`cosim.cli.default_system` (the project's SSP, built when stale).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time as _time
import traceback
from collections.abc import Callable, Sequence
from typing import TextIO

from .args import DELEGATED_COMMANDS, DELEGATED_MODULES, build_parser, parse_param
from .baseline import BaselineJob
from .default_system import DEFAULT_BUILD_DIR, REPO_ROOT, ensure_default_system
from .errors import (
    EXIT_OK,
    EXIT_SIMULATION_ERROR,
    EXIT_USAGE,
    UsageError,
    is_usage_error,
    one_line,
)
from .info import info_command, validate_command
from .run import RunPlan, plan_run, run_command
from .seeds import run_seeds

# the public names of cosim.cli, wherever they live
__all__ = [
    "EXIT_OK",
    "EXIT_SIMULATION_ERROR",
    "EXIT_USAGE",
    "REPO_ROOT",
    "DEFAULT_BUILD_DIR",
    "UsageError",
    "RunPlan",
    "BaselineJob",
    "build_parser",
    "plan_run",
    "ensure_default_system",
    "parse_param",
    "main",
]

def _run(args: argparse.Namespace, out: TextIO) -> int:
    """``run``: one run, or ``--seeds N`` (:mod:`cosim.cli.seeds`)."""
    return run_seeds(args, out) if args.seeds > 1 else run_command(args, out)


_COMMANDS: dict[str, Callable[[argparse.Namespace, TextIO], int]] = {
    "run": _run,
    "info": info_command,
    "validate": validate_command,
}


def _default_signals() -> None:
    """Python's own SIGINT / SIGTERM / SIGHUP behaviour (``cosim/__init__`` sets a flag
    handler for ``python -m cosim``); a signal that came meanwhile is delivered now."""
    from .. import interrupt

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    signum = interrupt.requested()
    if signum is not None:
        interrupt.reset()
        signal.raise_signal(signum)


def _study_signals() -> None:
    """SIGINT / SIGTERM / SIGHUP raise :class:`cosim.interrupt.StopRequested` in a study
    (its main thread runs no FMU); a study that polls for stop requests installs the flag
    handler for its loops itself."""
    from .. import interrupt

    interrupt.install(raising=True)


def _environment_problem() -> str | None:
    """A bad setting in the environment that every command would trip over, or None."""
    from ..ssp.archive import unpack_limit

    try:
        unpack_limit()
    except ValueError as exc:
        return str(exc)
    return None


#: Delegated commands that run the project's system when given no SSP (``default_ssp=``).
_NEED_THE_DEFAULT_SYSTEM = frozenset({"report", "sweep", "tune", "size"})


def _delegated_main(name: str) -> Callable[..., int]:
    """The ``main(argv)`` of the delegated command ``name`` (each import written out)."""
    if name == "export":
        from ..ssp.export import main as export_main

        return export_main
    if name == "report":
        from ..studies.report import main as report_main

        return report_main
    if name == "sweep":
        from ..studies.sweep import main as sweep_main

        return sweep_main
    if name == "tune":
        from ..studies.tune import main as tune_main

        return tune_main
    if name == "size":
        from ..studies.size import main as size_main

        return size_main
    raise KeyError(name)


def _delegate(name: str, argv: Sequence[str]) -> int:
    try:
        entry = _delegated_main(name)
    except ModuleNotFoundError as exc:
        if exc.name == DELEGATED_MODULES[name]:
            print(f"error: the {name!r} command is not available (no module "
                  f"{DELEGATED_MODULES[name]})", file=sys.stderr)
            return EXIT_USAGE
        raise
    # the study commands find or build the project's system through the command line's gate
    from ..interrupt import StopRequested, check, exit_status, signal_name

    kwargs = {"default_ssp": ensure_default_system} if name in _NEED_THE_DEFAULT_SYSTEM else {}
    started = _time.perf_counter()
    try:
        if name != "export":
            check()  # a signal that came before the study started
        return int(entry(list(argv), **kwargs) or 0)
    except SystemExit as exc:  # their argparse: --help or a usage error
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    except StopRequested as stop:  # a study that does not keep partial results
        print(f"interrupted by {signal_name(stop.signum)} after "
              f"{_time.perf_counter() - started:.1f} s", file=sys.stderr)
        return exit_status(stop.signum)
    except UsageError as exc:
        print(f"usage error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a full disk: WriteError names the file
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return EXIT_SIMULATION_ERROR


def main(argv: Sequence[str] | None = None, *, out: TextIO | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 simulation error, 2 usage).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    out : text stream, optional
        Where normal output goes (default ``sys.stdout``); errors go to ``sys.stderr``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    out = out if out is not None else sys.stdout
    problem = _environment_problem()
    if problem is not None:
        print(f"usage error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    # Delegated commands take their own options: forward everything after the name.
    first = next((i for i, a in enumerate(argv) if not a.startswith("-")), None)
    if first is not None and argv[first] in DELEGATED_COMMANDS:
        if argv[first] == "export":
            _default_signals()
        else:  # a study: a signal stops it with one line (those that poll keep their rows)
            _study_signals()
        return _delegate(argv[first], argv[first + 1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(out)
        return EXIT_USAGE
    if args.command != "run":  # stop requests as a flag are for `run` only
        _default_signals()
    debug = bool(getattr(args, "debug", False))
    started = _time.perf_counter()
    try:
        return _COMMANDS[args.command](args, out)
    except KeyboardInterrupt:
        print(f"interrupted after {_time.perf_counter() - started:.1f} s", file=sys.stderr)
        return 130
    except Exception as exc:  # one clear line; the traceback only with --debug
        if debug:
            traceback.print_exc()
        code = EXIT_USAGE if is_usage_error(exc) else EXIT_SIMULATION_ERROR
        kind = "usage error" if code == EXIT_USAGE else (
            "error" if isinstance(exc, OSError) else "simulation error")
        print(f"{kind}: {one_line(exc)}", file=sys.stderr)
        return code
