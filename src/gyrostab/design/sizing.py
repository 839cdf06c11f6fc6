"""Gyro sizing for a boat: momentum, spin speed, precession limit, motor torque and power.

Sizing law (thesis §2.4, eqs 2.39-2.40: body-state control ``α' = K₂ φ'`` adds the roll
damping ``n L K₂``). With an ideal precession drive α = K₂ φ, so a precession angle limit
α_max reached at ``k_p`` standard deviations fixes the gain from the *controlled* roll alone::

    K₂ = α_max / (k_p σ_φ,ctrl),     σ_φ,ctrl = (1 − RR) σ_φ,0

and the momentum follows from the damping the target reduction RR needs. :func:`size_gyro`
solves this on the linear closed loop of :mod:`gyrostab.design.spectral` (real spectrum, motor lag)
with :func:`scipy.optimize.brentq`. :func:`hand_estimate` is the closed form for a sea that
is flat near the roll resonance (σ² ∝ 1/B, so (1 − RR)² = B44 / (B44 + n L K₂))::

    n L = B44 ((1 − RR)⁻² − 1) / K₂

Motor: the drive holds the gimbal against the gyroscopic torque, ``τ_m = I_p α'' − L φ'`` (the
gimbal balance of eq 2.38 with C_g = B_g = 0), peak ``k_p σ_τ``; its mean braking power is the
roll power the gyro removes, ``n L K₂ σ_φ'²``.

Froude scaling from a model (length ratio λ = full/model, same g and water density): length λ,
time √λ, angular rate λ^-1/2, mass λ³, roll inertia λ⁵, torque λ⁴, angular momentum λ^4.5,
power λ^3.5 (:func:`froude_factors`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import scipy.optimize

from .. import ship as ship_block
from ..errors import ParameterError
from . import spectral

__all__ = [
    "froude_factors",
    "ship_from_size",
    "apply_ship_size",
    "GyroSizing",
    "size_gyro",
    "hand_estimate",
    "scale_drive",
]

_NAME = "sizing"
RHO_SEA = 1025.0  # kg/m³


def froude_factors(length_ratio: float) -> dict[str, float]:
    """Froude scale factors full/model for a length ratio λ (module docstring)."""
    lam = float(length_ratio)
    if not (math.isfinite(lam) and lam > 0):
        raise ParameterError(_NAME, "length_ratio", length_ratio, "must be finite and > 0")
    return {"length": lam, "time": lam**0.5, "angular_rate": lam**-0.5, "mass": lam**3,
            "inertia": lam**5, "torque": lam**4, "angular_momentum": lam**4.5,
            "power": lam**3.5}


def ship_from_size(length: float, beam: float, draft: float, displacement: float, gm: float,
                   damping_ratio: float = 0.1) -> dict[str, float]:
    """Roll coefficients from a ship's size (:func:`gyrostab.ship.estimate_from_size`).

    ``length`` [m], ``beam`` [m], ``draft`` [m] only check the block coefficient
    C_B = m / (ρ L B T), which must lie in [0.2, 0.95]; eqs 2.17-2.21 use the displacement
    mass [kg], the beam and GM [m]. Returns the estimate plus ``block_coefficient``.
    """
    for name, value in (("length", length), ("draft", draft)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(_NAME, name, value, "must be finite and > 0")
    coefficients = ship_block.estimate_from_size(float(displacement), float(beam), float(gm),
                                                 damping_ratio=damping_ratio)
    cb = displacement / (RHO_SEA * length * beam * draft)
    if not 0.2 <= cb <= 0.95:
        raise ParameterError(_NAME, "displacement", displacement,
                             f"block coefficient m/(rho L B T) = {cb:.3f} is outside "
                             "[0.2, 0.95]: check length, beam, draft and displacement")
    return {**coefficients, "block_coefficient": cb}


def apply_ship_size(params: Any, *, length: float, beam: float, draft: float,
                    displacement: float, gm: float, damping_ratio: float = 0.1) -> Any:
    """``params`` with the ship of :func:`ship_from_size`, the wave's ship mass and GM, and
    the controller's LQR design plant with it (it follows the ship,
    ``controller.design_plant_from_ship``; the GZ area of the nonlinear model is kept at
    GM θv²/3, the rig set's choice)."""
    c = ship_from_size(length, beam, draft, displacement, gm, damping_ratio)
    theta_v = float(params.ship.vanishing_angle)
    out = params.replace("ship", inertia=c["inertia"], damping=c["damping"],
                         stiffness=c["stiffness"], gm=gm, gz_area=gm * theta_v**2 / 3.0)
    return out.replace("wave", ship_mass=float(displacement), gm=float(gm))


