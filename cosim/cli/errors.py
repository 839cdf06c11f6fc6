"""Errors of the command line: exit statuses, usage errors and the one-line error message.

:class:`UsageError` is :class:`cosim.errors.UsageError` (the one class, shared with the
study commands).

Exit status 0 success, 1 simulation error, 2 usage error or invalid system (130 / 143 for a
stopped ``run``: :mod:`cosim.interrupt`). :func:`one_line` names the instance and the
variable where the exception knows them (an FMU error adds the FMU's last log line).
"""

from __future__ import annotations

__all__ = ["EXIT_OK", "EXIT_SIMULATION_ERROR", "EXIT_USAGE", "UsageError", "one_line",
           "is_usage_error"]


from ..errors import UsageError

EXIT_OK = 0
EXIT_SIMULATION_ERROR = 1
EXIT_USAGE = 2


def one_line(exc: BaseException) -> str:
    """A single-line description of an error, naming instance / variable where known."""
    from ..ssp.system import SystemValidationError

    if isinstance(exc, SystemValidationError):
        return f"invalid system {exc.source}: {len(exc.problems)} problem(s): " + "; ".join(
            exc.problems)
    lines = [line.strip().removeprefix("- ") for line in str(exc).splitlines() if line.strip()]
    head = lines[0] if lines else type(exc).__name__
    log = getattr(exc, "log", None)
    if log:
        # An FMU error: the FMU's last log line carries "<block>.<name> = <value>: <reason>".
        head += f" -- {str(log[-1]).strip()}"
    elif len(lines) > 1:  # a header and a list of problems: keep them all on the line
        head += " " + "; ".join(lines[1:])
    if isinstance(exc, KeyError) and exc.args:
        head = str(exc.args[0])
    return head


def is_usage_error(exc: BaseException) -> bool:
    """Whether ``exc`` is the user's mistake (exit status 2): a usage error, an invalid system
    or a bad scenario file, an archive refused (too large, unsafe)."""
    from ..ssp.archive import ArchiveError
    from ..ssp.system import SystemValidationError

    if isinstance(exc, (UsageError, SystemValidationError, ArchiveError)):
        return True
    try:
        from ..manipulators import ScenarioError
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, ScenarioError)
