"""Frequency-domain figures of the closed loop in a wave spectrum (the tuner's fast screen).

The closed loop is assembled from the blocks' own functions, linearised about the upright,
gimbal-centred, flywheel-at-speed operating point (nothing here restates a block's
equations):

* ship: Jacobian of :func:`gyrostab.ship.derivatives` (exact for the linear model);
* gyro: Jacobian of :func:`gyrostab.gyro.outputs` at the target spin speed (``tau_roll``,
  ``tau_precession``; end stops inactive);
* motor: Jacobians of :func:`gyrostab.motor.derivatives` / :func:`gyrostab.motor.outputs`
  (the unsaturated speed loop, or the first-order actuator);
* sensor: exact tracking (the complementary filter follows roll exactly with the IMU on the
  roll axis) plus its measurement noise as two further inputs (:func:`noise_rms`): the
  block draws independent samples of σ = density·√bandwidth at every sample
  (:func:`gyrostab.sensor.noise_sigmas`), i.e. white noise of one-sided density 2σ²T up to
  the Nyquist frequency; quantisation is left out;
* controller: the Jacobian of one :func:`gyrostab.controller.update` after the starter ramp,
  turned into a continuous realisation (integrators ``(x⁺ − x)/T``), reduced to its
  observable part (the two PV-PI integrators feed one command: one combination is invisible).

The sample-and-hold and transport delay of the sampled loop is a first-order Padé delay of one
controller period on the command (it matters only for high-gain candidates: 0.3° of phase at
the rig's 0.82 Hz roll resonance). Figures, for a wave moment spectrum ``T_M² S_τ(ω)`` on the wave's
synthesis band (capped at ``f_max``)::

    variance of signal y      σ_y² = ∫ |H_y(ω)|² T_M² S_τ(ω) dω
    FFT-area estimate          a_y  = ∫ |H_y(ω)| T_M √S_τ(ω) dω

``a_y`` is proportional to the expected area under the FFT amplitude spectrum of a long
record of y (each FFT line of the synthesised sea holds a Rayleigh-distributed sum of
components of r.m.s. ∝ |H|√(S Δω)); the proportionality factor is the same for the damped
and the undamped roll, so ``a_roll(damped) / a_roll(undamped)`` estimates
:func:`gyrostab.design.metrics.fft_area_ratio`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import controller as controller_block
from .. import gyro as gyro_block
from .. import motor as motor_block
from .. import ship as ship_block
from .. import wave as wave_block
from ..errors import ModelError

__all__ = [
    "OUTPUTS",
    "PlantModel",
    "plant_model",
    "controller_realisation",
    "ClosedLoop",
    "closed_loop",
    "dynamic_poles",
    "SpectrumGrid",
    "spectrum_grid",
    "Figures",
    "figures",
    "frequency_response",
    "noise_rms",
]

#: Outputs of the closed loop, in row order of :attr:`ClosedLoop.c`.
OUTPUTS = ("roll", "roll_rate", "precession", "precession_rate", "current", "rate_cmd")
_N_FREQ = 400


def _jacobian(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, step: float = 1e-6
              ) -> np.ndarray:
    """Central-difference Jacobian of ``fun`` at ``x0`` (exact for affine functions)."""
    x0 = np.asarray(x0, dtype=float)
    f0 = np.asarray(fun(x0), dtype=float)
    jac = np.empty((f0.size, x0.size))
    for k in range(x0.size):
        dx = np.zeros_like(x0)
        dx[k] = step
        jac[:, k] = (np.asarray(fun(x0 + dx)) - np.asarray(fun(x0 - dx))) / (2.0 * step)
    return jac


@dataclasses.dataclass(frozen=True)
class PlantModel:
    """Linearised ship + gyro + motor, open at the rate command.

    States ``[roll, roll_rate, motor states (4)]``; inputs ``[rate_cmd, tau_wave]``.
    ``measure`` maps the state to the controller's inputs ``[roll, roll_rate, precession]``
    and ``out`` to :data:`OUTPUTS`; ``out_u`` is the rate command's feed-through into them.
    """

    a: np.ndarray
    b: np.ndarray
    measure: np.ndarray
    out: np.ndarray
    out_u: np.ndarray


def plant_model(params: Any) -> PlantModel:
    """:class:`PlantModel` of a :class:`~gyrostab.parameters.SystemParams` (see module doc)."""
    ship_p, gyro_p, motor_p = params.ship, params.gyro, params.motor
    spin = np.array([float(gyro_p.target_spin_speed)])
    xm0 = np.zeros(4)  # the upright, centred, resting operating point
    # ship: d[roll, roll_rate]/dt over [x_s, tau_wave, tau_gyro]
    js = _jacobian(lambda v: ship_block.derivatives(0.0, v[:2], v[2:], ship_p), np.zeros(4))
    # gyro: [tau_roll, tau_precession] over [roll_rate, precession, precession_rate] (its
    # input roll_acc enters the spin torque only; the rigid-body terms vanish to first order
    # at alpha = 0, as does the added roll inertia the ship's derivatives take as 0 here)
    jg = _jacobian(lambda v: gyro_block.outputs(0.0, spin, np.append(v, 0.0), gyro_p)[:2],
                   np.zeros(3))
    # motor: derivatives and outputs over [x_m (4), rate_cmd, load_torque]
    jm = _jacobian(lambda v: motor_block.derivatives(0.0, v[:4], v[4:], motor_p),
                   np.concatenate([xm0, np.zeros(2)]))
    jo = _jacobian(lambda v: motor_block.outputs(0.0, v[:4], v[4:], motor_p),
                   np.concatenate([xm0, np.zeros(2)]))
    # motor outputs [precession, precession_rate, current] depend on the motor state and,
    # in the first-order model, the current also on the rate command and the load torque
    n = 6
    # signals as rows over the state X = [roll, roll_rate, x_m] and input [rate_cmd, tau_wave]
    roll = np.zeros(n)
    roll[0] = 1.0
    roll_rate = np.zeros(n)
    roll_rate[1] = 1.0
    alpha_x = np.concatenate([[0.0, 0.0], jo[0, :4]])
    rate_x = np.concatenate([[0.0, 0.0], jo[1, :4]])
    # gyro torques (no feed-through from rate_cmd: alpha, alpha' are motor states)
    tau_x = jg[:, [0]] * roll_rate + jg[:, [1]] * alpha_x + jg[:, [2]] * rate_x
    a = np.zeros((n, n))
    b = np.zeros((n, 2))
    a[:2, :2] = js[:, :2]
    a[:2, :] += np.outer(js[:, 3], tau_x[0])
    b[:2, 1] = js[:, 2]
    a[2:, 2:] = jm[:, :4]
    a[2:, :] += np.outer(jm[:, 5], tau_x[1])
    b[2:, 0] = jm[:, 4]
    measure = np.vstack([roll, roll_rate, alpha_x])
    current_x = np.concatenate([[0.0, 0.0], jo[2, :4]]) + jo[2, 5] * tau_x[1]
    out = np.vstack([roll, roll_rate, alpha_x, rate_x, current_x])
    out_u = np.array([0.0, 0.0, jo[0, 4], jo[1, 4], jo[2, 4]])
    return PlantModel(a=a, b=b, measure=measure, out=out, out_u=out_u)


def controller_realisation(p: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous linear realisation ``(Ac, Bc, Cc, Dc)`` of the controller after its ramp.

    Inputs ``[roll_meas, roll_rate_meas, precession_meas]``, output ``rate_cmd``. Built from
    the Jacobian of one :func:`gyrostab.controller.update` (see the module docstring) and
    reduced to its observable part; a static law (LQR, body state, off) has no states.
    """
    t = float(p.enable_time + p.ramp_time + 1.0)
    dt = float(p.sample_period)
    x0 = controller_block.initial_state(p) * 0.0
    n_x = x0.size

    def fun(v: np.ndarray) -> np.ndarray:
        return controller_block.update(t, v[:n_x], v[n_x:], p)

    jac = _jacobian(fun, np.zeros(n_x + 3), step=1e-7)
    # state 0 is the held command (output, not a dynamic state); the others integrate
    fx, fu = jac[1:, 1:n_x], jac[1:, n_x:]
    ac = (fx - np.eye(n_x - 1)) / dt
    bc = fu / dt
    cc = jac[0, 1:n_x][None, :]
    dc = jac[0, n_x:][None, :]
    keep = np.any(np.abs(ac) > 0, axis=1) | np.any(np.abs(bc) > 0, axis=1)
    ac, bc, cc = ac[np.ix_(keep, keep)], bc[keep], cc[:, keep]
    if ac.size:
        # observable part: orthonormal basis of the row space of the observability matrix
        obs = np.vstack([cc @ np.linalg.matrix_power(ac, k) for k in range(ac.shape[0])])
        _, sv, vt = np.linalg.svd(obs)
        rank = int(np.sum(sv > 1e-9 * max(1.0, sv[0])))
        basis = vt[:rank].T
        ac, bc, cc = basis.T @ ac @ basis, basis.T @ bc, cc @ basis
    return ac, bc, cc, dc


