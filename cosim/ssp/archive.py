"""Safe unpacking of untrusted ZIP archives (SSP systems and FMUs).

An SSP or FMU from elsewhere is untrusted input: a few megabytes on disk can declare (or hold,
under a lying header) gigabytes. :func:`extract` therefore refuses an archive, *before writing
the member that would cross the line*, when

* a member name is absolute, holds a drive letter, a backslash or ``..`` (path traversal),
* the archive has more than :data:`MAX_MEMBERS` members,
* the declared uncompressed sizes add up to more than the limit, or more than the free space
  of the target file system (less :data:`DISK_RESERVE`),
* a member inflates to more bytes than it declared, or the running total of the bytes really
  written exceeds the limit.

* the archive is not a regular file (a device, FIFO or socket: ``/dev/zero`` would be read
  for ever).

The limit is ``limit=`` when given, else ``$COSIM_UNPACK_LIMIT`` (bytes, or with a ``k``,
``M``, ``G`` suffix, binary multiples), else :data:`DEFAULT_LIMIT` (2 GiB). The error is an
:class:`ArchiveError` naming the archive and the member. A refused extraction removes what it
had written; a full disk is a :class:`WriteError` naming the file being written.

:func:`unpacked` is what the master uses: the one unpacked copy of an archive per process
(SSPs and FMUs alike, shared by every instance of an FMU), with the limit bounding the total
that the process has unpacked. :func:`shared_unpacked` / :func:`adopt_unpacked` hand the
copies (and what they cost) to a child process, which then unpacks nothing it can reuse.

:func:`temp_dir` makes the process's temporary directories (``cosim-<kind>-<pid>-*``) and
removes them at interpreter exit; :func:`sweep_stale` removes those left by processes that
no longer exist (killed with SIGKILL, say).
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import os
import pathlib
import re
import secrets
import shutil
import stat
import tempfile
import time
import zipfile
import zlib

from ..errors import WRITE_ERRNOS, WriteError

__all__ = [
    "ArchiveError",
    "file_kind",
    "unpacked",
    "unpacked_bytes",
    "shared_unpacked",
    "adopt_unpacked",
    "DEFAULT_LIMIT",
    "DISK_RESERVE",
    "MAX_MEMBERS",
    "check",
    "extract",
    "unpack_limit",
    "temp_dir",
    "remove_temp_dir",
    "sweep_stale",
]

#: Default cap on the uncompressed size of one archive [bytes] (2 GiB).
DEFAULT_LIMIT = 2 * 1024**3
#: Free space left untouched on the target file system [bytes].
DISK_RESERVE = 64 * 1024**2
#: Most members an archive may have (each one costs an inode).
MAX_MEMBERS = 20_000
#: Environment variable overriding :data:`DEFAULT_LIMIT`.
LIMIT_ENV = "COSIM_UNPACK_LIMIT"
_CHUNK = 1024 * 1024
_SUFFIXES = {"": 1, "k": 1024, "m": 1024**2, "g": 1024**3, "t": 1024**4}
_PREFIX = "cosim-"


class ArchiveError(ValueError):
    """An archive was refused (too large, unsafe member name, not enough disk, corrupt).

    Attributes
    ----------
    archive : str
        The archive file the user gave.
    member : str or None
        The member that was refused (``None`` for the archive as a whole).
    """

    def __init__(self, archive: str | os.PathLike[str], member: str | None, reason: str) -> None:
        self.archive = str(archive)
        self.member = member
        where = f"{self.archive}: member {member!r}" if member else self.archive
        super().__init__(f"{where}: {reason}")


def file_kind(path: str | os.PathLike[str]) -> str:
    """What ``path`` is (symbolic links followed): ``"regular file"``, ``"directory"``,
    ``"character device"``, ``"block device"``, ``"FIFO"``, ``"socket"``, ``"missing"``.

    Only regular files (and, where a caller allows it, directories) are read as systems or
    archives: reading a device or a FIFO could take all memory or never end.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "missing"
    for test, name in ((stat.S_ISREG, "regular file"), (stat.S_ISDIR, "directory"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISFIFO, "FIFO"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"  # pragma: no cover


def unpack_limit(limit: int | None = None) -> int:
    """The uncompressed-size cap [bytes]: ``limit``, else ``$COSIM_UNPACK_LIMIT``, else 2 GiB.

    Raises
    ------
    ValueError
        If the environment variable is not a size such as ``500M`` or ``3221225472``.
    """
    if limit is not None:
        return int(limit)
    text = os.environ.get(LIMIT_ENV, "").strip()
    if not text:
        return DEFAULT_LIMIT
    match = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([kKmMgGtT]?)(?:i?[bB])?", text)
    if match is None:
        raise ValueError(f"${LIMIT_ENV} = {text!r}: expected a size in bytes such as 500M or 2G")
    value = int(float(match.group(1)) * _SUFFIXES[match.group(2).lower()])
    if value < 1:
        raise ValueError(f"${LIMIT_ENV} = {text!r}: the limit must be at least 1 byte")
    return value


def _unsafe_name(name: str) -> str | None:
    if "\\" in name:
        return "holds a backslash"
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        return "is an absolute path"
    if ".." in pathlib.PurePosixPath(name).parts:
        return "leaves the target directory ('..')"
    return None


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n) < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"  # pragma: no cover


def check(path: str | os.PathLike[str], *, limit: int | None = None,
          target: str | os.PathLike[str] | None = None, already: int = 0
          ) -> list[zipfile.ZipInfo]:
    """Check an archive's directory (names, member count, declared sizes) without unpacking.

    Parameters
    ----------
    path : path
        The ZIP archive (``.ssp`` / ``.fmu``).
    limit : int, optional
        Cap on the total declared uncompressed size [bytes] (see :func:`unpack_limit`).
    target : path, optional
        Directory that will receive the members: the declared total must also fit in its file
        system's free space.
    already : int
        Bytes the process has unpacked before [B]; the limit bounds ``already`` + this
        archive (see :func:`unpacked`).

    Returns
    -------
    list of zipfile.ZipInfo
        The members, in archive order.

    Raises
    ------
    ArchiveError
        Not a regular file, unsafe name, too many members, declared total above the limit, or
        not a readable ZIP archive.
    WriteError
        The declared total does not fit in the free space of ``target``'s file system.
    """
    cap = unpack_limit(limit)
    kind = file_kind(path)
    if kind != "regular file":
        raise ArchiveError(path, None, f"is a {kind}, not a regular file")
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise ArchiveError(path, None, f"not a readable ZIP archive ({exc})") from None
    if len(members) > MAX_MEMBERS:
        raise ArchiveError(path, None, f"{len(members)} members, more than the "
                                       f"{MAX_MEMBERS} allowed")
    free = None
    if target is not None:
        free = shutil.disk_usage(target).free - DISK_RESERVE
    total = 0
    for info in members:
        reason = _unsafe_name(info.filename)
        if reason is not None:
            raise ArchiveError(path, info.filename, f"unsafe member name: it {reason}")
        total += info.file_size
        if already + total > cap:
            raise ArchiveError(
                path, info.filename,
                f"declares {_size(info.file_size)}; {_beyond(cap, already)}")
        if free is not None and total > free:
            raise WriteError(
                str(target), f"unpacking {os.fspath(path)} needs {_size(total)} up to member "
                f"{info.filename!r}, only {_size(max(free, 0))} are free (less a reserve of "
                f"{_size(DISK_RESERVE)})")
    return members


def _beyond(cap: int, already: int) -> str:
    """The end of the message of an archive that would pass the limit."""
    if already:
        return (f"with the {_size(already)} this command unpacked before, it would pass the "
                f"limit of {_size(cap)} on everything a command unpacks (set ${LIMIT_ENV} to "
                f"raise it)")
    return (f"the archive would unpack to more than the limit of {_size(cap)} (set "
            f"${LIMIT_ENV} to raise it)")


def extract(path: str | os.PathLike[str], target: str | os.PathLike[str], *,
            limit: int | None = None) -> pathlib.Path:
    """Unpack a ZIP archive into ``target`` (an existing directory) within the limits.

    Every member is checked first (:func:`check`), then written in chunks while counting the
    bytes that really come out, so a member whose header under-declares its size is stopped
    at its declared size and the running total never passes the limit.

    Returns
    -------
    pathlib.Path
        ``target``.

    Raises
    ------
    ArchiveError
        See :func:`check`; also a member inflating beyond its declared size or a CRC error.
        What was written is removed (``target`` itself is kept).
    WriteError
        The file system filled up; names the file and the member.
    """
    _extract(path, pathlib.Path(target), unpack_limit(limit), 0)
    return pathlib.Path(target)


def _extract(path: str | os.PathLike[str], target: pathlib.Path, cap: int, already: int
             ) -> int:
    """:func:`extract` with ``already`` bytes counted against ``cap``; the bytes written."""
    members = check(path, limit=cap, target=target, already=already)
    written = 0
    dest = target
    try:
        with zipfile.ZipFile(path) as archive:
            for info in members:
                dest = target.joinpath(*pathlib.PurePosixPath(info.filename).parts)
                if info.is_dir():
                    dest.mkdir(parents=True, exist_ok=True)
                    continue
                dest.parent.mkdir(parents=True, exist_ok=True)
                member_bytes = 0
                with archive.open(info) as src, open(dest, "wb") as out:
                    while True:
                        try:
                            chunk = src.read(_CHUNK)
                        except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
                            # zipfile stops a member at its declared size: a lying header
                            # shows up here as a CRC error
                            raise ArchiveError(path, info.filename,
                                               f"corrupt member ({exc})") from None
                        if not chunk:
                            break
                        member_bytes += len(chunk)
                        written += len(chunk)
                        if member_bytes > info.file_size:
                            raise ArchiveError(path, info.filename,
                                               f"inflates beyond its declared "
                                               f"{_size(info.file_size)}")
                        if already + written > cap:
                            raise ArchiveError(path, info.filename,
                                               f"unpacking passed the limit of {_size(cap)}"
                                               + (f" ({_size(already)} unpacked before)"
                                                  if already else ""))
                        out.write(chunk)
    except ArchiveError:
        _empty(target)
        raise
    except OSError as exc:
        _empty(target)
        if exc.errno in WRITE_ERRNOS:
            raise WriteError(dest, f"unpacking {os.fspath(path)}", exc.errno) from None
        raise ArchiveError(path, None, f"cannot unpack: {exc}") from None
    except (zipfile.BadZipFile, EOFError) as exc:
        _empty(target)
        raise ArchiveError(path, None, f"cannot unpack: {exc}") from None
    return written


def _empty(directory: pathlib.Path) -> None:
    for child in directory.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child, ignore_errors=True)
        else:
            child.unlink(missing_ok=True)


