"""The co-simulation of GyroStabilizer.ssp against the monolithic reference.

One 20 s run, made by the master (``cosim.simulate``) on the six built FMUs and by
:func:`gyrostab.reference.simulate`: default sea (ITTC spectrum, wave seed 2024), flywheel at
speed from t = 0 (``gyro.spin_acceleration = 0``), LQR switched on at 2 s and ramped in over
3 s, sensor noise ON with the same seed in both (the Sensor FMU and the reference draw from
one ``default_rng(seed)`` each, three normals per sample, so the noise sequences are equal).

What is checked
---------------
1. Jacobi at h = 1 ms reproduces the reference: roll RMS within 0.5 %, precession RMS within
   0.15 %, maximum differences a few percent of the signal; the fast reference itself agrees
   with the solve_ivp oracle on the first 2.5 s far below the co-simulation error.
0. The run is what it claims: the sensor noise sequences of the two runs are identical
   (to one gyro LSB) and the controller acts.
2. The Jacobi error is first order in h: halving h (1 ms -> 0.5 ms) halves it, in RMS and
   pointwise (Richardson residual), and against the ideal loop it does not (see below).
3. Gauss-Seidel at h = 1 ms is at least as accurate as Jacobi.

Like with like (item 2)
-----------------------
A Jacobi master hands every slave the outputs of the previous step. The Sensor FMU samples
``ship.roll`` at ``t_k = k T`` exactly, but the Controller FMU at ``t_k`` sees the sensor value
held from ``t_{k-1}``: one whole sample period T = 1 ms of delay in the sensor -> controller
link. At h = 0.5 ms the sensor and controller still update only at ``k T`` (every 2nd base
step, fmus/gyrostab_slave.py), and the controller still sees the sample of ``t_{k-1}``: that
delay is T, not h, and does not shrink with h. The reference's default
``discrete_chain="same_instant"`` (ideal sampled loop, no delay) therefore contains an error
component that does not scale with h (measured ratio 1.55 instead of 2). The convergence test
compares with ``discrete_chain="delayed"`` (the controller uses the sensor sample of the
previous instant, as a Jacobi step does), which leaves only the coupling delays of h on the
continuous links (ship <-> gyro <-> motor) and controller -> motor: measured ratio 2.01.

Timing convention: recorded continuous outputs (``ship.roll``, ``motor.precession``) are at
the same instants in both records (the reference's note on discrete outputs, which a
co-simulation reports one sample later, does not concern them). The 0.5 ms run is compared
on the 1 ms grid (every 2nd sample).

Measured figures (errors, convergence ratios, cost): docs/verification.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim import simulate
from gyrostab import parameters, reference

pytestmark = pytest.mark.fmu

STOP_TIME = 20.0  # [s]
SAMPLE_PERIOD = 1e-3  # [s] sensor and controller sample period (SSP default)
ORACLE_WINDOW = 2.5  # [s] the oracle costs ~2.4 ms of wall time per 1 ms interval
SIGNALS = ("ship.roll", "motor.precession")
#: Also recorded, for the noise-sequence check.
NOISE_SIGNALS = ("ship.roll_rate", "sensor.roll_rate_meas")

#: Overrides applied identically to the FMUs ("instance.variable") and to the reference
#: ("block.name"); the names coincide for these parameters.
OVERRIDES: dict[str, float | int | bool] = {
    "controller.enable_time": 2.0,
    "controller.ramp_time": 3.0,
    "gyro.spin_acceleration": 0.0,  # flywheel at target speed from t = 0 (gyro.initial_state)
    "sensor.noise": True,
    "sensor.seed": 7,
    "wave.seed": 2024,
}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="module")
def system_params():
    return parameters.system("default").with_overrides(OVERRIDES)


@pytest.fixture(scope="module")
def cosim_runs(built_dir):
    """(algorithm, step size [s]) -> {signal: values on the 1 ms grid}."""
    out = {}
    for algorithm, step in (("jacobi", 1e-3), ("jacobi", 5e-4), ("gauss-seidel", 1e-3)):
        result = simulate(built_dir / "GyroStabilizer.ssp", parameter_set="default",
                          params=OVERRIDES, stop_time=STOP_TIME, step_size=step,
                          algorithm=algorithm, record=SIGNALS + NOISE_SIGNALS)
        assert result.completed, (algorithm, step, result.meta.get("error"))
        every = round(SAMPLE_PERIOD / step)
        np.testing.assert_allclose(result.time[::every],
                                   np.arange(round(STOP_TIME / SAMPLE_PERIOD) + 1)
                                   * SAMPLE_PERIOD, rtol=0, atol=1e-9)
        out[(algorithm, step)] = {name: result[name][::every]
                                  for name in SIGNALS + NOISE_SIGNALS}
    return out


@pytest.fixture(scope="module")
def references(system_params):
    """discrete_chain -> fast reference Result (recorded every 1 ms)."""
    return {chain: reference.simulate(system_params, STOP_TIME, engine="fast",
                                      discrete_chain=chain)
            for chain in ("same_instant", "delayed")}


def _error_rms(run: dict[str, np.ndarray], ref: reference.Result, name: str) -> float:
    return _rms(run[name] - ref[name])


# ---------------------------------------------------------------- 1. agreement at h = 1 ms
def test_the_run_is_what_it_claims(system_params, references):
    assert system_params.sensor.noise and system_params.sensor.seed == 7
    assert system_params.controller.mode == "lqr"
    ref = references["same_instant"]
    # the controller acts: after it is fully on (t >= 5 s) the precession swings by
    # tenths of a radian (measured RMS 0.27 rad); a controller left off would give 0
    on = ref.time >= 5.0
    assert _rms(ref["motor.precession"][on]) > 0.05


def test_noise_sequences_are_identical(system_params, cosim_runs, references):
    # gyro reading = quantise(roll_rate + noise) (lever_arm 0, bias 0). The co-simulation
    # reports the sample taken at t_k at t_{k+1} (reference.py, "Recorded signals"), the
    # reference at t_k. The noise + quantisation part of each reading is reading - true rate.
    run, ref = cosim_runs[("jacobi", 1e-3)], references["same_instant"]
    noise_cosim = run["sensor.roll_rate_meas"][1:] - run["ship.roll_rate"][:-1]
    noise_ref = ref["sensor.roll_rate_meas"][:-1] - ref["ship.roll_rate"][:-1]
    lsb = system_params.sensor.gyro_quantization
    # Same draws: the two parts differ by the two rounding errors only, each at most half an
    # LSB, so by at most one LSB (1.33e-4 rad/s; measured max 1.324e-4, RMS 5.4e-5) — a hard
    # bound, the 1e-9 only absorbs float rounding. Different draws differ by ~sigma * sqrt(2)
    # (sigma = 5.8e-4 rad/s; measured max 3.6e-3 with seed 8), i.e. up to 27 LSB.
    assert np.max(np.abs(noise_cosim - noise_ref)) <= lsb * (1 + 1e-9)
    # and the noise is really on: its RMS is the datasheet sigma = 5.8e-4 rad/s (measured
    # 5.76e-4 over 20000 samples; 2 LSB rules out quantisation alone)
    assert _rms(noise_ref) > 2 * lsb


def test_jacobi_1ms_matches_the_reference(cosim_runs, references):
    run, ref = cosim_runs[("jacobi", 1e-3)], references["same_instant"]
    assert len(run["ship.roll"]) == len(ref.time)
    roll_rms, roll_ref = _rms(run["ship.roll"]), _rms(ref["ship.roll"])
    prec_rms, prec_ref = _rms(run["motor.precession"]), _rms(ref["motor.precession"])
    # Thesis-level criterion (the co-simulation must not change the roll reduction figure):
    # 0.5 %. Measured +0.22 %: the first-order coupling delays (h on each continuous link,
    # plus T on sensor -> controller) slightly lag the stabilising gyro torque.
    assert abs(roll_rms / roll_ref - 1) < 5e-3
    # Measured -0.03 %: precession is the integral of the commanded rate, so the delays
    # shift its phase but barely its amplitude. 0.15 % (5x the measurement) would still catch
    # a gain error in the controller -> motor -> gyro chain, which moves it by percents.
    assert abs(prec_rms / prec_ref - 1) < 1.5e-3
    # Pointwise: measured max |d roll| = 1.2e-3 rad (1.1 % of max |roll| 0.105 rad) and
    # max |d precession| = 5.4e-3 rad (~1 % of its peak); a delay of h shifts a signal by
    # about h * (max rate) ~ 0.5 % of its peak per link, and three links add up. 3 % of the
    # peak leaves margin for that accumulation; a wrong sign or wiring is O(100 %).
    for name in SIGNALS:
        peak = float(np.max(np.abs(ref[name])))
        assert np.max(np.abs(run[name] - ref[name])) < 0.03 * peak, name


def test_fast_reference_agrees_with_the_oracle(system_params, cosim_runs, references):
    oracle = reference.simulate(system_params, ORACLE_WINDOW, engine="oracle")
    n = len(oracle.time)
    fast = references["same_instant"]
    np.testing.assert_allclose(fast.time[:n], oracle.time, rtol=0, atol=1e-12)
    run = cosim_runs[("jacobi", 1e-3)]
    for name in SIGNALS:
        peak = float(np.max(np.abs(oracle[name])))
        fast_err = float(np.max(np.abs(fast[name][:n] - oracle[name])))
        cosim_err = float(np.max(np.abs(run[name][:n] - oracle[name])))
        # reference.py documents fast vs oracle ~2.5e-6 of the peak (measured here 2.4e-6
        # roll, 4.0e-6 precession); 2e-5 is 5x that and still 100x below the co-simulation
        # error, so using "fast" as the reference costs nothing in the comparisons above.
        assert fast_err < 2e-5 * peak, name
        assert fast_err < 0.01 * cosim_err, name


# ---------------------------------------------------------------- 2. first order in h
def test_jacobi_error_is_first_order_in_the_step(cosim_runs, references):
    ref = references["delayed"]
    for name in SIGNALS:
        e_1ms = _error_rms(cosim_runs[("jacobi", 1e-3)], ref, name)
        e_halfms = _error_rms(cosim_runs[("jacobi", 5e-4)], ref, name)
        ratio = e_1ms / e_halfms
        # Zero-order-hold coupling is first order: e = C1 h + C2 h^2 gives a ratio of
        # 2 (1 + C2 h / (2 C1)); measured 2.01 (roll) and 1.98 (precession). A part c of
        # e(1 ms) that does not scale with h gives 1 / (0.5 + 0.5 c): the bound 1.8 fails
        # once c > 11 % (the "same_instant" comparison has c ~ 30 %, ratio 1.55); 2.2 fails
        # for a second-order term of 20 %, i.e. well before the scheme looks like order 2.
        assert 1.8 < ratio < 2.2, (name, e_1ms, e_halfms, ratio)


def test_jacobi_error_halves_pointwise(cosim_runs, references):
    # Stronger than the RMS ratio: if the error is e(t; h) = C1(t) h + C2(t) h^2, then
    # e(1 ms) - 2 e(0.5 ms) = -C2 h^2 / 2 is second order. Measured RMS of that residual
    # relative to RMS e(1 ms): 1.6 % (roll), 8.1 % (precession). Not the encoder (2e6 counts
    # give the same 8.2 %); with sensor noise off it is 3.9 %, so about half is the gyro LSB
    # rounding slightly different rates + noise differently in the two runs, which is not
    # smooth in h. Bounds are 3x the measurements;
    # a part of the error that does not scale with h stays in full in the residual, so the
    # bounds also cap such a part at 5 % / 25 % of e(1 ms).
    ref = references["delayed"]
    for name, bound in (("ship.roll", 0.05), ("motor.precession", 0.25)):
        e_1ms = cosim_runs[("jacobi", 1e-3)][name] - ref[name]
        e_halfms = cosim_runs[("jacobi", 5e-4)][name] - ref[name]
        assert _rms(e_1ms - 2 * e_halfms) < bound * _rms(e_1ms), name


def test_ideal_loop_error_has_a_part_that_does_not_scale(cosim_runs, references):
    # The explanation above checked: against the ideal (same-instant) loop the sensor ->
    # controller delay of one sample period T stays when h halves, so the ratio falls
    # clearly below 2 (measured 1.55 roll, 1.53 precession).
    ref = references["same_instant"]
    for name in SIGNALS:
        ratio = (_error_rms(cosim_runs[("jacobi", 1e-3)], ref, name)
                 / _error_rms(cosim_runs[("jacobi", 5e-4)], ref, name))
        assert 1.2 < ratio < 1.8, (name, ratio)


# ---------------------------------------------------------------- 3. Gauss-Seidel vs Jacobi
def test_gauss_seidel_is_at_least_as_accurate_as_jacobi(cosim_runs, references):
    # Gauss-Seidel (order wave, motor, sensor, controller, gyro, ship) passes outputs on
    # within the step, so sensor -> controller and motor -> gyro -> ship carry no delay;
    # compared with the ideal loop, measured roll 1.01e-4 vs 2.71e-4 rad and precession
    # 2.4e-4 vs 1.67e-3 rad. No margin factor: the claim is an inequality.
    ref = references["same_instant"]
    for name in SIGNALS:
        e_gs = _error_rms(cosim_runs[("gauss-seidel", 1e-3)], ref, name)
        e_jacobi = _error_rms(cosim_runs[("jacobi", 1e-3)], ref, name)
        assert e_gs <= e_jacobi, (name, e_gs, e_jacobi)