@dataclasses.dataclass(frozen=True)
class GyroSizing:
    """Result of :func:`size_gyro` (SI units).

    ``angular_momentum`` L of one gyro [N·m·s]; ``spin_speed`` [rad/s] and ``spin_inertia``
    [kg·m²] with L = J Ω; ``gain`` K₂ [-]; ``precession_limit`` [rad]; ``roll_rms`` /
    ``undamped_roll_rms`` [rad] and ``reduction`` (1 − ratio of the two) of the linear loop;
    ``precession_rate_peak`` [rad/s], ``torque_peak`` [N·m] and ``power_mean`` /
    ``power_peak`` [W] of the precession drive; ``hand`` the closed-form estimate.
    """

    angular_momentum: float
    spin_speed: float
    spin_inertia: float
    gain: float
    precession_limit: float
    roll_rms: float
    undamped_roll_rms: float
    reduction: float
    precession_rate_peak: float
    torque_peak: float
    power_mean: float
    power_peak: float
    hand: dict[str, float]


def _body_state(params: Any, momentum: float, gain: float) -> Any:
    spin = params.gyro.target_spin_speed
    inertia = momentum / spin
    p = params.replace("gyro", spin_inertia=inertia)
    # the design plant's L follows the gyro (spin_inertia * target_spin_speed = momentum)
    return p.replace("controller", mode="body_state", k_body=gain)


def _loop(params: Any) -> spectral.ClosedLoop:
    return spectral.closed_loop(spectral.plant_model(params), params.controller)


def hand_estimate(damping: float, undamped_roll_rms: float, reduction: float,
                  precession_limit: float, peak_factor: float = 4.0, n_gyros: int = 1
                  ) -> dict[str, float]:
    """Closed-form sizing for a sea flat near resonance (module docstring).

    Returns ``gain`` K₂ and ``angular_momentum`` L of one gyro.
    """
    controlled = (1.0 - reduction) * undamped_roll_rms
    gain = precession_limit / (peak_factor * controlled)
    added = damping * ((1.0 - reduction) ** -2 - 1.0)
    return {"gain": gain, "angular_momentum": added / (n_gyros * gain),
            "added_damping": added}


