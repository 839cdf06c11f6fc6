"""Closed-loop roll transfer functions of the linear plant (thesis eqs 4.15–4.22, Figs 5.10/5.11).

A loop G(s) = α'(s)/φ(s) maps roll to precession rate in our sign convention
(τ_gyro = −n L α'); the closed loop is φ/τ_wave = 1/(I s² + B s + C + n·L·G(s)).
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np

from .linear_plant import ShipPlant

__all__ = [
    "eq_4_15",
    "pvpi_transfer_function",
    "eq_4_16_printed",
    "eq_4_17_printed",
    "closed_loop_roll",
    "is_stable",
    "bode_data",
    "root_locus_over_momentum",
]


# --------------------------------------------------------------------------- transfer functions
def _ship_tf(plant: ShipPlant) -> ct.TransferFunction:
    return ct.tf([1.0], [plant.inertia, plant.damping, plant.stiffness])


def eq_4_15(plant: ShipPlant, loop: ct.TransferFunction) -> ct.TransferFunction:
    """Closed-loop roll response of eq 4.15, φ/τ_wave = 1/(I s² + B s + C + n·L·G(s)).

    Parameters
    ----------
    plant : ShipPlant
    loop : control.TransferFunction
        G(s) = G_F(s)·G_C(s)·G_DC(s) = α'(s)/φ(s), roll to precession rate, in our convention
        (τ_gyro = −n L α', so G = K₂·s, body-state control eq 2.39, adds damping n·L·K₂).

    Returns
    -------
    control.TransferFunction
    """
    nl = plant.n_gyros * plant.angular_momentum
    ship_den = ct.tf([plant.inertia, plant.damping, plant.stiffness], [1.0])
    return ct.minreal(1 / (ship_den + nl * loop), verbose=False)


def pvpi_transfer_function(
    kp: float,
    kv: float,
    kt: float,
    ki: float,
    ke: float,
    kei: float,
    actuator: ct.TransferFunction | None = None,
) -> ct.TransferFunction:
    """Our realisation of the PV-PI law (eq 4.16), α'(s)/φ(s).

    The controller (docs/ARCHITECTURE.md, gyrostab.controller) is
    e = K_P φ + K_V φ', r = K_T e + K_I ∫e, α'_cmd = r − K_E α − K_EI ∫α, and the actuator
    G_DC maps α'_cmd to α'. With α = α'/s this gives::

        α'/φ = (K_T + K_I/s)(K_P + K_V s) · s² G_DC / (s² + G_DC (K_E s + K_EI))
             = [K_T K_V s² + (K_T K_P + K_I K_V) s + K_I K_P] / s
               · s² G_DC / (s² + K_E G_DC s + K_EI G_DC)

    Eq 4.16's printed right-hand side, with ``/s²`` in the first factor, is exactly this
    realisation's α/φ (θ2/θ1); its printed left side θ2'/θ1 has one s too many (the same
    reading as :mod:`gyrostab.controller`). Eq 4.17 substitutes the printed expression as
    α'/φ, i.e. with one integrator too many (:func:`eq_4_16_printed`,
    :func:`eq_4_17_printed`). The starter ramp is a time-varying gain and is not part of the
    LTI model (full gain assumed).
    """
    s = ct.tf("s")
    g = ct.tf([1.0], [1.0]) if actuator is None else ct.tf(actuator)
    upper = (kt * kv * s**2 + (kt * kp + ki * kv) * s + ki * kp) / s
    lower = s**2 * g / (s**2 + ke * g * s + kei * g)
    return ct.minreal(upper * lower, verbose=False)


def eq_4_16_printed(
    kp: float, kv: float, kt: float, ki: float, ke: float, kei: float,
    actuator: ct.TransferFunction | None = None,
) -> ct.TransferFunction:
    """Eq 4.16 exactly as printed (first factor over s²), taken as α'(s)/φ(s) (as eq 4.17 does).

    Read as α(s)/φ(s) instead, it equals :func:`pvpi_transfer_function` divided by s.
    """
    s = ct.tf("s")
    g = ct.tf([1.0], [1.0]) if actuator is None else ct.tf(actuator)
    upper = (kt * kv * s**2 + (kt * kp + ki * kv) * s + ki * kp) / s**2
    lower = s**2 * g / (s**2 + ke * g * s + kei * g)
    return ct.minreal(upper * lower, verbose=False)


def eq_4_17_printed(
    plant: ShipPlant, kp: float, kv: float, kt: float, ki: float, ke: float, kei: float
) -> ct.TransferFunction:
    """Eq 4.17 with the coefficients a₀…a₄ of eqs 4.18–4.22 as printed (n·L for L).

    It equals :func:`eq_4_15` with the *printed* eq 4.16 (ideal actuator), i.e. with one
    integrator more than the realised controller; with the thesis gains
    (K_P 9, K_V 1, K_T 5, K_I 15, K_E 0.1, K_EI 1) it is **unstable** for both plants
    (Routh: a₃a₂ < a₄a₁), while :func:`closed_loop_roll` with our realisation is stable.
    """
    i, b, c = plant.inertia, plant.damping, plant.stiffness
    nl = plant.n_gyros * plant.angular_momentum
    a4 = i
    a3 = i * ke + b
    a2 = i * kei + b * ke + c + nl * kt * kv
    a1 = b * kei + c * ke + nl * kt * kp + nl * kv * ki
    a0 = c * kei + nl * kp * ki
    return ct.tf([1.0, ke, kei], [a4, a3, a2, a1, a0])


def closed_loop_roll(
    plant: ShipPlant, loop: ct.TransferFunction
) -> ct.TransferFunction:
    """φ/τ_wave for a roll-to-precession-rate law G(s) = α'/φ (eq 4.15 with that G).

    Same as :func:`eq_4_15`; provided under a descriptive name for the PV-PI and body-state
    laws (``closed_loop_roll(plant, pvpi_transfer_function(...))``).
    """
    return eq_4_15(plant, loop)



def is_stable(system: Any) -> bool:
    """True if every pole of a continuous-time LTI system has a negative real part."""
    return bool(np.all(np.real(ct.poles(system)) < 0))


def bode_data(system: Any, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude [abs] and phase [rad] of a SISO system at the frequencies ``omega`` [rad/s].

    For MIMO state-space systems, pass ``system[out, in]`` first.
    """
    omega = np.asarray(omega, dtype=float)
    resp = ct.frequency_response(system, omega)
    mag = np.squeeze(np.asarray(resp.magnitude))
    phase = np.squeeze(np.asarray(resp.phase))
    return mag, phase


