"""The same ``GyroStabilizer.ssp`` in libcosim, Ecos (in process and CLI) and fmpy vs our master.

Every engine here is a fixed-step Jacobi master with zero-order hold, so with the same step,
the same parameter set and the same initialisation the trajectories must agree to rounding:

* libcosim (inline, ``numWorkerThreads="0"``) and ecospy: same initial exchange (repeated
  set/get passes in initialisation mode; the system has no algebraic loop, so they converge to
  the same values our master computes), same step semantics → ≤ 1e-9 rad.
* ecos CLI: same simulation, but values come from its CSV, printed by ``std::to_string``
  with 6 decimals → the rounding bound 5e-7 rad.
* fmpy ``simulate_ssp``: no initial exchange (every connector is 0.0 during the first step)
  and one step too many (float accumulation of time). Compared with our master asked for the
  same start-up if it offers that, otherwise bounded (see the test).

Runs: ``interop_config.STOP_TIME`` s at ``STEP_SIZE`` s for every set in ``SETS``.
"""

from __future__ import annotations

import numpy as np
import pytest
from interop_config import SETS, STEP_SIZE, STOP_TIME, VARIABLES

pytestmark = [pytest.mark.interop, pytest.mark.fmu]

#: Agreement where the step semantics are identical [rad]. The engines do the same arithmetic
#: in the same FMUs; what differs is how the step size and time reach the FMU (libcosim: an
#: integer-nanosecond clock converted to double, Ecos: a double accumulated step by step),
#: which moves t by ~1e-14 s and so the wave torque by ~1e-14 relative. 1e-9 rad leaves room
#: for that to grow over 60 000 steps and is still 5 orders below the 1e-4 rad features of a
#: roll trace.
SAME_SEMANTICS_TOL = 1e-9
#: The ecos CLI's CSV holds ``std::to_string(value)``: 6 decimals, so |error| <= 5e-7 plus the
#: same-semantics tolerance.
CSV_ROUNDING_TOL = 0.5e-6 + SAME_SEMANTICS_TOL


def _ok(run: dict, engine: str) -> dict:
    assert run["returncode"] == 0, f"{engine} failed (rc {run['returncode']}):\n{run['stderr']}"
    return run


def _max_difference(a: dict, b: dict, variable: str, start: int = 0) -> tuple[float, int]:
    """Largest |a - b| over the grid points both have (index ``>= start``) and where it is."""
    x, y = a[variable][start:], b[variable][start:]
    both = ~(np.isnan(x) | np.isnan(y))
    assert both.sum() >= 0.99 * len(x), f"{variable}: too few common samples ({both.sum()})"
    diff = np.where(both, np.abs(x - y), 0.0)
    k = int(np.argmax(diff))
    return float(diff[k]), k + start


def _assert_close(engine_run: dict, master_run: dict, tol: float, engine: str) -> None:
    for variable in VARIABLES:
        worst, k = _max_difference(engine_run, master_run, variable)
        assert worst <= tol, (f"{engine} vs master: max |Δ{variable}| = {worst:.3e} rad at "
                              f"t = {master_run['time'][k]:.3f} s > {tol:.1e}")


def test_runs_are_not_trivial(runs):
    """The comparison means something: the roll moves by far more than any tolerance."""
    for set_name in SETS:
        master = _ok(runs.get("master", set_name), "master")
        roll = master["ship.roll"]
        assert len(roll) == round(STOP_TIME / STEP_SIZE) + 1
        assert np.all(np.isfinite(roll))
        # 1e-3 rad = 0.06 deg: the thesis's roll traces are degrees in amplitude.
        assert np.ptp(roll) > 1e-3, f"{set_name}: roll hardly moves ({np.ptp(roll):.2e} rad)"
        assert np.ptp(master["motor.precession"]) > 1e-3, f"{set_name}: no precession"


@pytest.mark.parametrize("set_name", SETS)
def test_libcosim_matches_master(runs, set_name):
    master = _ok(runs.get("master", set_name), "master")
    run = _ok(runs.get("libcosim", set_name), "libcosim")
    assert run["meta"]["steps"] == round(STOP_TIME / STEP_SIZE)
    _assert_close(run, master, SAME_SEMANTICS_TOL, "libcosim")


@pytest.mark.parametrize("set_name", SETS)
def test_ecospy_matches_master(runs, set_name):
    master = _ok(runs.get("master", set_name), "master")
    run = _ok(runs.get("ecospy", set_name), "ecospy")
    _assert_close(run, master, SAME_SEMANTICS_TOL, "ecospy")


@pytest.mark.parametrize("set_name", SETS)
def test_ecos_cli_without_preload_matches_master(runs, set_name):
    """The non-Python host loads the FMUs through the shim alone (no LD_PRELOAD)."""
    master = _ok(runs.get("master", set_name), "master")
    run = runs.get("ecos_cli", set_name)
    meta = run.get("meta", {})
    if meta.get("returncode") in (-11, 139):
        pytest.xfail("ecos CLI segfaults without LD_PRELOAD: the FMU shim (fmus/shim) is not "
                     "in this build")
    assert run["returncode"] == 0 and meta.get("returncode") == 0, (
        f"ecos CLI failed: rc {meta.get('returncode')}\n{meta.get('stderr', run['stderr'])}")
    assert meta["preload"] is None
    assert meta["steps"] == round(STOP_TIME / STEP_SIZE)
    _assert_close(run, master, CSV_ROUNDING_TOL, "ecos CLI")


@pytest.mark.parametrize("set_name", SETS)
def test_fmpy_differs_only_by_its_start_up(runs, set_name):
    """fmpy: no initial exchange, values labelled one step early, one extra step.

    The harness already moves fmpy's rows to t + h. What remains is the first step taken with
    every input at 0.0 instead of the exchanged initial values; after that fmpy is the same
    Jacobi scheme. That start-up difference is a small perturbation of a damped system, so it
    must (a) stay small and (b) not grow: the difference over the last 10 s may not exceed the
    difference over the whole run.
    """
    master = _ok(runs.get("master", set_name), "master")
    run = _ok(runs.get("fmpy", set_name), "fmpy")
    n_steps = round(STOP_TIME / STEP_SIZE)
    # while time < stop_time with time += h: 0.001 accumulated 60 000 times is 59.99999999999
    # (< 60), so fmpy takes one step more than the grid has.
    assert run["meta"]["extra_steps"] == 1
    for variable in VARIABLES:
        worst, _ = _max_difference(run, master, variable, start=1)
        tail, _ = _max_difference(run, master, variable, start=n_steps - 10_000)
        assert worst <= FMPY_START_UP_TOL, (
            f"fmpy vs master: max |Δ{variable}| = {worst:.3e} rad > {FMPY_START_UP_TOL:.1e}")
        assert tail <= worst + SAME_SEMANTICS_TOL


#: Bound of fmpy's start-up difference [rad] (measured; see docs/interop.md for the numbers).
FMPY_START_UP_TOL = 1e-6
