"""The ``python -m cosim`` argument parser and the parsing of ``--param`` values.

:func:`build_parser` lists the delegated commands (``export``, ``report``, ...) only when
their module exists. :func:`parse_param` raises :class:`~cosim.cli.errors.UsageError` for a
malformed ``INSTANCE.VARIABLE=VALUE``, an unknown variable or a value of the wrong type.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
from pathlib import Path
from typing import Any

from ..algorithms import ALGORITHMS
from ..command_options import OneLineParser
from .errors import UsageError

__all__ = ["DELEGATED_COMMANDS", "DELEGATED_MODULES", "build_parser", "parse_param"]


#: Subcommands implemented in other modules of the package (``<module>.main(argv)``).
DELEGATED_COMMANDS = {
    "export": "export the SSP for libcosim / Ecos / cosim-cli (cosim.ssp.export)",
    "report": "run the thesis cases and write a report (cosim.studies.report)",
    "sweep": "parameter sweeps (cosim.studies.sweep)",
    "tune": "tune controller gains over sea states (cosim.studies.tune)",
    "size": "size a gyro for a boat and a design sea (cosim.studies.size)",
}
#: The module of each delegated subcommand.
DELEGATED_MODULES = {name: "cosim.ssp.export" if name == "export" else f"cosim.studies.{name}"
                     for name in DELEGATED_COMMANDS}


def parse_param(text: str, system: Any = None) -> tuple[str, Any]:
    """Parse ``--param INSTANCE.VARIABLE=VALUE``.

    Parameters
    ----------
    text : str
        E.g. ``"gyro.target_spin_speed=157.08"``, ``"controller.mode=off"``.
    system : cosim.System, optional
        When given, the variable must exist and the value is converted to its FMI type
        (Real, Integer, Boolean, String); otherwise numbers / true / false are guessed.

    Returns
    -------
    (str, value)

    Raises
    ------
    UsageError
        Malformed text, unknown instance or variable, or a value of the wrong type.
    """
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    instance, dot, variable = name.partition(".")
    if not sep or not dot or not instance or not variable or raw == "":
        raise UsageError(f"--param {text!r}: expected INSTANCE.VARIABLE=VALUE")
    if system is None:
        return name, _guess_value(raw)
    try:
        _component, var = system.variable(name)
    except KeyError as exc:
        raise UsageError(f"--param {text}: {exc.args[0]}") from None
    if var.causality not in ("parameter", "input"):
        raise UsageError(
            f"--param {text}: {name} has causality {var.causality!r}; only parameters and "
            f"inputs can be set"
        )
    from ..ssp.system import parse_value

    try:
        return name, parse_value(var.type, raw)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--param {text}: {name} is {var.type}: {exc}") from None


def _guess_value(raw: str) -> Any:
    low = raw.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(raw)
        except ValueError:
            pass
    return raw


#: Most seeds of one ``run --seeds`` (each is a whole co-simulation and its baseline).
MAX_SEEDS = 10_000


def _seed_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= value <= MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"{text!r} must be from 1 to {MAX_SEEDS}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def _window(text: str) -> tuple[float, float]:
    t0, sep, t1 = text.partition(",")
    try:
        window = (float(t0), float(t1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected T0,T1 in seconds") from None
    if not (sep and all(math.isfinite(t) for t in window) and window[0] < window[1]):
        raise argparse.ArgumentTypeError(f"{text!r}: expected T0,T1 with T0 < T1 [s]")
    return window


def _module_exists(name: str) -> bool:
    """Whether module ``name`` (``cosim.studies.report``) is installed, without importing it
    or its package (``cosim.studies`` imports the summary's numerics)."""
    parent, _, leaf = name.rpartition(".")
    spec = importlib.util.find_spec(parent)  # imports only the packages above ``parent``
    if spec is None or not spec.submodule_search_locations:
        return False
    return any((Path(folder) / leaf).is_dir() or (Path(folder) / f"{leaf}.py").is_file()
               for folder in spec.submodule_search_locations)


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m cosim`` argument parser."""
    common = OneLineParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the Python traceback of an error")
    parser = OneLineParser(
        prog="python -m cosim",
        description="Co-simulation master for the gyrostabilizer FMUs (SSP 1.0 systems).",
        epilog="Exit status: 0 ok, 1 simulation error, 2 usage error / invalid system.",
    )
    parser.add_argument("--debug", action="store_true", default=False,
                        help="show the Python traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser(
        "run", parents=[common], help="simulate a system and summarise the run",
        description="Simulate an SSP system; write results.csv, summary.json and plots. "
                    "Without SSP: the thesis default case on build/GyroStabilizer.ssp.")
    run.add_argument("ssp", nargs="?", type=Path, metavar="SSP",
                     help=".ssp archive, unpacked SSP directory or .ssd file")
    run.add_argument("--set", dest="parameter_set", metavar="NAME",
                     help="SSP parameter set (default: the thesis default case without SSP, "
                          "else the first set of each component)")
    run.add_argument("--param", action="append", default=[], metavar="INST.VAR=VALUE",
                     help="override a parameter (repeatable)")
    run.add_argument("--stop-time", type=_positive_float, metavar="T",
                     help="end time [s] (default: thesis case / DefaultExperiment)")
    run.add_argument("--step", type=_positive_float, metavar="H",
                     help="communication step [s] (default: the SSP's base step)")
    run.add_argument("--algorithm", choices=ALGORITHMS, default="jacobi",
                     help="coupling algorithm (default jacobi)")
    run.add_argument("--scenario", type=Path, metavar="FILE",
                     help="scenario file of timed events (JSON or TOML)")
    run.add_argument("--event", action="append", default=[], metavar="T:INST.VAR=VALUE",
                     help="timed event, e.g. 60:sensor.roll_meas=0 (repeatable)")
    run.add_argument("--record", action="append", default=None, metavar="PATTERN",
                     help="glob of variables to record, e.g. 'ship.*' (repeatable; "
                          "default all signals)")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="output directory (default results/<set>, results/<set>-<digest> "
                          "when options change the results); locked while the run lasts, an "
                          "earlier run's files moved to DIR/previous-<time>/")
    run.add_argument("--no-plot", action="store_true", help="do not write PNG plots")
    run.add_argument("--seeds", type=_seed_count, default=1, metavar="N",
                     help="run N seeds (wave.seed = sensor.seed = the set's seed, 1, 2, ...) "
                          "into DIR/seed_<s>/ and print mean ± sd (cosim.studies.seeds)")
    run.add_argument("--real-time", type=_positive_float, nargs="?", const=1.0, default=None,
                     metavar="FACTOR",
                     help="pace the run to the wall clock, FACTOR simulated seconds per wall "
                          "second (default 1 = real time); the summary gives the deadline "
                          "misses and the worst lateness")
    run.add_argument("--output-step", type=_positive_float, metavar="DT",
                     help="interval of the rows of results.csv and baseline.csv [s], a whole "
                          "number of steps (default 0.01 s: the whole number of steps "
                          "nearest to it); the summary and the plots use every step")
    run.add_argument("--window", type=_window, metavar="T0,T1",
                     help="statistics window [s] (default: the scenario's operation window, "
                          "else the last 60 %% of the run)")
    run.add_argument("--no-baseline", action="store_true",
                     help="skip the undamped baseline run (no FFT-area ratio, no verdict)")

    info = sub.add_parser("info", parents=[common], help="describe a system")
    info.add_argument("ssp", type=Path, metavar="SSP")
    validate = sub.add_parser("validate", parents=[common],
                              help="validate a system, list every problem")
    validate.add_argument("ssp", type=Path, metavar="SSP")

    for name, help_text in DELEGATED_COMMANDS.items():
        if _module_exists(DELEGATED_MODULES[name]):  # listed if present
            sub.add_parser(name, help=help_text, add_help=False)
    return parser
