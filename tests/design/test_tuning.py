"""Tuning: the frequency-domain screen, the search, the constraints and the verification.

Cost (2 cores): ~35 s, most of it the two time-domain runs (the screen is milliseconds).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize

from gyrostab import controller, parameters, reference
from gyrostab.design import metrics, spectral, tuning


@pytest.fixture(scope="module")
def thesis() -> parameters.SystemParams:
    return parameters.system("lqr_1000")


def _white(n: int = 6000) -> spectral.SpectrumGrid:
    """A flat moment spectrum 1 (N·m)²·s/rad on 0.001-2000 rad/s: white noise for the rig
    (closed-loop poles below 100 rad/s), missing 0.2 % of the variance beyond the band."""
    omega = np.geomspace(1e-3, 2000.0, n)
    return spectral.SpectrumGrid(omega=omega, dw=np.gradient(omega), s_tau=np.ones(n))


def test_lqr_gain_is_the_optimum_of_its_own_quadratic_cost(thesis):
    """Known optimum: with an ideal actuator and no delay, the K minimising the stationary
    cost J = E[xᵀQx + R u²] under white wave torque is the LQR gain of (Q, R), and its cost
    is analytic, J* = π·P22/I44² (one-sided unit spectrum: ∫₀^∞|H|²dω = π‖H‖₂², and
    ‖·‖₂² of the LQR loop = Bwᵀ P Bw). The screen's variances give J; Nelder-Mead from the
    thesis's gain must land on the LQR design's gain. Tolerances: J* within 0.5 % (band
    truncation 0.2 %, the 0.1 ms drive lag); K within 1.5 % (J is flat at its minimum:
    1.5 % in K changes J by ~1e-5 relative, the size of the quadrature error)."""
    from gyrostab import design

    q, r = (5.0, 0.05, 0.0017), 0.001
    p = thesis.replace("motor", model="first_order", time_constant=1e-4, dc_gain=1.0)
    plant = spectral.plant_model(p)
    sea = _white()
    rows = [spectral.OUTPUTS.index(n) for n in ("roll", "roll_rate", "precession",
                                                  "precession_rate")]

    def cost(k: np.ndarray) -> float:
        c = p.controller.replace(k_roll=k[0], k_roll_rate=k[1], k_precession=k[2])
        loop = spectral.closed_loop(plant, c, delay=0.0)
        if not loop.stable:
            return 1e9
        h = np.abs(spectral.frequency_response(loop, sea.omega)) ** 2
        var = (h * (sea.s_tau * sea.dw)[:, None]).sum(axis=0)
        return float(np.dot([*q, r], var[rows]))

    c = p.controller
    res = scipy.optimize.minimize(cost, [c.k_roll, c.k_roll_rate, c.k_precession],
                                  method="Nelder-Mead",
                                  options={"xatol": 1e-4, "fatol": 1e-14, "maxiter": 3000})
    k_lqr = controller.lqr_design(q, r, controller.design_plant(c)).gain
    design = design.lqr_design(q, r, design.plant_from_params(p))
    assert cost(k_lqr) == pytest.approx(math.pi * design.riccati[1, 1] / c.design_inertia**2,
                                        rel=0.005)
    np.testing.assert_allclose(res.x, k_lqr, rtol=0.015)
    assert k_lqr[2] == pytest.approx(math.sqrt(q[2] / r), rel=1e-9)  # K3 = √(Q33/R) exactly


def test_frequency_domain_objective_matches_a_long_time_domain_run(thesis):
    """Screen vs the reference fast path on a 300 s run (280 s window, gyro at speed, LQR on
    from 0 s, 4 ms sampling to cut the cost by 4; the screen models that as a 4 ms delay).
    Tolerance 5 % on the power ratio and the roll RMS: one realisation of the sea puts a
    Rayleigh-distributed amplitude on each of the ~250 FFT lines of the 0.1-1 Hz band
    (relative scatter 0.52/√250 ≈ 3 % on each area; the ratio shares the realisation)."""
    p = thesis.with_overrides({"gyro.spin_acceleration": 0.0, "controller.enable_time": 0.0,
                               "controller.ramp_time": 0.0, "controller.sample_period": 0.004,
                               "sensor.sample_period": 0.004})
    off = p.replace("controller", mode="off")
    res = reference.simulate_batch([p, off], 300.0, engine="vectorised",
                                   signals=["ship.roll"])
    window = (20.0, 300.0)
    roll = res["ship.roll"]
    measured = metrics.fft_area_ratio(res.time, roll[0], roll[1], window,
                                      f_max=tuning.BAND_HZ)
    screen = tuning.Screen(p, [tuning.sea_state(p.wave, name="thesis")],
                           tuning.limits_from_params(p))
    ev = screen.evaluate(p.controller)
    assert ev.ratio[0] == pytest.approx(measured, rel=0.05)
    assert ev.roll_rms[0] == pytest.approx(metrics.rms(res.time, roll[0], window), rel=0.05)
    # the undamped roll is narrow-band (ζ = 0.075: B ≈ 0.19 Hz), so a 280 s record
    # estimates its variance to 1/√(T B) ≈ 14 % (7 % in r.m.s.): 3 σ = 20 %
    assert screen.undamped[0].rms["roll"] == pytest.approx(
        metrics.rms(res.time, roll[1], window), rel=0.2)


def test_tuned_lqr_beats_the_thesis_gains_on_the_thesis_sea(thesis):
    """Screen on the thesis's sea, then the time domain (180 s, window 70-180 s, the real
    metric and limits): the tuned gains must be feasible and at least as good as the
    thesis's K = [-64.38, -8.89, 0.4082] (power ratio 0.126 there)."""
    sea = tuning.sea_state(thesis.wave, name="thesis")
    limits = tuning.limits_from_params(thesis)
    result = tuning.tune(thesis, [sea], limits, maxiter=25, popsize=8, margins=(1.0,))
    assert result.best.feasible
    assert result.best.mean < result.thesis.mean
    runs = [thesis.replace("controller", mode="off"), thesis,
            thesis.replace(controller=result.best.controller)]
    res = reference.simulate_batch(runs, 180.0, engine="vectorised",
                                   signals=["ship.roll", "motor.precession",
                                            "motor.precession_rate", "motor.current"])
    verified = []
    for i in (1, 2):
        signals = {"precession": res["motor.precession"][i],
                   "precession_rate": res["motor.precession_rate"][i],
                   "current": res["motor.current"][i]}
        verified.append(tuning.time_domain_figures(res.time, res["ship.roll"][i],
                                                   res["ship.roll"][0], signals,
                                                   (70.0, 180.0), limits))
    thesis_fig, tuned_fig = verified
    assert thesis_fig["feasible"] and tuned_fig["feasible"]
    assert tuned_fig["ratio"] <= thesis_fig["ratio"]
    assert tuning.select_verified([verified], limits) == 1


