"""Results are streamed and survive a failing slave; files are replaced atomically; repeated
``cosim.simulate`` calls leave no temporary directories behind."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from reliability_helpers import REPO, SSP, needs_build

import cosim
from cosim import InMemorySlave, Variable, in_memory_system
from cosim.results_file import ResultsStream, atomic_write_text, result_rows


def _counter(fail_at: float | None = None) -> InMemorySlave:
    def step(s, t, h):
        if fail_at is not None and t >= fail_at - 1e-12:
            raise RuntimeError(f"counter broke at t = {t:g} s")
        s.values["y"] = t + h
    return InMemorySlave("counter", [Variable("y", 0, "Real", "output", "continuous", 0.0)],
                         step=step)


def test_rows_up_to_a_failure_are_on_disk(tmp_path):
    slave = _counter(fail_at=2.5)
    system = in_memory_system([slave], [], base_step_size=0.01, stop_time=10.0)
    with pytest.raises(Exception, match="counter broke"):
        cosim.simulate(system, slaves={"counter": slave}, out_dir=tmp_path, flush_interval=0.5)
    data = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1)
    # the steps [0, 2.5) completed: rows at t = 0, 0.01, ..., 2.5, each y = t
    assert data.shape[0] == 251
    np.testing.assert_allclose(data[:, 0], data[:, 1], atol=1e-12)
    assert data[-1, 0] == pytest.approx(2.5)
    assert not (tmp_path / "results.csv.part").exists()
    assert "counter broke" in (tmp_path / "meta.json").read_text()


def test_stream_lags_at_most_one_flush_interval(tmp_path):
    path = tmp_path / "r.csv"
    stream = ResultsStream(path, ["y"], flush_interval=1.0)
    h = 0.1
    for k in range(1, 56):  # hand over one row per step, as a stepping core would in bulk
        t = k * h
        stream.rows(t, np.array([t]), np.array([[2 * t]]))
        on_disk = result_rows(stream.partial)
        assert (k - on_disk) * h <= 1.0 + 1e-9, f"{k - on_disk} rows only in memory at t={t}"
    assert not path.exists()
    stream.close()
    stream.close()  # idempotent
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (55, 2) and not stream.partial.exists()


def test_atomic_write_never_leaves_a_truncated_file(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    atomic_write_text(path, "old, complete\n")

    def broken_replace(*_a):
        raise KeyboardInterrupt  # an interrupt exactly at the rename

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(path, "new")
    assert path.read_text() == "old, complete\n"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


@needs_build
def test_simulate_in_a_loop_leaves_nothing_behind(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    script = textwrap.dedent(f"""
        import os, cosim
        for _ in range(3):
            cosim.simulate({str(SSP)!r}, stop_time=0.05)
            names = os.listdir({str(tmp)!r})
            print(sorted(n for n in names if not n.endswith(".lock")))
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "TMPDIR": str(tmp)})
    assert proc.returncode == 0, proc.stderr
    # during the process: one unpacked SSP and one copy per FMU, made by the first run and
    # reused by the next (no growth); after it: nothing
    first, *later = proc.stdout.split("\n")[:3]
    kinds = sorted(n.split("-")[1] for n in ast.literal_eval(first))
    assert kinds == ["fmu"] * 6 + ["ssp"], first
    assert later == [first] * 2
    assert list(tmp.iterdir()) == []


