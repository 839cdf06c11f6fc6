"""The one error type of bad command input: :class:`UsageError`.

Raised by the command line (:mod:`cosim.cli`) and by the study commands
(:mod:`cosim.studies`: ``report``, ``sweep``, ``tune``, ``size``) for a value the user gave
that cannot be used; every command exits with status 2 and prints its message as one line
(:mod:`cosim.cli.errors`). It lives here, in the master's root, because the studies sit below
the command line and both raise it; the master itself never does.
"""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(ValueError):
    """Bad command-line input (exit status 2); the message is printed as one line and names
    the option or the value at fault (``"--sea 'ss9': ..."``)."""