# --------------------------------------------------------------------------- unpacked copies
#: The process's unpacked archives: (real path, mtime [ns], size [B]) -> directory.
_UNPACKED: dict[tuple[str, int, int], str] = {}
#: Bytes unpacked by this process (and, after :func:`adopt_unpacked`, by its parent).
_spent = [0]


def _archive_key(path: str | os.PathLike[str]) -> tuple[str, int, int]:
    st = os.stat(path)
    return (os.path.realpath(path), st.st_mtime_ns, st.st_size)


def unpacked(path: str | os.PathLike[str], kind: str = "archive") -> pathlib.Path:
    """The unpacked copy of the archive ``path`` in this process, made on first use.

    One copy per archive (same real path, modification time and size) per process, shared by
    every user (the instances of one FMU load one library); removed at exit. The limit
    (:func:`unpack_limit`) bounds the total this process unpacks, counting the copies a parent
    handed over (:func:`adopt_unpacked`).

    Raises
    ------
    ArchiveError
        See :func:`extract`; also when the total would pass the limit.
    WriteError
        The temporary file system filled up.
    """
    key = _archive_key(path)
    known = _UNPACKED.get(key)
    if known is not None and os.path.isdir(known):
        return pathlib.Path(known)
    cap = unpack_limit()
    target = temp_dir(kind)
    try:
        _spent[0] += _extract(path, target, cap, _spent[0])
    except BaseException:
        remove_temp_dir(target)
        raise
    _UNPACKED[key] = str(target)
    return target


