"""The set-up of a child process a command starts to run simulations beside it.

:func:`init_child` is the first thing such a child does (the ``run`` baseline, the
report's co-simulation processes): signals sent to the whole process group are ignored (the
parent stops its children itself, so a Ctrl-C reaches one handler), temporary files go under
a directory the parent owns and removes, the parent's unpacked SSP and FMUs are reused
(:func:`cosim.ssp.archive.adopt_unpacked`, so the unpack limit bounds the command), and the
child exits by itself when its parent is gone (a parent killed with SIGKILL leaves no child
running).
"""

from __future__ import annotations

import os
import signal
import tempfile
import threading
import time
from collections.abc import Iterable
from typing import Any

__all__ = ["init_child"]

#: Seconds between two looks at whether the parent still exists.
PARENT_POLL = 0.5


def init_child(tmp: str, parent: int, unpacked: dict[str, Any] | None = None,
               ignore: Iterable[int] = (signal.SIGINT, signal.SIGHUP)) -> None:
    """Set up this child process (see the module docstring).

    Parameters
    ----------
    tmp : str
        The parent's temporary directory for this child (``$TMPDIR`` here).
    parent : int
        The parent's pid: the child exits (status 3) once its parent is another process.
    unpacked : dict, optional
        :func:`cosim.ssp.archive.shared_unpacked` of the parent.
    ignore : signals
        Signals ignored here (SIG_IGN).
    """
    from .ssp.archive import adopt_unpacked

    for signum in ignore:
        signal.signal(signum, signal.SIG_IGN)
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp
    adopt_unpacked(unpacked)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(3)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()
