"""The error types of the command contract: :class:`UsageError` and :class:`WriteError`.

:class:`UsageError` is raised by the command line (:mod:`cosim.cli`) and by the study
commands (:mod:`cosim.studies`: ``report``, ``sweep``, ``tune``, ``size``) for a value the
user gave that cannot be used; every command exits with status 2 and prints its message as
one line (:mod:`cosim.cli.errors`). It lives here, in the master's root, because the studies
sit below the command line and both raise it; the master itself never does.

:class:`WriteError` is a file that could not be written (a full disk, a quota, a read-only
file system): the master's result files and the unpacking of archives raise it naming the
file, and every command exits with status 1 without reporting that file as written.
"""

from __future__ import annotations

import errno as _errno
import os

__all__ = ["UsageError", "WriteError", "WRITE_ERRNOS"]

#: errno values that make an ``OSError`` a :class:`WriteError`: a full file system, an
#: exhausted quota, a file too large, a read-only file system.
WRITE_ERRNOS = frozenset({_errno.ENOSPC, _errno.EDQUOT, _errno.EFBIG, _errno.EROFS})


class UsageError(ValueError):
    """Bad command-line input (exit status 2); the message is printed as one line and names
    the option or the value at fault (``"--sea 'ss9': ..."``)."""


class WriteError(OSError):
    """A file could not be written (exit status 1); the message names it.

    Parameters
    ----------
    filename : path
        The file (or directory) that could not be written.
    what : str
        What was being done, e.g. ``"unpacking build/GyroStabilizer.ssp"`` (optional).
    err : int
        The ``errno`` (default ``ENOSPC``).

    Attributes
    ----------
    filename, errno, strerror
        As for every ``OSError``; ``strerror`` is the whole one-line message.
    """

    def __init__(self, filename: str | os.PathLike[str], what: str = "",
                 err: int | None = _errno.ENOSPC) -> None:
        code = _errno.EIO if err is None else int(err)
        text = f"{os.strerror(code)} while writing {os.fspath(filename)}"
        super().__init__(code, text + (f" ({what})" if what else ""), os.fspath(filename))

    def __str__(self) -> str:
        return str(self.strerror)

    @classmethod
    def wrap(cls, exc: OSError, filename: str | os.PathLike[str], what: str = ""
             ) -> OSError:
        """``exc`` as a WriteError naming ``filename`` (an error that already names a file,
        or is one, is returned as it is)."""
        if isinstance(exc, cls):
            return exc
        return cls(filename, what, exc.errno)
