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

The inverse question (:func:`rate_gyro`): for a given L, the largest body-state gain whose
precession stays within α_max at ``k_p`` σ (or, if the gyro never reaches α_max, the largest
gain the drive's lag keeps stable) and the reduction, precession, torque and power that
follow; :func:`catalogue` does it for a list of units.

Where the flat-spectrum law applies: :func:`size_gyro` reports the hand estimate beside the
tool's L and :attr:`GyroSizing.hand_applies` says whether they agree within
:data:`HAND_AGREEMENT` (the law assumes the moment spectrum flat across the controlled roll's
band; it is not on a boat whose roll resonance sits on the flank of the wave spectrum).

Froude scaling from a model (length ratio λ = full/model, same g and water density): length λ,
time √λ, angular rate λ^-1/2, mass λ³, roll inertia λ⁵, torque λ⁴, angular momentum λ^4.5,
power λ^3.5 (:func:`froude_factors`).

:func:`sized_system` turns a sizing into a complete system (flywheel, a drive scaled from
the rig's by :func:`scale_drive`, body-state control at K₂, end stops) for the time-domain
check through the reference or the FMUs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.optimize

from .. import ship as ship_block
from ..errors import ParameterError
from . import margins as margins_module
from . import spectral

__all__ = [
    "froude_factors",
    "ship_from_size",
    "apply_ship_size",
    "GyroSizing",
    "size_gyro",
    "rate_gyro",
    "catalogue",
    "hand_estimate",
    "HAND_AGREEMENT",
    "RATING_MARGINS",
    "GIMBAL_TO_FLYWHEEL",
    "scale_drive",
    "sized_system",
]

_NAME = "sizing"
RHO_SEA = 1025.0  # kg/m³
#: Largest relative gap between the tool's L and the flat-spectrum hand estimate at which the
#: hand estimate is said to apply.
HAND_AGREEMENT = 0.10
#: Smallest (gain margin [dB], phase margin [deg]) of a rated gyro's body-state loop when the
#: precession limit does not fix its gain (the tuner's defaults).
RATING_MARGINS = (6.0, 45.0)
#: Gimbal inertia about the precession axis over the flywheel's spin inertia when none is
#: given: the rig's ratio, (J2_22 + J3_22) / J3_33 = 0.07725 / 0.01834 = 4.21 (Table 3.1,
#: docs/gyro-dynamics.md).
GIMBAL_TO_FLYWHEEL = 0.07725 / 0.01834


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
    """Result of :func:`size_gyro` or :func:`rate_gyro` (SI units).

    ``angular_momentum`` L of one gyro [N·m·s]; ``spin_speed`` [rad/s] and ``spin_inertia``
    [kg·m²] with L = J Ω; ``gimbal_inertia`` I_p [kg·m²]; ``gain`` K₂ [-];
    ``precession_limit`` [rad]; ``precession_peak`` [rad] (``peak_factor`` σ of the
    precession); ``roll_rms`` / ``undamped_roll_rms`` [rad] and ``reduction`` (1 − their
    ratio) of the linear loop; ``precession_rate_peak`` [rad/s], ``torque_peak`` [N·m] and
    ``power_mean`` / ``power_peak`` [W] of the precession drive; ``hand`` the closed-form
    estimate and ``hand_applies`` whether it is within :data:`HAND_AGREEMENT` of L
    (:func:`size_gyro` only); ``limited_by`` what fixed the gain: ``"precession"`` (the
    limit at k σ) or ``"margins"`` (:func:`rate_gyro` on a gyro that never reaches it: the
    largest gain with the margins of :data:`RATING_MARGINS`); ``gain_margin_db`` /
    ``phase_margin_deg`` of the loop broken at the rate command
    (:func:`gyrostab.design.margins.margins`).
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
    peak_factor: float = 4.0
    precession_peak: float = math.nan
    gimbal_inertia: float = math.nan
    hand_applies: bool | None = None
    limited_by: str = "precession"
    gain_margin_db: float = math.nan
    phase_margin_deg: float = math.nan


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


def _prepare(params: Any, wave: Any, precession_limit: float, spin_speed: float | None,
             gimbal_inertia: float | None) -> tuple[Any, spectral.SpectrumGrid, float, float]:
    """(params with the sea and spin, the sea's grid, undamped roll σ, I_p or nan)."""
    if not 0.0 < precession_limit < 0.5 * math.pi:
        raise ParameterError(_NAME, "precession_limit", precession_limit,
                             "must be in (0, pi/2)")
    if spin_speed is not None:
        if not (math.isfinite(spin_speed) and spin_speed > 0):
            raise ParameterError(_NAME, "spin_speed", spin_speed, "must be finite and > 0")
        params = params.replace("gyro", target_spin_speed=float(spin_speed))
    if gimbal_inertia is not None and not (math.isfinite(gimbal_inertia)
                                           and gimbal_inertia > 0):
        raise ParameterError(_NAME, "gimbal_inertia", gimbal_inertia, "must be finite and > 0")
    params = params.replace(wave=wave)
    grid = spectral.spectrum_grid(wave)
    undamped = spectral.figures(_loop(params.replace("controller", mode="off")),
                                grid).rms["roll"]
    return params, grid, undamped, math.nan if gimbal_inertia is None else float(gimbal_inertia)


def _figures(params: Any, grid: spectral.SpectrumGrid, undamped: float, momentum: float,
             gain: float, precession_limit: float, peak_factor: float, gimbal_inertia: float,
             hand: dict[str, float], limited_by: str) -> GyroSizing:
    """The :class:`GyroSizing` of body-state control at ``gain`` with a gyro of ``momentum``."""
    sized = _body_state(params, momentum, gain)
    loop = _loop(sized)
    figs = spectral.figures(loop, grid)
    spin = float(sized.gyro.target_spin_speed)
    i_p = (GIMBAL_TO_FLYWHEEL * momentum / spin if math.isnan(gimbal_inertia)
           else gimbal_inertia)
    # gimbal torque τ_m = I_p α'' − L φ' with α' = K₂ φ' (eq 2.38, C_g = B_g = 0)
    h = spectral.frequency_response(loop, grid.omega)[:, spectral.OUTPUTS.index("roll_rate")]
    tau = (1j * grid.omega * i_p * gain - momentum) * h
    sigma_tau = float(np.sqrt(np.sum(np.abs(tau) ** 2 * grid.s_tau * grid.dw)))
    sigma_rate = figs.rms["roll_rate"]
    n = params.gyro.n_gyros
    margin = margins_module.margins(sized)
    return GyroSizing(
        angular_momentum=momentum, spin_speed=spin, spin_inertia=momentum / spin, gain=gain,
        precession_limit=precession_limit, roll_rms=figs.rms["roll"],
        undamped_roll_rms=undamped, reduction=1.0 - figs.rms["roll"] / undamped,
        precession_rate_peak=peak_factor * figs.rms["precession_rate"],
        torque_peak=peak_factor * sigma_tau,
        power_mean=n * momentum * gain * sigma_rate**2,
        power_peak=peak_factor**2 * sigma_tau * figs.rms["precession_rate"],
        hand=hand, peak_factor=peak_factor,
        precession_peak=peak_factor * figs.rms["precession"], gimbal_inertia=i_p,
        hand_applies=(abs(momentum / hand["angular_momentum"] - 1.0) <= HAND_AGREEMENT
                      if hand else None),
        limited_by=limited_by, gain_margin_db=margin.gain_margin_db,
        phase_margin_deg=margin.phase_margin_deg)


def size_gyro(params: Any, wave: Any, reduction: float, precession_limit: float, *,
              peak_factor: float = 4.0, spin_speed: float | None = None,
              gimbal_inertia: float | None = None) -> GyroSizing:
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
        Precession amplitude allowed [rad], reached at ``peak_factor`` σ (default 4).
    spin_speed : float, optional
        Flywheel speed [rad/s]; the flywheel inertia follows as L / Ω.
    gimbal_inertia : float, optional
        I_p about the precession axis [kg·m²] for the drive torque; default
        :data:`GIMBAL_TO_FLYWHEEL` × the flywheel's inertia.

    Raises
    ------
    ParameterError
        A target outside (0, 1), or one the body-state law cannot reach (the message gives
        the largest reduction found).
    """
    if not 0.0 < reduction < 1.0:
        raise ParameterError(_NAME, "reduction", reduction, "must be in (0, 1)")
    params, grid, undamped, i_p = _prepare(params, wave, precession_limit, spin_speed,
                                           gimbal_inertia)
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
    momentum = 10.0 ** scipy.optimize.brentq(excess, lo, hi, xtol=1e-6)
    return _figures(params, grid, undamped, momentum, gain, precession_limit, peak_factor,
                    i_p, hand, "precession")


def rate_gyro(params: Any, wave: Any, angular_momentum: float, precession_limit: float, *,
              peak_factor: float = 4.0, spin_speed: float | None = None,
              gimbal_inertia: float | None = None) -> GyroSizing:
    """The inverse question: what a gyro of ``angular_momentum`` L [N·m·s] gives in ``wave``.

    The body-state gain K₂ is the largest whose precession reaches ``precession_limit`` [rad]
    at ``peak_factor`` σ (``limited_by = "precession"``); a gyro so large that its precession
    stays below the limit for every gain with the margins of :data:`RATING_MARGINS` takes the
    largest such gain (``"margins"``: the linear loop would freeze the roll with any larger
    gain, at the price of the drive's lag and the sensor noise). Other arguments as
    :func:`size_gyro`.

    Raises
    ------
    ParameterError
        A non-positive L, or no gain with those margins.
    """
    momentum = float(angular_momentum)
    if not (math.isfinite(momentum) and momentum > 0):
        raise ParameterError(_NAME, "angular_momentum", angular_momentum,
                             "must be finite and > 0")
    params, grid, undamped, i_p = _prepare(params, wave, precession_limit, spin_speed,
                                           gimbal_inertia)
    gm_min, pm_min = RATING_MARGINS

    def state(log_gain: float) -> tuple[bool, float]:
        """(margins met, k σ of precession − limit) at K₂ = 10^log_gain."""
        p = _body_state(params, momentum, 10.0**log_gain)
        m = margins_module.margins(p)
        if not (m.stable and m.gain_margin_db >= gm_min and m.phase_margin_deg >= pm_min):
            return False, math.inf
        figs = spectral.figures(_loop(p), grid)
        return True, peak_factor * figs.rms["precession"] - precession_limit

    # the gain that puts an undamped roll's α = K₂ φ at the limit, 1e-3 .. 1e3 times it
    centre = math.log10(precession_limit / (peak_factor * undamped))
    gains = np.linspace(centre - 3.0, centre + 3.0, 61)
    last_ok = None
    for k, log_gain in enumerate(gains):
        ok, over = state(log_gain)
        if not ok:
            break
        if over > 0.0:
            if k == 0:
                raise ParameterError(_NAME, "angular_momentum", angular_momentum,
                                     "reaches the precession limit at 1e-3 of the gain of "
                                     "the undamped roll: check the inputs")
            found = scipy.optimize.brentq(lambda g: state(g)[1], gains[k - 1], log_gain,
                                          xtol=1e-6)
            return _figures(params, grid, undamped, momentum, 10.0**found, precession_limit,
                            peak_factor, i_p, {}, "precession")
        last_ok = k
    if last_ok is None:
        raise ParameterError(_NAME, "angular_momentum", angular_momentum,
                             f"no body-state gain has {gm_min:g} dB / {pm_min:g} deg of margin")
    top = gains[last_ok]
    if last_ok + 1 < gains.size:  # the margin boundary between two grid gains
        top = scipy.optimize.brentq(lambda g: 1.0 if state(g)[0] else -1.0,
                                    gains[last_ok], gains[last_ok + 1], xtol=1e-4)
        while not state(top)[0]:
            top -= 1e-4
    return _figures(params, grid, undamped, momentum, 10.0**top, precession_limit,
                    peak_factor, i_p, {}, "margins")


def catalogue(params: Any, wave: Any, units: Sequence[tuple[float, float]],
              precession_limit: float, *, peak_factor: float = 4.0,
              gimbal_inertia: float | None = None) -> list[GyroSizing]:
    """:func:`rate_gyro` of each ``(angular_momentum [N·m·s], spin_speed [rad/s])``."""
    return [rate_gyro(params, wave, momentum, precession_limit, peak_factor=peak_factor,
                      spin_speed=spin, gimbal_inertia=gimbal_inertia)
            for momentum, spin in units]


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


def sized_system(params: Any, sized: GyroSizing, *, spin_up_time: float = 50.0,
                 drive_margin: float = 1.5, voltage: float = 400.0,
                 ramp_time: float = 40.0) -> tuple[Any, float, tuple[float, float]]:
    """A complete system for the time-domain check of a sizing: ``(params, stop_time [s],
    window (t0, t1) [s])``.

    * gyro: the flywheel ``sized.spin_inertia`` at ``sized.spin_speed``, spun up in
      ``spin_up_time`` [s];
    * drive: the rig's DC drive scaled by :func:`scale_drive` to ``drive_margin`` × the sized
      peak torque and precession rate (the rig's 5 rad/s rate limit the reference), at
      ``voltage`` [V], gimbal ``sized.gimbal_inertia``, speed loop 13 ms (the rig's) × the
      ratio of the roll periods; end stops 5° beyond the braking angle (at least the rig's
      70°) with the rig's stop frequency and damping ratio (:func:`gyrostab.motor.stop_torque`:
      the contact stiffness follows the drive's output-side inertia);
    * controller: body-state control at ``sized.gain`` (the sizing law), on 10 s after the
      spin-up with a ``ramp_time`` ramp, rate limit = the drive's, braking angle
      max(base, α_max + 5°);
    * the encoder on the new gear; the window starts 20 s after the ramp and lasts
      max(280 s, 60 roll periods).
    """
    from .. import motor as motor_block
    from .. import parameters, ship

    if not (drive_margin >= 1.0 and math.isfinite(drive_margin)):
        raise ParameterError(_NAME, "drive_margin", drive_margin, "must be finite and >= 1")
    rig = parameters.system("lqr_1000")
    rig_motor = rig.motor
    torque = drive_margin * sized.torque_peak
    rate = drive_margin * sized.precession_rate_peak
    rig_period = 2 * math.pi / ship.natural_frequency(rig.ship)
    period = 2 * math.pi / ship.natural_frequency(params.ship)
    motor = rig_motor.replace(enclosure_inertia=sized.gimbal_inertia)
    sizing_drive = scale_drive(motor, torque / motor_block.max_output_torque(rig_motor),
                               rate / rig.controller.rate_limit,
                               voltage / rig_motor.voltage_limit,
                               0.013 * period / rig_period)
    braking = max(float(params.controller.precession_limit),
                  sized.precession_limit + math.radians(5.0))
    stop_angle = max(min(braking + math.radians(5.0), math.radians(85.0)),
                     float(sizing_drive.stop_angle))
    out = params.replace("gyro", spin_inertia=sized.spin_inertia,
                         target_spin_speed=sized.spin_speed,
                         spin_acceleration=sized.spin_speed / spin_up_time)
    out = out.replace(motor=sizing_drive.replace(stop_angle=stop_angle))
    enable = spin_up_time + 10.0
    out = out.replace("controller", mode="body_state", k_body=sized.gain, enable_time=enable,
                      ramp_time=ramp_time, rate_limit=rate, precession_limit=braking)
    out = out.replace("sensor", gear_ratio=sizing_drive.gear_ratio)
    t0 = enable + ramp_time + 20.0
    t1 = t0 + max(280.0, 60.0 * period)
    return out, t1, (t0, t1)