def root_locus_over_momentum(
    plant: ShipPlant, loop: ct.TransferFunction, momenta: np.ndarray
) -> np.ndarray:
    """Closed-loop poles of eq 4.15 as the flywheel angular momentum L varies (Fig 5.10).

    The characteristic polynomial is (I s² + B s + C)·den_G(s) + n·L·num_G(s); L is the
    root-locus gain, so "stable for all flywheel speeds" means no branch crosses into the
    right half plane for L > 0.

    Parameters
    ----------
    plant : ShipPlant
        Its ``angular_momentum`` is ignored (replaced by each entry of ``momenta``).
    loop : control.TransferFunction
        α'/φ law (e.g. :func:`pvpi_transfer_function`).
    momenta : array_like
        Values of L [N·m·s] (e.g. J·Ω at 1000/1500/2000 rpm, or a logspace).

    Returns
    -------
    ndarray, shape (len(momenta), order)
        Poles, each row sorted by real part.
    """
    num = np.atleast_1d(np.squeeze(loop.num[0][0]))
    den = np.atleast_1d(np.squeeze(loop.den[0][0]))
    ship = np.array([plant.inertia, plant.damping, plant.stiffness])
    base = np.polymul(ship, den)
    out = []
    for mom in np.atleast_1d(momenta):
        poly = np.polyadd(base, plant.n_gyros * float(mom) * num)
        r = np.roots(poly)
        out.append(r[np.argsort(r.real)])
    return np.array(out)
