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

from pathlib import Path

import numpy as np
import pytest
from interop_config import (
    CSV_ROUNDING_TOL,
    SAME_SEMANTICS_TOL,
    SETS,
    STEP_SIZE,
    STOP_TIME,
    VARIABLES,
    WAVE_TORQUE_TOL,
)

from cosim.ssp.reader import load_system

pytestmark = [pytest.mark.interop, pytest.mark.fmu]



def _controller(runs, set_name: str) -> dict:
    """``{parameter: value}`` of the controller in ``set_name``."""
    return load_system(runs.ssp).parameter_values(set_name)["controller"]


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
        limit = max(tol, WAVE_TORQUE_TOL) if variable == "wave.tau_wave" else tol
        assert worst <= limit, (f"{engine} vs master: max |Δ{variable}| = {worst:.3e} at "
                                f"t = {master_run['time'][k]:.3f} s > {limit:.1e}")


def test_runs_are_not_trivial(runs):
    """The comparison means something: the roll moves by far more than any tolerance."""
    for set_name in SETS:
        master = _ok(runs.get("master", set_name), "master")
        roll = master["ship.roll"]
        assert len(roll) == round(STOP_TIME / STEP_SIZE) + 1
        assert np.all(np.isfinite(roll))
        # 1e-3 rad = 0.06 deg: the thesis's roll traces are degrees in amplitude.
        assert np.ptp(roll) > 1e-3, f"{set_name}: roll hardly moves ({np.ptp(roll):.2e} rad)"
        # The controller starts at the set's enable_time (40 s): the runs must cover it, so the
        # comparison exercises the control law, not only the uncontrolled rig.
        enable = round(_controller(runs, set_name)["enable_time"] / STEP_SIZE)
        assert enable < len(roll) - 1000
        precession = master["motor.precession"]
        assert np.ptp(precession[enable:]) > 10 * np.ptp(precession[:enable]), set_name


@pytest.mark.parametrize("set_name", SETS)
def test_libcosim_matches_master(runs, set_name):
    master = _ok(runs.get("master", set_name), "master")
    run = _ok(runs.get("libcosim", set_name), "libcosim")
    assert run["meta"]["steps"] == round(STOP_TIME / STEP_SIZE)
    _assert_close(run, master, SAME_SEMANTICS_TOL, "libcosim")


@pytest.mark.parametrize("set_name", SETS)
def test_ecospy_matches_master(runs, set_name, ecos_engine):
    master = _ok(runs.get("master", set_name), "master")
    run = _ok(runs.get("ecospy", set_name), "ecospy")
    _assert_close(run, master, SAME_SEMANTICS_TOL, "ecospy")


@pytest.mark.parametrize("set_name", SETS)
def test_ecos_cli_without_preload_matches_master(runs, set_name, ecos_engine):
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


def test_ecos_cli_stops_one_step_early(runs, ecos_engine):
    """Documented gap: ``--stopTime T`` gives N - 1 steps when T = N·h (accumulated clock)."""
    run = runs.get("ecos_cli", "default", stop_time=5.0, stop_margin=0.0)
    if run.get("meta", {}).get("returncode") in (-11, 139):
        pytest.xfail("ecos CLI segfaults without LD_PRELOAD (no FMU shim in this build)")
    assert run["meta"]["returncode"] == 0, run["meta"]["stderr"]
    assert run["meta"]["steps"] == round(5.0 / STEP_SIZE) - 1


@pytest.mark.parametrize("set_name", SETS)
def test_fmpy_equals_libcosim_with_fmpy_start_up(runs, set_name):
    """fmpy = the same Jacobi scheme, started with every input at 0.0 for the first step.

    fmpy does no initial exchange: its connectors start at 0.0 and are copied only after the
    first step. libcosim reproduces exactly that when a scenario overrides every connected
    input with 0.0 for the step from t = 0 (``zero_inputs_first_step``); since libcosim equals
    our master to 1e-9 (above), fmpy differs from our master by that start-up alone.
    fmpy's rows are labelled one step early (the harness moves them to t + h) and its loop
    ``while time < stop_time: time += h`` takes one step too many when the accumulated time
    falls short of stop_time (60 000 × 0.001 does).
    """
    run = _ok(runs.get("fmpy", set_name), "fmpy")
    emulated = _ok(runs.get("libcosim", set_name, zero_inputs_first_step=True),
                   "libcosim (fmpy start-up)")
    assert run["meta"]["extra_steps"] == FMPY_EXTRA_STEPS
    _assert_close(run, emulated, SAME_SEMANTICS_TOL, "fmpy vs libcosim with fmpy's start-up")


