"""Result rows as CSV text, exactly and fast: every double as ``'%.17g'`` prints it.

Seventeen significant digits, correctly rounded, read back as the same double: the text
``numpy.savetxt(..., fmt="%.17g", delimiter=",")`` writes, byte for byte, at about 1/20 of its
cost (``csv_format.c``: the digits of most values in exact 128-bit integer arithmetic,
``snprintf`` for the rest; compiled on first use by :func:`cosim.native.load`). Without a
C compiler the same text comes from Python's ``%`` formatting, a block of rows at a time.

:func:`write_rows` is what the result files use (:mod:`cosim.results_file`).
"""

from __future__ import annotations

import ctypes
import pathlib
from typing import IO, Any

import numpy as np

from . import native

__all__ = ["format_rows", "write_rows", "formatter_notice", "BLOCK_ROWS"]

SOURCE = pathlib.Path(__file__).with_name("csv_format.c")
FLAGS = ("-O2", "-std=c99", "-shared", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra")
#: Rows formatted per call (bounds the text buffer: 4096 rows x 46 columns ~ 4.7 MB).
BLOCK_ROWS = 4096
_WIDTH = 25  # characters per value at most: "-1.2345678901234567e-308" and its separator

_LIBRARY: Any = None
_NOTICE = ""


def _library() -> Any:
    global _LIBRARY, _NOTICE
    if _LIBRARY is None and not _NOTICE:
        lib, notice = native.load(SOURCE, FLAGS, "cosim-csv", ctypes.CDLL, "CSV formatter")
        if lib is None:
            _NOTICE = notice + ", formatting in Python"
        else:
            lib.csv_format_rows.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64,
                                            ctypes.c_void_p, ctypes.c_int64]
            lib.csv_format_rows.restype = ctypes.c_int64
            _LIBRARY = lib
    return _LIBRARY


def formatter_notice() -> str:
    """``""`` when the C formatter is in use, else the one-line reason it is not."""
    _library()
    return _NOTICE


def _format_python(table: np.ndarray) -> bytes:
    rows, cols = table.shape
    if rows == 0:
        return b""
    line = ",".join(["%.17g"] * cols) + "\n" if cols else "\n"
    return ((line * rows) % tuple(table.ravel().tolist())).encode("ascii")


def _format_c(lib: Any, table: np.ndarray, buffer: np.ndarray) -> memoryview:
    """The text of ``table`` in ``buffer`` (grown if too small: the caller keeps
    ``result.obj``)."""
    rows, cols = table.shape
    need = max(1, rows * (cols * _WIDTH + 1))
    if buffer.size < need:
        buffer = np.empty(need, dtype=np.uint8)
    length = lib.csv_format_rows(table.ctypes.data, rows, cols, buffer.ctypes.data, buffer.size)
    if length < 0:  # pragma: no cover - the size above is the C side's bound
        raise RuntimeError("csv_format_rows: buffer too small")
    return buffer.data[:length]


def format_rows(table: np.ndarray, *, use_c: bool = True) -> bytes:
    """The rows of a 2-D float table as CSV lines (``,`` between values, ``\\n`` after each row).

    Parameters
    ----------
    table : ndarray, shape (rows, columns)
        Converted to C-contiguous float64.
    use_c : bool
        ``False`` formats in Python (the fallback; the same text).
    """
    table = _table(table)
    lib = _library() if use_c else None
    if lib is None:
        return _format_python(table)
    return bytes(_format_c(lib, table, np.empty(0, dtype=np.uint8)))


def write_rows(handle: IO[bytes], table: np.ndarray, *, use_c: bool = True) -> None:
    """Write the rows of ``table`` (2-D, floats) to a binary file as :func:`format_rows` gives
    them, :data:`BLOCK_ROWS` at a time through one buffer."""
    table = _table(table)
    lib = _library() if use_c else None
    buffer = np.empty(0, dtype=np.uint8)
    for first in range(0, table.shape[0], BLOCK_ROWS):
        block = table[first:first + BLOCK_ROWS]
        if lib is None:
            handle.write(_format_python(block))
            continue
        text = _format_c(lib, block, buffer)
        buffer = text.obj  # type: ignore[assignment]  # the (possibly grown) buffer, reused
        handle.write(text)


def _table(table: np.ndarray) -> np.ndarray:
    table = np.ascontiguousarray(table, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"a 2-D table of rows is needed, got shape {table.shape}")
    return table