def dynamic_poles(poles: np.ndarray) -> np.ndarray:
    """``poles`` without the structural zeros: exact zeros are constants that the wave cannot
    excite (the motor's alpha + z/N with the controller off), not marginal modes."""
    scale = max(1.0, float(np.max(np.abs(poles))))
    return poles[np.abs(poles) > 1e-10 * scale]


@dataclasses.dataclass(frozen=True)
class ClosedLoop:
    """``x' = a x + bw τ_wave + bn n``, outputs :data:`OUTPUTS` = ``c x + dn n``.

    ``n = [roll_noise, roll_rate_noise]`` are the measurement noises added to the
    controller's inputs; ``poles`` are the eigenvalues of ``a``. The output ``rate_cmd`` is
    the controller's command before the drive's delay (the Controller FMU's output).
    """

    a: np.ndarray
    bw: np.ndarray
    bn: np.ndarray
    c: np.ndarray
    dn: np.ndarray
    poles: np.ndarray

    def _dynamic_poles(self) -> np.ndarray:
        return dynamic_poles(self.poles)

    @property
    def stable(self) -> bool:
        """True if every pole (but structural zeros, see the source) has Re < 0."""
        return bool(np.all(self._dynamic_poles().real < 0.0))

    @property
    def stability_margin(self) -> float:
        """``-max Re(pole)`` [1/s] over the dynamic poles (> 0 when stable)."""
        return float(-np.max(self._dynamic_poles().real))