def unpacked_bytes() -> int:
    """Bytes this process has unpacked so far [B] (with those of an adopted parent)."""
    return _spent[0]


def shared_unpacked() -> dict[str, object]:
    """The process's unpacked copies and their cost, for :func:`adopt_unpacked` in a child
    (plain data: it crosses a pipe). The copies live as long as this process."""
    return {"copies": [[*key, path] for key, path in _UNPACKED.items()],
            "spent": _spent[0]}


def adopt_unpacked(shared: dict[str, object] | None) -> None:
    """In a child process: reuse the parent's unpacked copies (never removed here: the parent
    owns them) and count what they cost against the limit. Entries whose directory is gone
    (a worker on another machine) are skipped: the child then unpacks its own."""
    if not shared:
        return
    copies = shared.get("copies") or []
    for entry in copies:  # type: ignore[attr-defined]
        real, mtime, size, directory = entry
        if isinstance(directory, str) and os.path.isdir(directory):
            _UNPACKED[(str(real), int(mtime), int(size))] = directory
    _spent[0] = max(_spent[0], int(shared.get("spent") or 0))  # type: ignore[call-overload]


# --------------------------------------------------------------------------- temp dirs
_OWN: dict[str, int] = {}  # directory -> pid of the process that made it


_LOCKS: dict[str, int] = {}  # directory -> fd of its lock file, flock-ed while we live
STALE_AGE = 86400.0  # s: a directory with no lock file is left alone unless this old