def size_gyro(params: Any, wave: Any, reduction: float, precession_limit: float, *,
              peak_factor: float = 4.0, spin_speed: float | None = None) -> GyroSizing:
    """Size the gyro of ``params`` for a design sea ``wave`` and a roll reduction target.

    Parameters
    ----------
    params : SystemParams
        The boat (ship), the gyro (its ``n_gyros``; ``target_spin_speed`` unless
        ``spin_speed``), the precession drive (its lag) and the sensor.
    wave : WaveParams
        Design sea.
    reduction : float
        Target RMS roll reduction RR in (0, 1) (0.7 = 70 %).
    precession_limit : float
        Precession amplitude allowed [rad], reached at ``peak_factor`` σ (default 4, the
        peak the time domain shows, :class:`gyrostab.design.tuning.Limits`).
    spin_speed : float, optional
        Flywheel speed [rad/s]; the flywheel inertia follows as L / Ω.

    Raises
    ------
    ParameterError
        A target outside (0, 1), or one the body-state law cannot reach (the message gives
        the largest reduction found).
    """
    if not 0.0 < reduction < 1.0:
        raise ParameterError(_NAME, "reduction", reduction, "must be in (0, 1)")
    if not 0.0 < precession_limit < 0.5 * math.pi:
        raise ParameterError(_NAME, "precession_limit", precession_limit,
                             "must be in (0, pi/2)")
    if spin_speed is not None:
        params = params.replace("gyro", target_spin_speed=float(spin_speed))
    params = params.replace(wave=wave)
    grid = spectral.spectrum_grid(wave)
    off = params.replace("controller", mode="off")
    undamped = spectral.figures(_loop(off), grid).rms["roll"]
    target = (1.0 - reduction) * undamped
    gain = precession_limit / (peak_factor * target)
    n = params.gyro.n_gyros

    def excess(log_momentum: float) -> float:
        loop = _loop(_body_state(params, 10.0**log_momentum, gain))
        figs = spectral.figures(loop, grid)
        return (figs.rms["roll"] - target) / target if figs.stable else 1e3

    hand = hand_estimate(params.ship.damping, undamped, reduction, precession_limit,
                         peak_factor, n)
    # bracket upwards from 1/100 of the hand estimate (large L can destabilise the loop
    # through the drive's lag, so the search does not start from the top)
    lo = math.log10(hand["angular_momentum"]) - 2.0
    if excess(lo) <= 0.0:
        raise ParameterError(_NAME, "reduction", reduction,
                             "reached with 1/100 of the hand estimate of L: check the inputs")
    for _ in range(40):
        hi = lo + math.log10(1.5)
        if excess(hi) <= 0.0:
            break
        lo = hi
    else:
        raise ParameterError(_NAME, "reduction", reduction,
                             "not reachable with body-state control up to 1e5 x the hand "
                             "estimate of L (the drive's lag or the precession limit binds)")
    log_l = scipy.optimize.brentq(excess, lo, hi, xtol=1e-6)
    momentum = 10.0**log_l
    sized = _body_state(params, momentum, gain)
    loop = _loop(sized)
    figs = spectral.figures(loop, grid)
    # gimbal torque τ_m = I_p α'' − L φ' with α' = K₂ φ' (eq 2.38, C_g = B_g = 0)
    i_p = float(params.motor.enclosure_inertia)
    h = spectral.frequency_response(loop, grid.omega)[:, spectral.OUTPUTS.index("roll_rate")]
    tau = (1j * grid.omega * i_p * gain - momentum) * h
    sigma_tau = float(np.sqrt(np.sum(np.abs(tau) ** 2 * grid.s_tau * grid.dw)))
    sigma_rate = figs.rms["roll_rate"]
    spin = float(sized.gyro.target_spin_speed)
    return GyroSizing(
        angular_momentum=momentum, spin_speed=spin, spin_inertia=momentum / spin, gain=gain,
        precession_limit=precession_limit, roll_rms=figs.rms["roll"],
        undamped_roll_rms=undamped, reduction=1.0 - figs.rms["roll"] / undamped,
        precession_rate_peak=peak_factor * figs.rms["precession_rate"],
        torque_peak=peak_factor * sigma_tau,
        power_mean=n * momentum * gain * sigma_rate**2,
        power_peak=peak_factor**2 * sigma_tau * figs.rms["precession_rate"],
        hand=hand)


def scale_drive(motor: Any, torque_ratio: float, rate_ratio: float, voltage_ratio: float,
                time_constant: float) -> Any:
    """A precession drive of the same family with ``torque_ratio`` × the output torque and
    ``rate_ratio`` × the output rate (gear ratio / ``rate_ratio``; motor torque and power ×
    ``torque_ratio · rate_ratio`` = s).

    Winding scaling with voltage × k (``voltage_ratio``) and current × c = s / k: K_t, K_b × k;
    R, L × k / c (same electrical time constant); J_m, J_g × s (same mechanical time
    constant at the motor shaft); speed-PI gains re-tuned to ``time_constant`` [s] with
    :func:`gyrostab.motor.speed_pi_gains` (set ``motor.enclosure_inertia`` to the new
    gimbal's first: it enters the reflected inertia).
    """
    from .. import motor as motor_block

    s = float(torque_ratio) * float(rate_ratio)
    k = float(voltage_ratio)
    c = s / k
    for name, value in (("torque_ratio", torque_ratio), ("rate_ratio", rate_ratio),
                        ("voltage_ratio", voltage_ratio)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(_NAME, name, value, "must be finite and > 0")
    out = motor.replace(
        gear_ratio=motor.gear_ratio / rate_ratio,
        torque_constant=motor.torque_constant * k, back_emf_constant=motor.back_emf_constant * k,
        resistance=motor.resistance * k / c, inductance=motor.inductance * k / c,
        rotor_inertia=motor.rotor_inertia * s, gearbox_inertia=motor.gearbox_inertia * s,
        voltage_limit=motor.voltage_limit * k, current_limit=motor.current_limit * c)
    kp, ki = motor_block.speed_pi_gains(out, time_constant)
    return out.replace(speed_kp=kp, speed_ki=ki)