def closed_loop(plant: PlantModel, controller: Any, delay: float | None = None,
                realisation: tuple[np.ndarray, ...] | None = None) -> ClosedLoop:
    """Close ``plant`` with the controller record ``controller`` (its linear realisation).

    ``delay`` [s] (default one controller sample period: the hold's half period plus the
    sensor-to-motor transport of a sampled co-simulation) is a first-order Padé
    ``(1 − sτ/2)/(1 + sτ/2)`` on the rate command. ``realisation`` is
    :func:`controller_realisation` of ``controller`` when the caller has it already (one
    controller closed around several plants).
    """
    ac, bc, cc, dc = (controller_realisation(controller) if realisation is None
                      else realisation)
    tau = float(controller.sample_period if delay is None else delay)
    n_p, n_c = plant.a.shape[0], ac.shape[0]
    n = n_p + n_c + (1 if tau > 0 else 0)
    # controller output u_c = cc xc + dc (measure x + [n_roll, n_rate, 0])
    uc_x = np.zeros(n)
    uc_x[:n_p] = (dc @ plant.measure).ravel()
    uc_x[n_p:n_p + n_c] = cc.ravel()
    uc_n = dc.ravel()[:2]
    # applied command u = 2 w - u_c (Padé state w' = (2/τ)(u_c - w)), or u = u_c
    if tau > 0:
        u_x = -uc_x.copy()
        u_x[-1] += 2.0
        u_n = -uc_n
    else:
        u_x, u_n = uc_x, uc_n
    bu = plant.b[:, 0]
    a = np.zeros((n, n))
    bn = np.zeros((n, 2))
    a[:n_p, :n_p] = plant.a
    a[:n_p] += np.outer(bu, u_x)
    bn[:n_p] += np.outer(bu, u_n)
    a[n_p:n_p + n_c, :n_p] = bc @ plant.measure
    a[n_p:n_p + n_c, n_p:n_p + n_c] = ac
    bn[n_p:n_p + n_c] = bc[:, :2]
    if tau > 0:
        a[-1] = (2.0 / tau) * uc_x
        a[-1, -1] -= 2.0 / tau
        bn[-1] = (2.0 / tau) * uc_n
    bw = np.zeros(n)
    bw[:n_p] = plant.b[:, 1]
    c = np.zeros((plant.out.shape[0] + 1, n))
    c[:-1, :n_p] = plant.out
    c[:-1] += np.outer(plant.out_u, u_x)
    c[-1] = uc_x  # rate_cmd: the controller's output
    dn = np.zeros((c.shape[0], 2))
    dn[:-1] = np.outer(plant.out_u, u_n)
    dn[-1] = uc_n
    return ClosedLoop(a=a, bw=bw, bn=bn, c=c, dn=dn, poles=np.linalg.eigvals(a))