def _lock_path(path: str | os.PathLike[str]) -> str:
    return f"{os.fspath(path)}.lock"


def temp_dir(kind: str) -> pathlib.Path:
    """A new temporary directory ``$TMPDIR/cosim-<kind>-<pid>-XXXXXXXX`` removed at exit.

    Its owner holds an exclusive ``flock`` on ``<dir>.lock`` while it lives (a forked child
    shares it), so :func:`sweep_stale` in any process, PID namespace or container tells a
    live directory from one whose owner is gone. The lock file is created (``O_EXCL``) and
    locked *before* the directory is made: a sweeper, which looks only at directories, can
    never find a live one unlocked.
    """
    sweep_stale()
    base = tempfile.gettempdir()
    for _attempt in range(100):
        path = os.path.join(base, f"{_PREFIX}{kind}-{os.getpid()}-{secrets.token_hex(4)}")
        try:
            fd = os.open(_lock_path(path), os.O_CREAT | os.O_EXCL | os.O_WRONLY | os.O_CLOEXEC,
                         0o600)
        except FileExistsError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.mkdir(path, 0o700)
        except BaseException as exc:
            with contextlib.suppress(OSError):
                os.unlink(_lock_path(path))
            os.close(fd)
            if isinstance(exc, FileExistsError):
                continue
            raise
        _LOCKS[path] = fd
        _OWN[path] = os.getpid()
        return pathlib.Path(path)
    raise FileExistsError(f"no free name for a temporary directory {_PREFIX}{kind}-* in {base}")


def _release(path: str) -> None:
    fd = _LOCKS.pop(path, None)
    if fd is None:
        return
    with contextlib.suppress(OSError):
        os.unlink(_lock_path(path))
    with contextlib.suppress(OSError):
        os.close(fd)


def remove_temp_dir(path: str | os.PathLike[str]) -> None:
    """Remove a directory made by :func:`temp_dir` now (instead of at exit)."""
    text = str(path)
    shutil.rmtree(text, ignore_errors=True)
    _OWN.pop(text, None)
    _release(text)


def _remove_own() -> None:
    """At exit: remove this process's directories (a forked child inherits the list but must
    not remove its parent's)."""
    me = os.getpid()
    for path, owner in list(_OWN.items()):
        if owner == me:
            shutil.rmtree(path, ignore_errors=True)
            _release(path)
    _OWN.clear()


def _drop_inherited_locks() -> None:
    """In a forked child: close the parent's lock fds, so the parent's directories count as
    stale once the parent is gone (the child never removes them, see :func:`_remove_own`)."""
    for fd in _LOCKS.values():
        with contextlib.suppress(OSError):
            os.close(fd)
    _LOCKS.clear()


atexit.register(_remove_own)
os.register_at_fork(after_in_child=_drop_inherited_locks)

_swept = False


def sweep_stale(directory: str | os.PathLike[str] | None = None) -> list[str]:
    """Remove ``cosim-<kind>-<pid>-*`` directories whose owner no longer exists.

    A directory is stale when nobody holds the ``flock`` on its ``<dir>.lock`` (see
    :func:`temp_dir`); one without a lock file only when it is older than :data:`STALE_AGE`
    and its pid is not alive here (a pid says nothing across PID namespaces). Runs once per
    process unless ``directory`` is given. Directories of other users are left alone.

    Returns
    -------
    list of str
        The directories removed.
    """
    global _swept
    if directory is None:
        if _swept:
            return []
        _swept = True
    base = pathlib.Path(directory if directory is not None else tempfile.gettempdir())
    removed: list[str] = []
    pattern = re.compile(rf"^{_PREFIX}[A-Za-z0-9_]+-(\d+)-")
    try:
        entries = list(base.iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or not entry.is_dir() or entry.is_symlink():
            continue
        try:
            if entry.stat().st_uid != os.getuid():
                continue
        except OSError:
            continue
        if not _stale(entry, int(match.group(1))):
            continue
        shutil.rmtree(entry, ignore_errors=True)
        with contextlib.suppress(OSError):
            os.unlink(_lock_path(entry))
        removed.append(str(entry))
    return removed


def _stale(entry: pathlib.Path, pid: int) -> bool:
    """Whether the owner of ``entry`` is gone (see :func:`sweep_stale`)."""
    if str(entry) in _LOCKS:
        return False
    try:
        fd = os.open(_lock_path(entry), os.O_WRONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        try:
            old = time.time() - entry.stat().st_mtime > STALE_AGE
        except OSError:
            return False
        return old and not _alive(pid)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # held: the owner lives
        return False
    finally:
        os.close(fd)
    return True


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
