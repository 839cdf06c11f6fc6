"""Build zip bombs that are small on disk (tests of :mod:`cosim.ssp.archive`).

The deflate stream of ``n`` MiB of zeros is built from one compressed MiB: after a full flush
the compressor's history is empty, so every following MiB compresses to the same bytes, and
the stream is ``first + repeat * (n - 1) + end`` (a few kB per GiB, built in milliseconds).
The member's CRC is the true one (so the archive is a valid ZIP); its declared size can be
set falsely to test the header check and the byte counting separately.
"""

from __future__ import annotations

import pathlib
import struct
import zipfile
import zlib

MiB = 1024 * 1024


def zeros_deflate(mebibytes: int) -> bytes:
    """Raw deflate stream of ``mebibytes`` MiB of zero bytes."""
    comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = bytes(MiB)
    first = comp.compress(block) + comp.flush(zlib.Z_FULL_FLUSH)
    repeat = comp.compress(block) + comp.flush(zlib.Z_FULL_FLUSH)
    return first + repeat * (mebibytes - 1) + comp.flush(zlib.Z_FINISH)


def _entry(name: str, method: int, data: bytes, crc: int, usize: int) -> tuple[bytes, bytes]:
    raw = name.encode()
    head = struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc,
                       len(data), usize, len(raw), 0)
    central = struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21, crc,
                          len(data), usize, len(raw), 0, 0, 0, 0, 0, 0)
    return head + raw + data, central + raw


def write_zip(path: pathlib.Path, members: list[tuple[str, int, bytes, int, int]]) -> pathlib.Path:
    """Write a ZIP of ``(name, method, stored_bytes, crc, declared_size)`` members."""
    local, central = b"", b""
    for name, method, data, crc, usize in members:
        head, cdir = _entry(name, method, data, crc, usize)
        offset = len(local)
        local += head
        central += cdir[:42] + struct.pack("<L", offset) + cdir[46:]
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(members), len(members),
                      len(central), len(local), 0)
    path.write_bytes(local + central + end)
    return path


def bomb(path: pathlib.Path, mebibytes: int = 3 * 1024, *, declared: int | None = None,
         base: pathlib.Path | None = None, name: str = "resources/zeros.bin") -> pathlib.Path:
    """A ZIP (an SSP when ``base`` is an ``.ssp``: its members are copied first) with one
    member inflating to ``mebibytes`` MiB of zeros, declaring ``declared`` bytes (default
    the truth)."""
    members = []
    if base is not None:
        with zipfile.ZipFile(base) as src:
            for info in src.infolist():
                data = src.read(info)
                members.append((info.filename, 0, data, zlib.crc32(data), len(data)))
    size = mebibytes * MiB if declared is None else declared
    crc, block = 0, bytes(MiB)
    for _ in range(mebibytes):
        crc = zlib.crc32(block, crc)
    members.append((name, 8, zeros_deflate(mebibytes), crc, size))
    return write_zip(path, members)
