"""Option values of every command, checked where they are parsed: one line naming the option.

It lives in the master's root, like :mod:`cosim.errors`, because the command line
(:mod:`cosim.cli`) and the study commands (:mod:`cosim.studies`, below it) both use it.

The commands (``run`` and the studies ``sweep``, ``tune``, ``size``, ``report``) build their
parsers with :class:`OneLineParser`, whose usage errors are one line (``usage error: argument
--spin-rpm: '0' must be a number > 0; see python -m cosim size --help``) and exit status 2,
and give their options the types below, so that a bad value is refused before anything runs:

* :func:`real` -- a finite float within bounds (``real(above=0)``, ``real(0, 100)``, ...);
* :func:`count` -- a whole number within bounds (``count(1, 10_000)``): every count that
  sizes an allocation (seeds, workers, generations) has an upper bound;
* :func:`fmi_integer` -- a whole number within FMI's 32-bit ``fmi2Integer`` (seeds that reach
  an FMU);
* :func:`key_values` -- ``name=value,...`` with exactly the names required (``--ship-size``);
* :func:`scheduler_address` -- a dask scheduler address (``tcp://host:port``, ...);
* :func:`check_steps` -- a stop time and a step whose step count fits in memory.

:func:`interrupted` is the one line and exit status of a study stopped by a signal.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from collections.abc import Callable, Iterable
from typing import Any, NoReturn

from .errors import UsageError

__all__ = ["OneLineParser", "real", "count", "fmi_integer", "key_values", "scheduler_address",
           "check_steps", "physical_memory", "MEMORY_SHARE", "interrupted"]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``usage error: <message>; see <prog> --help`` and exit 2."""
        text = " ".join(message.split())
        self.exit(2, f"usage error: {text}; see {self.prog} --help\n")


def _number_text(value: float) -> str:
    return f"{value:g}"


def real(low: float | None = None, high: float | None = None, *, above: float | None = None,
         below: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite float with ``low <= x <= high`` and ``above < x < below``
    (each bound optional).

    Examples
    --------
    ``real(above=0)`` (> 0), ``real(0, 100)`` (a percentage), ``real(above=0, below=90)``.
    """
    parts = []
    if above is not None:
        parts.append(f"> {_number_text(above)}")
    if low is not None:
        parts.append(f">= {_number_text(low)}")
    if below is not None:
        parts.append(f"< {_number_text(below)}")
    if high is not None:
        parts.append(f"<= {_number_text(high)}")
    wanted = "a finite number" + (" " + " and ".join(parts) if parts else "")

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and (low is None or value >= low)
                and (high is None or value <= high) and (above is None or value > above)
                and (below is None or value < below)):
            raise argparse.ArgumentTypeError(f"{text!r} must be {wanted}")
        return value

    convert.__name__ = "number"  # argparse names the type in some messages
    return convert


def count(low: int = 1, high: int = 10_000) -> Callable[[str], int]:
    """An argparse type: a whole number from ``low`` to ``high`` (``"1e3"`` is refused: a
    count is written as digits)."""

    def convert(text: str) -> int:
        if not re.fullmatch(r"\s*[+-]?\d+\s*", text):
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
        value = int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text!r} must be from {low} to {high}")
        return value

    convert.__name__ = "count"
    return convert


def fmi_integer(low: int = -(2**31), high: int = 2**31 - 1) -> Callable[[str], int]:
    """An argparse type: a whole number within FMI's 32-bit ``fmi2Integer`` (and the bounds):
    a value beyond it would wrap modulo 2**32 in an FMU."""
    return count(max(low, -(2**31)), min(high, 2**31 - 1))


def key_values(option: str, names: Iterable[str], *, optional: Iterable[str] = (),
               value: Callable[[str], float] | None = None) -> Callable[[str], dict[str, float]]:
    """An argparse type: ``name=value,...`` with every name of ``names`` exactly once, maybe
    some of ``optional``, and nothing else; each value through ``value`` (default a finite
    number > 0)."""
    required = tuple(names)
    allowed = (*required, *optional)
    convert_one = value or real(above=0)
    layout = ",".join(f"{n}=.." for n in required)

    def convert(text: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for item in text.split(","):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or not key:
                raise argparse.ArgumentTypeError(f"{text!r}: expected {layout}")
            if key not in allowed:
                raise argparse.ArgumentTypeError(
                    f"{text!r}: unknown field {key!r} (fields: {', '.join(allowed)})")
            if key in out:
                raise argparse.ArgumentTypeError(f"{text!r}: {key} given twice")
            try:
                out[key] = convert_one(raw.strip())
            except argparse.ArgumentTypeError as exc:
                raise argparse.ArgumentTypeError(f"{key}: {exc}") from None
        missing = [n for n in required if n not in out]
        if missing:
            raise argparse.ArgumentTypeError(
                f"{text!r}: missing {', '.join(missing)} (expected {layout})")
        return out

    convert.__name__ = option
    return convert


_SCHEDULER = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/:]+(:\d{1,5})?/?$")


def scheduler_address(text: str) -> str:
    """An argparse type: a dask scheduler address, ``tcp://host:port`` (or tls://, ...)."""
    match = _SCHEDULER.match(text.strip())
    port = match.group(2) if match else None
    if match is None or (port is not None and not 0 < int(port[1:]) < 65536):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a scheduler address such as tcp://127.0.0.1:8786")
    return text.strip()


#: Largest share of the physical memory a command may plan to allocate before it refuses.
MEMORY_SHARE = 0.5


def physical_memory() -> int | None:
    """Bytes of physical memory (None where the platform does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def check_steps(option: str, stop_time: float, step: float, *, values_per_step: int = 1,
                start: float = 0.0, copies: int = 1) -> int:
    """The step count of a run from ``start`` to ``stop_time`` with ``step``, if it is a
    usable size: at least one step, and ``copies`` runs storing ``values_per_step`` floats per
    step fit in :data:`MEMORY_SHARE` of the physical memory.

    Raises
    ------
    UsageError
        Naming ``option`` (e.g. ``"--stop-time 1e+12"``) and the memory it would take.
    """
    if not (math.isfinite(stop_time) and stop_time > start):
        raise UsageError(f"{option}: must be a finite time after {start:g} s")
    ratio = (stop_time - start) / step
    need = ratio * max(1, values_per_step) * max(1, copies) * 8.0
    memory = physical_memory()
    if not math.isfinite(need) or (memory is not None and need > MEMORY_SHARE * memory):
        have = f" of the {memory / 2**30:.3g} GiB" if memory is not None else ""
        raise UsageError(f"{option}: {ratio:.3g} steps of {step:g} s would take "
                         f"{need / 2**30:.3g} GiB{have} of memory")
    return max(1, round(ratio))


def interrupted(signum: int, kept: str, stream: Any = None) -> int:
    """Print the one line of a study stopped by ``signum`` (``interrupted by SIGINT; <kept>``)
    and return its exit status (130 SIGINT, 143 SIGTERM, 129 SIGHUP)."""
    from .interrupt import exit_status, signal_name

    print(f"interrupted by {signal_name(signum)}; {kept}",
          file=stream if stream is not None else sys.stderr, flush=True)
    return exit_status(signum)
