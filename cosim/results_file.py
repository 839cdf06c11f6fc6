"""Results that survive interrupts and crashes: a streaming CSV writer and atomic writes.

:class:`ResultsStream` appends the recorded rows to ``results.csv.part`` while the run goes
on, at least every ``flush_interval`` simulated seconds (the rows in between are its bounded
buffer), and renames the file to ``results.csv`` when closed. SIGINT and SIGTERM (see
:mod:`cosim.interrupt`) and FMU errors close it normally; after SIGKILL or a crash of the
process, ``results.csv.part`` holds every row up to the last flush, each line complete except
possibly the very last one.

Its interface is deliberately narrow so that any stepping loop can feed it::

    stream = ResultsStream(path, names, flush_interval=1.0)
    stream.rows(t_now, time, data)   # the rows recorded since the last call, in order
    stream.close()                   # flush, fsync, rename .part -> path (atomic)

:class:`cosim.observers.RecorderStream` is the observer that feeds it from a
:class:`cosim.Recorder` in the Python stepping loop.

Every value is written as ``'%.17g'`` prints it (read back as the same double;
:mod:`cosim.csv_format`, in blocks of rows).

:func:`write_csv` (a whole result table), :func:`atomic_write_text` and :func:`atomic_target`
write result files through a temporary file in the same directory and :func:`os.replace`, so
a file is either the old complete one or the new complete one, never truncated.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
from collections.abc import Iterator, Sequence
from typing import IO

import numpy as np

from .csv_format import write_rows
from .errors import WRITE_ERRNOS, WriteError
from .interrupt import signals_blocked

__all__ = ["ResultsStream", "atomic_write_text", "atomic_target", "csv_header", "write_csv",
           "result_rows", "PARTIAL_SUFFIX", "DEFAULT_FLUSH_INTERVAL"]

#: Suffix of the file being streamed (``results.csv.part``).
PARTIAL_SUFFIX = ".part"
#: Default flush interval [simulated s].
DEFAULT_FLUSH_INTERVAL = 1.0


def csv_header(names: Sequence[str]) -> str:
    """``time,name,...`` (names holding a comma quoted), fmpy's result CSV header."""
    return ",".join(["time", *(f'"{n}"' if "," in n else n for n in names)])


