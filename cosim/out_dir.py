"""Output directories: one run owns one at a time, and no run deletes another's files.

Used by the command line and the study commands alike (hence in the master's root).

Every command that writes into ``--out DIR`` claims it first (:func:`claim_out_dir`):

* it takes an exclusive ``flock`` on ``DIR/.cosim.lock`` (held until the command ends; the
  file says who holds it), so a second command into the same directory exits 2 naming the
  holder instead of writing over the first one's files;
* the files an earlier run left there (the command's own output names only; anything else in
  the directory is not touched) are moved, together, into ``DIR/previous-<time>/``, and the
  command says so; a ``results.csv.part`` left by a run that was killed is moved with them
  and named, with the whole rows it holds.

:func:`default_out_dir` gives a command's default output directory: ``results/<name>`` for
the plain case, ``results/<name>-<hash>`` when options that change the results were given
(``--param``, ``--event``, ...), so runs that differ never share a default directory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import hashlib
import json
import os
import socket
import sys
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from .errors import UsageError

__all__ = ["LOCK_NAME", "PREVIOUS_PREFIX", "OwnedOutDir", "claim_out_dir", "owned_out_dir",
           "default_out_dir", "settings_digest"]

#: The lock file in an output directory.
LOCK_NAME = ".cosim.lock"
#: Prefix of the directories that hold an earlier run's files.
PREVIOUS_PREFIX = "previous-"
#: Leftovers of a killed run's atomic writes (temporary files and plot directories).
_LEFTOVERS = (".*.tmp*", ".plots-*")


@dataclasses.dataclass
class OwnedOutDir:
    """An output directory this process owns until :meth:`release` (or the process ends).

    Attributes
    ----------
    path : Path
        The directory.
    moved_to : Path or None
        Where the earlier run's files went (``DIR/previous-<time>/``), if there were any.
    moved : list of str
        Their names.
    notes : list of str
        One line each, for the user (what was moved, an unfinished run's rows).
    """

    path: Path
    moved_to: Path | None
    moved: list[str]
    notes: list[str]
    _fd: int | None = None

    def release(self) -> None:
        """Give the directory up (idempotent; the lock file stays, unlocked)."""
        if self._fd is not None:
            _HELD.discard(self._fd)
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def print_notes(self, stream: Any = None) -> None:
        """Print :attr:`notes` (stderr by default)."""
        for note in self.notes:
            print(f"note: {note}", file=stream if stream is not None else sys.stderr)

    def __enter__(self) -> OwnedOutDir:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


#: The lock fds this process holds (a forked child closes its copies: see below).
_HELD: set[int] = set()


def _drop_inherited_locks() -> None:
    """In a forked child: close the copies of the parent's lock fds, so that a directory is
    free once its owner is gone, whatever its children still do."""
    for fd in _HELD:
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


os.register_at_fork(after_in_child=_drop_inherited_locks)


def _holder_text(command: str) -> str:
    started = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    line = " ".join(sys.argv[1:])[:200] if sys.argv[1:] else command
    return f"pid {os.getpid()} on {socket.gethostname()} (cosim {line}) since {started}"


def _lock(path: Path, option: str, command: str) -> int:
    lock = path / LOCK_NAME
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot create {lock}: "
                         f"{exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip() or "another process"
        os.close(fd)
        raise UsageError(f"{option} {path}: in use by {holder}; wait for it to end or choose "
                         f"another {option}") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, (_holder_text(command) + "\n").encode(), 0)
    _HELD.add(fd)
    return fd


def _earlier(path: Path, outputs: Iterable[str]) -> list[Path]:
    found: dict[str, Path] = {}
    for pattern in (*outputs, *_LEFTOVERS):
        for entry in sorted(path.glob(pattern)):
            if entry.name not in (LOCK_NAME,) and not entry.name.startswith(PREVIOUS_PREFIX):
                found.setdefault(entry.name, entry)
    return list(found.values())


def _rows(csv: Path) -> int:
    """Whole data rows of a (possibly cut) CSV: newline-terminated lines after the header."""
    try:
        with open(csv, "rb") as handle:
            return max(0, sum(chunk.count(b"\n") for chunk in iter(
                lambda: handle.read(1 << 20), b"")) - 1)
    except OSError:
        return 0


def _fresh_previous(path: Path) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%dT%H%M%S")
    for i in range(1000):
        candidate = path / f"{PREVIOUS_PREFIX}{stamp}{'' if i == 0 else f'-{i}'}"
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise UsageError(f"{path}: no free name for {PREVIOUS_PREFIX}{stamp}")  # pragma: no cover


def claim_out_dir(path: str | os.PathLike[str], outputs: Iterable[str], *,
                  command: str = "run", option: str = "--out") -> OwnedOutDir:
    """Create ``path`` if needed, lock it for this process and move an earlier run's files
    aside.

    Parameters
    ----------
    path : path
        The output directory.
    outputs : iterable of str
        Names (or glob patterns, e.g. ``"seed_*"``) of the files and directories the command
        writes there; only these (and leftovers of interrupted atomic writes) are moved.
    command : str
        The command, for the holder line (``"run"``, ``"sweep"``, ...).
    option : str
        The option that named the directory, for messages.

    Returns
    -------
    OwnedOutDir
        Release it (or use it as a context manager) when the command ends.

    Raises
    ------
    UsageError
        The directory cannot be created, or another process holds it (naming that process).
    """
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{option} {out}: {exc.strerror or exc}") from None
    fd = _lock(out, option, command)
    try:
        earlier = _earlier(out, outputs)
        notes: list[str] = []
        moved_to = None
        if earlier:
            moved_to = _fresh_previous(out)
            for entry in earlier:
                os.replace(entry, moved_to / entry.name)
            names = ", ".join(e.name for e in earlier)
            notes.append(f"{out} held an earlier run's files ({names}); moved to {moved_to}")
            for entry in earlier:
                if entry.name.endswith(".part"):
                    notes.append(f"{entry.name} is what a run that did not finish (killed?) "
                                 f"had written: {_rows(moved_to / entry.name)} whole rows, "
                                 f"kept as {moved_to / entry.name}")
    except OSError as exc:
        _HELD.discard(fd)
        os.close(fd)
        raise UsageError(f"{option} {out}: cannot move the earlier run's files aside: "
                         f"{exc.strerror or exc}") from None
    except BaseException:
        _HELD.discard(fd)
        os.close(fd)
        raise
    return OwnedOutDir(out, moved_to, [e.name for e in earlier], notes, fd)


def settings_digest(settings: Mapping[str, Any]) -> str:
    """Eight hex digits that change whenever ``settings`` (JSON-able values) change."""
    text = json.dumps(settings, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def default_out_dir(name: str, settings: Mapping[str, Any] | None = None,
                    root: str | os.PathLike[str] = "results") -> Path:
    """``results/<name>``, or ``results/<name>-<digest>`` when ``settings`` holds anything
    that is not None, empty or False (options that change the results)."""
    given = {k: v for k, v in (settings or {}).items() if v not in (None, False, "", [], (), {})}
    return Path(root) / (f"{name}-{settings_digest(given)}" if given else name)


@contextlib.contextmanager
def owned_out_dir(path: str | os.PathLike[str], outputs: Iterable[str], *,
                  command: str = "run", option: str = "--out",
                  stream: Any = None) -> Iterator[OwnedOutDir]:
    """:func:`claim_out_dir` for a block: the notes printed, the lock released at its end."""
    owned = claim_out_dir(path, outputs, command=command, option=option)
    try:
        owned.print_notes(stream)
        yield owned
    finally:
        owned.release()
