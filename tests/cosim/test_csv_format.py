"""cosim.csv_format: every double as '%.17g' prints it (numpy.savetxt's text, byte for byte),
read back as the same double, from C and from the Python fallback alike."""

from __future__ import annotations

import io

import numpy as np
import pytest

from cosim import csv_format, native
from cosim.results_file import ResultsStream, write_csv


def _awkward_doubles() -> np.ndarray:
    """Random bit patterns (every exponent, NaN payloads, subnormals), signal-like values over
    the range a result file holds, powers of ten and their neighbours, and the edges."""
    rng = np.random.default_rng(20)
    patterns = rng.integers(0, 2**64, 60_000, dtype=np.uint64).view(np.float64)
    signals = rng.standard_normal(100_000) * 10.0 ** rng.uniform(-13, 18, 100_000)
    grid = np.arange(-3000, 3000) * 0.001  # t0 + n h, as the time column holds
    tens = 10.0 ** np.arange(-30, 30, dtype=float)
    near = np.concatenate([tens, np.nextafter(tens, 0), np.nextafter(tens, np.inf)])
    edges = np.array([0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, 2.2250738585072014e-308,
                      1.7976931348623157e308, 0.1, 0.5, 1e-5, 9.9999999999999995e-5,
                      99999999999999999.0, 123456789012345678.0, 2.0**53, 2.0**53 + 2])
    values = np.concatenate([patterns, signals, grid, near, -near, edges,
                             2.0 ** np.arange(-1074, 1024)])
    return values[: values.size // 9 * 9].reshape(-1, 9)


@pytest.fixture(scope="module")
def table() -> np.ndarray:
    return _awkward_doubles()


def test_c_text_is_savetxts_text_byte_for_byte(table):
    if csv_format.formatter_notice():
        pytest.skip(csv_format.formatter_notice())
    expected = io.StringIO()
    np.savetxt(expected, table, delimiter=",", fmt="%.17g")
    assert csv_format.format_rows(table) == expected.getvalue().encode()
    assert csv_format.format_rows(table, use_c=False) == expected.getvalue().encode()


def test_the_text_reads_back_as_the_same_doubles(table):
    text = csv_format.format_rows(table).decode()
    back = np.array([[float(v) for v in line.split(",")] for line in text.splitlines()])
    same = (back.view(np.uint64) == table.view(np.uint64)) | (np.isnan(back) & np.isnan(table))
    assert same.all()


def test_blocks_and_an_empty_table(table, monkeypatch):
    monkeypatch.setattr(csv_format, "BLOCK_ROWS", 1000)  # several blocks through one buffer
    out = io.BytesIO()
    csv_format.write_rows(out, table)
    assert out.getvalue() == csv_format.format_rows(table)
    assert csv_format.format_rows(np.zeros((0, 3))) == b""
    assert csv_format.format_rows(np.zeros((2, 0))) == b"\n\n"
    with pytest.raises(ValueError, match="2-D"):
        csv_format.format_rows(np.zeros(3))


def test_without_a_compiler_the_same_text_from_python(table, monkeypatch, tmp_path):
    monkeypatch.setattr(csv_format, "_LIBRARY", None)
    monkeypatch.setattr(csv_format, "_NOTICE", "")
    monkeypatch.setenv("GYROSTAB_CORE_CACHE", str(tmp_path / "empty"))
    monkeypatch.setattr(native, "compiler", lambda: None)
    assert "no C compiler" in csv_format.formatter_notice()
    assert csv_format.format_rows(table[:500]) == csv_format.format_rows(table[:500], use_c=False)


def test_result_files_round_trip_the_recorded_doubles(tmp_path):
    rng = np.random.default_rng(3)
    time = np.arange(2001) * 1e-3
    data = rng.standard_normal((time.size, 4)) * [1e-3, 1.0, 1e3, 1e-9]
    names = ["ship.roll", "a,b", "gyro.tau_roll", "x.y"]
    whole = write_csv(tmp_path / "whole.csv", time, names, data)
    stream = ResultsStream(tmp_path / "streamed.csv", names, flush_interval=0.3)
    for k in range(0, time.size, 250):  # the rows in pieces, as a run hands them over
        stream.rows(time[min(k + 249, time.size - 1)], time[k:k + 250], data[k:k + 250])
    streamed = stream.close()
    assert whole.read_bytes() == streamed.read_bytes()
    lines = whole.read_text().splitlines()
    assert lines[0] == 'time,ship.roll,"a,b",gyro.tau_roll,x.y'
    back = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert np.array_equal(back[:, 0], time) and np.array_equal(back[:, 1:], data)