def test_pvpi_family_improves_on_the_thesis_gains_in_the_screen():
    p = parameters.system("pvpi_1000")
    sea = tuning.sea_state(p.wave, name="thesis")
    result = tuning.tune(p, [sea], tuning.limits_from_params(p), family_name="pvpi",
                         maxiter=8, popsize=6)
    assert result.best.feasible and result.best.mean < result.thesis.mean
    # the thesis's PV-PI has 22.9 deg of phase margin on the worst ship of +-20 % (29.6 on
    # the nominal one): the result must have the default 45 deg and 6 dB everywhere
    assert result.thesis.worst_margins["phase_margin_deg"] < 45.0
    assert result.best.worst_margins["phase_margin_deg"] >= 45.0
    assert result.best.worst_margins["gain_margin_db"] >= 6.0


def test_infeasible_limits_name_the_binding_constraint(thesis):
    """Holding the gimbal against L·φ' needs ~0.7 A r.m.s. even with zero gain: a 0.05 A
    limit is infeasible, and the error says it is the current."""
    sea = tuning.sea_state(thesis.wave, name="thesis")
    limits = tuning.limits_from_params(thesis, current=0.05)
    with pytest.raises(tuning.InfeasibleError, match="current") as info:
        tuning.tune(thesis, [sea], limits, maxiter=3, popsize=5)
    assert info.value.constraint == "current"


def test_a_target_out_of_reach_is_reported_as_the_binding_constraint(thesis):
    sea = tuning.sea_state(thesis.wave, name="thesis")
    limits = tuning.limits_from_params(thesis, precession=math.radians(5.0))
    with pytest.raises(tuning.InfeasibleError, match="target|precession"):
        tuning.tune(thesis, [sea], limits, target=0.01, maxiter=3, popsize=5)


def _fig(ratio: float, **violation: float) -> dict:
    v = {c: violation.get(c, -0.5) for c in tuning.CONSTRAINTS}
    return {"ratio": ratio, "violation": v, "feasible": all(x < 0 for x in v.values())}


def test_a_candidate_that_violates_a_limit_is_never_selected():
    limits = tuning.Limits(1.0, 5.0, 5.0)
    verified = [[_fig(0.12), _fig(0.01, current=0.01), _fig(0.05), _fig(0.03)],
                [_fig(0.12), _fig(0.01), _fig(0.06), _fig(0.02, precession=0.2)]]
    assert tuning.select_verified(verified, limits) == 2
    with pytest.raises(tuning.InfeasibleError, match="precession"):
        tuning.select_verified([[_fig(0.1), _fig(0.01, precession=0.3)]], limits)


def test_sea_states_of_table_2_1_and_froude_scaling(thesis):
    s3 = tuning.sea_state(thesis.wave, code=3, spectrum="ittc")
    assert (s3.wave.hs, s3.wave.t1) == (1.40, 6.5)
    scaled = tuning.sea_state(thesis.wave, code=3, spectrum="pm", length_scale=0.01)
    assert scaled.wave.hs == pytest.approx(0.014)
    assert scaled.wave.tp == pytest.approx(0.65)
    with pytest.raises(Exception, match="Table 2.1"):
        tuning.sea_state(thesis.wave, code=9)


def test_pareto_front_keeps_only_non_dominated_points():
    pts = np.array([[1.0, 5.0], [2.0, 3.0], [3.0, 4.0], [4.0, 1.0], [2.5, 3.0]])
    assert sorted(tuning.pareto_front(pts).tolist()) == [0, 1, 3]


def test_recalibrated_candidates_respect_the_measured_peak_factors(thesis):
    """If the time domain shows peaks 1.2 × the screen's on every verified controller, the
    second-round candidates must stay within m / 1.2 of every limit by the screen's own
    figures (and none of them was verified already)."""
    sea = tuning.sea_state(thesis.wave, name="thesis")
    limits = tuning.limits_from_params(thesis)
    result = tuning.tune(thesis, [sea], limits, maxiter=6, popsize=6)
    screened = [result.thesis, *result.candidates]
    verified = [[{f"max_{c}": 1.2 * ev.usage[0][c] for c in tuning.CONSTRAINTS}
                 for ev in screened]]
    extra = tuning.recalibrate(result, screened, verified, limits, margins=(1.0, 0.9))
    assert extra
    for ev, m in zip(extra, (1.0, 0.9), strict=False):
        assert all(1.2 * ev.usage[0][c] <= m * getattr(limits, c) * (1 + 1e-12)
                   for c in tuning.CONSTRAINTS)
        assert all(ev is not s for s in screened)