def _fsync_dir(directory: pathlib.Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_target(path: str | os.PathLike[str]) -> Iterator[pathlib.Path]:
    """Yield a temporary path next to ``path`` (same suffix); on success fsync it and
    rename it to ``path``; on failure remove it."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            yield tmp
        except OSError as exc:  # the body's write failed: a full disk, say
            if exc.filename is None or exc.errno in WRITE_ERRNOS:
                raise WriteError.wrap(exc, path) from exc
            raise
        try:
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            os.replace(tmp, path)
        except OSError as exc:
            raise WriteError.wrap(exc, path) from exc
        _fsync_dir(path.parent)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> pathlib.Path:
    """Write ``text`` to ``path`` atomically (temporary file + rename)."""
    with atomic_target(path) as tmp:
        tmp.write_text(text)
    return pathlib.Path(path)


def write_csv(path: str | pathlib.Path, time: np.ndarray, names: Sequence[str],
              data: np.ndarray) -> pathlib.Path:
    """Write ``time`` and the columns of ``data`` as CSV (fmpy's ``write_csv`` layout),
    atomically (temporary file + rename)."""
    path = pathlib.Path(path)
    table = np.column_stack([time, data]) if len(names) else time.reshape(-1, 1)
    with atomic_target(path) as tmp:  # never a truncated file, whatever interrupts
        with open(tmp, "wb") as handle:
            handle.write((csv_header(names) + "\n").encode())
            write_rows(handle, table)
    return path


class ResultsStream:
    """Stream result rows to ``path + ".part"``; :meth:`close` renames it to ``path``.

    Parameters
    ----------
    path : path
        The final CSV file (``DIR/results.csv``).
    names : sequence of str
        Column names after ``time``.
    flush_interval : float
        Simulated seconds [s] of rows kept in memory at most before they are written.

    Attributes
    ----------
    rows_written : int
        Rows on disk so far (complete lines).
    error : WriteError or None
        Why a write failed (then every later call raises it again: the file is never
        reported as written). ``partial`` keeps the rows written before the failure.

    Raises
    ------
    WriteError
        From any method: a write, the fsync or the final rename failed (a full disk, say);
        it names the file.
    """

    def __init__(self, path: str | os.PathLike[str], names: Sequence[str], *,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL) -> None:
        if not flush_interval > 0:
            raise ValueError(f"ResultsStream: flush_interval must be > 0 s, got {flush_interval}")
        self.path = pathlib.Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.names = list(names)
        self.flush_interval = float(flush_interval)
        self.rows_written = 0
        self.last_time: float | None = None
        self._pending: list[tuple[np.ndarray, np.ndarray]] = []
        self._flushed_at: float | None = None
        self.error: WriteError | None = None
        self._file: IO[bytes] | None = None
        with self._writing(self.partial):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.partial, "wb")  # noqa: SIM115 - kept open
            self._file.write((csv_header(self.names) + "\n").encode())
            self._file.flush()

    @contextlib.contextmanager
    def _writing(self, target: pathlib.Path) -> Iterator[None]:
        """Turn an ``OSError`` of the block into a :class:`WriteError` naming ``target``,
        remembered in :attr:`error`; the open file is closed (the stream is then dead)."""
        try:
            yield
        except OSError as exc:
            self.error = WriteError(target, f"{self.rows_written} rows written to "
                                    f"{self.partial} before", exc.errno)
            if self._file is not None:
                with contextlib.suppress(OSError):
                    self._file.close()
                self._file = None
            raise self.error from exc

    def rows(self, t_now: float, time: np.ndarray, data: np.ndarray) -> None:
        """Take the rows recorded since the last call (``time`` [s], ``data`` of shape
        ``(len(time), len(names))``) and write everything once ``flush_interval`` simulated
        seconds have passed since the last write."""
        if self.error is not None:
            raise self.error
        if self._file is None:
            raise RuntimeError(f"ResultsStream {self.path} is closed")
        if len(time):
            self._pending.append((np.array(time, dtype=float),
                                  np.array(data, dtype=float).reshape(len(time), -1)))
        if self._flushed_at is None:
            self._flushed_at = float(t_now)
        if float(t_now) - self._flushed_at >= self.flush_interval - 1e-12:
            self.flush()
            self._flushed_at = float(t_now)

    def flush(self) -> None:
        """Write the buffered rows now (whole lines; the OS has them when this returns)."""
        if self.error is not None:
            raise self.error
        if self._file is None or not self._pending:
            return
        time = np.concatenate([t for t, _ in self._pending])
        data = np.concatenate([d for _, d in self._pending])
        self._pending.clear()
        table = np.column_stack([time, data]) if self.names else time.reshape(-1, 1)
        with self._writing(self.partial):
            write_rows(self._file, table)
            self._file.flush()
        self.rows_written += len(time)
        self.last_time = float(time[-1])

    def close(self) -> pathlib.Path:
        """Flush, fsync and rename ``.part`` to the final name (idempotent). Signals are held
        off meanwhile, so the rename happens or not, never half. A failure raises (and
        re-raises on every later call) a :class:`WriteError`; ``.part`` is then kept."""
        if self.error is not None:
            raise self.error
        if self._file is None:
            return self.path
        with signals_blocked():
            self.flush()
            with self._writing(self.partial):
                os.fsync(self._file.fileno())
                self._file.close()
            self._file = None
            with self._writing(self.path):
                os.replace(self.partial, self.path)
            _fsync_dir(self.path.parent)
        return self.path


def result_rows(path: str | os.PathLike[str]) -> int:
    """Number of complete data rows in a results CSV (for reports and tests)."""
    with open(path, "rb") as handle:
        data = handle.read()
    lines = data.count(b"\n")
    return max(0, lines - 1)