def _noise_densities(sensor: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(f [Hz], PSDs (2, n_f))``: one-sided densities [unit²/Hz] of the roll and roll-rate
    measurement noise, up to the Nyquist frequency of the sensor's sample period T.

    The block draws independent samples of σ (:func:`gyrostab.sensor.noise_sigmas`) every T:
    white noise of density 2σ²T on [0, 1/(2T)]. Rate: the gyro's σ. Roll: the accelerometer
    angle σ_a/g through the complementary filter's low pass (time constant
    :func:`gyrostab.sensor.filter_time_constant`); the gyro's share of the roll estimate is
    smaller by the filter time constant and left out.
    """
    from .. import sensor as sensor_block
    from ..units import G

    period = float(sensor.sample_period)
    f = np.geomspace(1e-3, 0.5 / period, 400)
    gyro_sigma, accel_sigma = sensor_block.noise_sigmas(sensor)
    tau = sensor_block.filter_time_constant(sensor)
    roll = 2.0 * period * (accel_sigma / G) ** 2 / (1.0 + (2 * math.pi * f * tau) ** 2)
    rate = np.full(f.size, 2.0 * period * gyro_sigma**2)
    return f, np.vstack([roll, rate])


def noise_rms(loop: ClosedLoop, sensor: Any) -> dict[str, float]:
    """r.m.s. of each :data:`OUTPUTS` signal driven by the sensor's measurement noise
    (:func:`_noise_densities`; 0 without noise)."""
    f, psd = _noise_densities(sensor)
    if not np.any(psd):
        return {name: 0.0 for name in OUTPUTS}
    df = np.gradient(f)
    var = np.zeros(loop.c.shape[0])
    for k in range(2):
        h = frequency_response(loop, 2 * math.pi * f, loop.bn[:, k]) + loop.dn[:, k][None, :]
        var += (np.abs(h) ** 2 * (psd[k] * df)[:, None]).sum(axis=0)
    return {name: float(math.sqrt(v)) for name, v in zip(OUTPUTS, var, strict=False)}


@dataclasses.dataclass(frozen=True)
class SpectrumGrid:
    """A sea on a frequency grid: ``omega`` [rad/s], weights ``dw`` [rad/s] (trapezoid) and
    the moment spectrum ``s_tau`` = T_M² S_τ [(N·m)²·s/rad]."""

    omega: np.ndarray
    dw: np.ndarray
    s_tau: np.ndarray


def spectrum_grid(wave: Any, f_max: float | None = None, n: int = _N_FREQ) -> SpectrumGrid:
    """The wave block's moment spectrum on its synthesis band ``[omega_min, omega_max]``,
    cut at ``2π f_max`` (the verdict band) when given."""
    w_hi = float(wave.omega_max) if f_max is None else min(float(wave.omega_max),
                                                             2.0 * math.pi * f_max)
    omega = np.linspace(float(wave.omega_min), w_hi, n)
    dw = np.full(n, omega[1] - omega[0])
    dw[[0, -1]] *= 0.5
    s_tau = float(wave.gain) ** 2 * wave_block.moment_spectrum(omega, wave)
    return SpectrumGrid(omega=omega, dw=dw, s_tau=np.asarray(s_tau, dtype=float))


@dataclasses.dataclass(frozen=True)
class Figures:
    """Spectral figures of every :data:`OUTPUTS` signal: ``rms`` (σ) and ``fft_area`` (a)."""

    rms: dict[str, float]
    fft_area: dict[str, float]
    stable: bool


def frequency_response(loop: ClosedLoop, omega: np.ndarray, b: np.ndarray | None = None
                       ) -> np.ndarray:
    """``H(jω) = C (jωI − A)⁻¹ b`` on every ``omega``, shape (n_freq, n_outputs).

    ``b`` defaults to the wave input ``loop.bw``.

    Modal form ``C V diag(1/(jω − λ)) V⁻¹ bw`` when the eigenvectors are well conditioned,
    else one batched solve per line.
    """
    b = loop.bw if b is None else b
    lam, vec = np.linalg.eig(loop.a)
    if np.linalg.cond(vec) < 1e8:
        left = loop.c @ vec  # (n_out, n)
        right = np.linalg.solve(vec, b.astype(complex))  # (n,)
        return (1.0 / (1j * omega[:, None] - lam[None, :]) * right[None, :]) @ left.T
    eye = np.eye(loop.a.shape[0])
    mats = 1j * omega[:, None, None] * eye[None] - loop.a[None]
    rhs = np.broadcast_to(b, (omega.size, b.size))[..., None]
    return np.linalg.solve(mats, rhs)[..., 0] @ loop.c.T


def figures(loop: ClosedLoop, sea: SpectrumGrid) -> Figures:
    """σ and the FFT-area estimate of each output (module docstring) on ``sea``.

    An unstable loop gives infinite figures (``stable`` False).
    """
    n_out = loop.c.shape[0]
    if not loop.stable:
        inf = {name: math.inf for name in OUTPUTS[:n_out]}
        return Figures(rms=inf, fft_area=dict(inf), stable=False)
    mag = np.abs(frequency_response(loop, sea.omega))  # (n_freq, n_out)
    if not np.all(np.isfinite(mag)):
        raise ModelError("spectral", "closed_loop", "non-finite frequency response")
    var = (mag**2 * (sea.s_tau * sea.dw)[:, None]).sum(axis=0)
    area = (mag * (np.sqrt(sea.s_tau) * sea.dw)[:, None]).sum(axis=0)
    return Figures(rms={k: float(math.sqrt(v)) for k, v in zip(OUTPUTS, var, strict=False)},
                   fft_area={k: float(v) for k, v in zip(OUTPUTS, area, strict=False)},
                   stable=True)
