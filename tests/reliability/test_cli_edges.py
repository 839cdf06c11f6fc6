"""Edges of ``cosim run``: a clear one-line usage error (exit 2) before anything runs."""

from __future__ import annotations

import pytest
from reliability_helpers import SSP, cosim, needs_build

from cosim import cli

pytestmark = needs_build


@pytest.fixture
def nothing_runs(monkeypatch):
    """Fail the test if a simulation or the baseline worker starts."""
    import cosim.run

    def refuse(*_a, **_k):
        raise AssertionError("a simulation started")

    monkeypatch.setattr(cosim.run, "simulate", refuse)
    monkeypatch.setattr(cli, "BaselineJob", refuse)


CASES = {
    "step longer than the run": (["--step", "5", "--stop-time", "1"], "longer than the run"),
    "step count beyond memory": (["--step", "1e-12"], "GiB of memory"),
    "step not dividing the run": (["--step", "0.3", "--stop-time", "0.5"], "not a whole number"),
    "event after the run": (["--event", "500:sensor.roll_meas=0"], "outside the run"),
    "event at the stop time": (["--event", "180:sensor.roll_meas=0"], "outside the run"),
    "event before the start": (["--event=-1:sensor.roll_meas=0"], "outside the run"),
    "missing scenario file": (["--scenario", "/no/such/scenario.toml"], "no such file"),
    "unmatched record pattern": (["--record", "nothing.*"], "no recordable variable matches"),
    # exit 1 "cannot convert float infinity to integer" before
    "stop time beyond any count": (["--stop-time", "1e308"], "at most 2**53 steps"),
    "stop time beyond memory": (["--stop-time", "1e12"], "GiB of memory"),
    # ran seed 5 before (4294967301 mod 2**32), while summary.json said 4294967301
    "integer beyond FMI's 32 bits": (["--param", "wave.seed=4294967301"],
                                     "outside FMI's 32-bit Integer range"),
    "negative integer beyond 32 bits": (["--param", "wave.seed=-2147483649"],
                                        "outside FMI's 32-bit Integer range"),
    # grew without bound (and ignored SIGTERM) before
    "seed count beyond the bound": (["--seeds", "100000000000000000000000"],
                                    "must be from 1 to 10000"),
    "seed count as a float": (["--seeds", "1e23"], "is not a whole number"),
    "negative stop time": (["--stop-time", "-1"], "argument --stop-time"),
    "unknown option": (["--bogus"], "unrecognized arguments: --bogus"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_usage_error_before_anything_runs(case, tmp_path, capsys, nothing_runs):
    args, words = CASES[case]
    out = tmp_path / "out"
    code = cli.main(["run", str(SSP), "--no-plot", "--out", str(out), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == cli.EXIT_USAGE, err
    assert len(err) == 1 and err[0].startswith("usage error"), err
    if words:
        assert words in err[0]
    assert not out.exists(), "the output directory must not be created"


@pytest.mark.parametrize("sub", ["", "/inner"])
def test_out_that_is_a_file(sub, tmp_path, capsys, nothing_runs):
    blocker = tmp_path / "a_file"
    blocker.write_text("keep me")
    code = cli.main(["run", str(SSP), "--out", f"{blocker}{sub}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == cli.EXIT_USAGE and len(err) == 1, err
    assert ("is not a directory" in err[0]) if not sub else ("is a file" in err[0]), err
    assert blocker.read_text() == "keep me"


def test_not_an_ssp_is_named_by_the_users_file(tmp_path, private_tmp):
    import zipfile

    path = tmp_path / "holiday.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("photo.jpg", b"\xff\xd8")
    proc = cosim(["run", str(path), "--no-baseline"], private_tmp)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert str(path) in lines[0] and "SystemStructure.ssd" in lines[0]
    assert "cosim-ssp" not in lines[0], "the temporary directory must not be named"
    assert list(private_tmp.iterdir()) == []


def test_integers_beyond_32_bits_are_refused_by_the_library_too():
    from cosim.ssp.parameter_values import convert_value
    from cosim.ssp.system import FMI_INTEGER_MAX, FMI_INTEGER_MIN, parse_value
    from gyrostab.errors import ParameterError

    assert convert_value("wave", "seed", "Integer", FMI_INTEGER_MAX) == 2**31 - 1
    assert convert_value("wave", "seed", "Integer", "-2147483648") == FMI_INTEGER_MIN
    for bad in (2**32 + 5, "4294967301", 2.0**40):
        with pytest.raises(ParameterError, match=r"wave\.seed = .*outside FMI's 32-bit"):
            convert_value("wave", "seed", "Integer", bad)
    with pytest.raises(ValueError, match="outside FMI's 32-bit"):
        parse_value("Integer", "4294967301")  # an SSV value