@pytest.mark.parametrize("set_name", SETS)
def test_fmpy_start_up_difference_is_the_missing_wave_impulse(runs, set_name):
    """Bound of fmpy - master: the roll response to the wave torque missing for one step.

    The only connector that is non-zero after the initial exchange and drives the plant is the
    wave torque τ_w(0) (ship.roll_acc → sensor only matters once the controller runs). fmpy
    therefore misses an impulse τ_w(0)·h on the ship; the roll response of
    I·φ'' + B·φ' + C·φ to an impulse J is at most J / sqrt(I·C) (its energy J²/2I can at most
    all become C·φ²/2). Checked until the controller starts (it changes the dynamics of the
    difference). docs/interop.md §2 quotes τ_w(0), the bound and the measured difference: they
    are checked here against these runs, so the page cannot go stale.
    """
    master = _ok(runs.get("master", set_name), "master")
    run = _ok(runs.get("fmpy", set_name), "fmpy")
    ship = load_system(runs.ssp).parameter_values(set_name)["ship"]
    controller = _controller(runs, set_name)
    impulse = abs(master["wave.tau_wave"][0]) * STEP_SIZE
    bound = impulse / np.sqrt(ship["inertia"] * ship["stiffness"])
    assert impulse > 0, "no wave torque at t = 0: this test would be vacuous"
    enable = round(controller["enable_time"] / STEP_SIZE)
    worst = float(np.nanmax(np.abs(run["ship.roll"][1:enable] - master["ship.roll"][1:enable])))
    # 2 %: the ship's linear damping and the ZOH step make the response slightly smaller than
    # the undamped impulse bound, never larger; the margin covers rounding only.
    assert worst <= 1.02 * bound, f"fmpy - master = {worst:.3e} rad > bound {bound:.3e} rad"
    assert worst >= 0.5 * bound, f"fmpy - master = {worst:.3e} rad: start-up effect missing?"
    page = (ROOT / "docs" / "interop.md").read_text()
    quoted = {"wave torque": f"`wave.tau_wave` ({abs(master['wave.tau_wave'][0]):.3g} N·m",
              "bound": f"= {_short(bound)} rad; measured {_short(worst)} rad until",
              "table": f"| fmpy `simulate_ssp` | {_short(worst)} (up to"}
    stale = {k: v for k, v in quoted.items() if v not in page}
    assert not stale, f"docs/interop.md §2 no longer states what the runs give: {stale}"


def _short(value: float) -> str:
    """``2.1e-4``: two significant digits, as docs/interop.md writes them."""
    mantissa, exponent = f"{value:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


ROOT = Path(__file__).resolve().parents[2]


#: Extra steps fmpy takes for STOP_TIME at STEP_SIZE (float accumulation of its clock).
FMPY_EXTRA_STEPS = 1


#: Why CoFmuPy is not installed by make (the test below runs it where it is installed).
COFMUPY_NOT_INSTALLED = (
    "CoFmuPy is not installed here: cofmupy 1.0.0 pins fmpy==0.3.20 and pythonfmu==0.6.3 "
    "(the project pins 0.3.32 and 0.7.0) and brings ~90 packages (streamlit, scikit-learn, "
    "kafka), so it cannot join the project's venv or its interop extra; set "
    "GYROSTAB_COFMUPY_PYTHON to the python of a venv with cofmupy==1.0.0 and control "
    "(docs/interop.md)")


def test_cofmupy_applies_only_sets_of_real_values(ssp_path):
    """CoFmuPy 1.0.0 writes every value with fmi2SetReal: the default set (LQR) differs from
    the FMUs' start values only in Real parameters, the PV-PI set needs the String
    controller.mode and is refused naming it."""
    from engines import cofmupy_real_values

    real = cofmupy_real_values(str(ssp_path), "default")
    assert real["ship"]["inertia"] == 1.82  # the identified rig of Table 5.2
    with pytest.raises(ValueError, match=r"Real values only.*controller\.mode = 'pvpi'"):
        cofmupy_real_values(str(ssp_path), "pvpi_1000")


@pytest.mark.slow  # 60 s of six FMUs in CoFmuPy's Python master: ~3 ms per step, ~3 min
def test_cofmupy_matches_master_with_the_wave_link_delayed(runs):
    """CoFmuPy = our Jacobi master once its Gauss-Seidel wave -> ship link is fed one step
    late and the connected inputs start from our initial exchange (engines.py cofmupy)."""
    from engines import cofmupy_python

    if cofmupy_python() is None:
        pytest.skip(COFMUPY_NOT_INSTALLED)
    master = _ok(runs.get("master", "default"), "master")
    run = runs.get("cofmupy", "default")
    assert run["returncode"] == 0 and run["meta"]["returncode"] == 0, run.get("meta", run)
    assert run["meta"]["delay_from"] == ["wave"]
    _assert_close(run, master, SAME_SEMANTICS_TOL, "CoFmuPy")
