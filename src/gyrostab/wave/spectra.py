"""Wave spectra and their moments: the sea-state definitions of the wave block.

Spectra (thesis §2.2, physics.md §3)
------------------------------------
All spectrum functions take the angular frequency ω [rad/s] and return the one-sided wave
elevation spectrum S(ω) [m²·s/rad] (S(f) = 2π S(ω) in m²/Hz). The generalised PM form is
``S(ω) = A ω⁻⁵ exp(−B ω⁻⁴)`` (the thesis's eq 2.21 prints ``A/f²``, a typo for ``A/f⁵``):

===============================  =================================================  =========
function                         A, B                                               thesis
===============================  =================================================  =========
:func:`pierson_moskowitz`        A = (5/16) Hs² ωp⁴, B = (5/4) ωp⁴, ωp = 2π/Tp      2.24-2.25
:func:`bretschneider`            same as above (the PM two-parameter form)          2.24-2.25
:func:`pierson_moskowitz_wind`   A = α g², B = β (g/U19.5)⁴, α = 0.0081, β = 0.74   2.22-2.23
:func:`pierson_moskowitz_hs`     A = α g², B = 4 α g²/Hs²                           2.22-2.23
:func:`ittc`                     A = B Hs²/4, B = (2π/(Γ(3/4) T1))⁴ = 691.2/T1⁴     2.28-2.30
:func:`issc`                     A = 0.1107 Hs² f̄⁴, B = 0.4427 f̄⁴ (in Hz)          2.26-2.27
:func:`jonswap`                  A_γ S_PM(ω) γ^r, physics.md §3.3                   2.31-2.32
===============================  =================================================  =========

Thesis corrections: ISSC rests on f_p = 0.772 f̄ (the thesis prints 0.722, but its own
A = 0.1107 = (5/16)·0.772⁴ and B = 0.4427 = (5/4)·0.772⁴ confirm 0.772). The thesis's JONSWAP
(eqs 2.31-2.32) has a garbled exponent; we implement the standard normalised form of
physics.md §3.3 (U = 0, no encounter correction: the rig does not advance).

Roll excitation moment (physics.md §3.5)
----------------------------------------
Long-wave (Froude-Krylov) approximation with wave slope k ζ, k = ω²/g (deep water)::

    S_τ(ω) = (r m g GM)² (ω⁴ / g²) S_ζ(ω) = (r m GM ω²)² S_ζ(ω)

with m = ρ∇ the ship mass, r the effective wave-slope coefficient. The thesis's eq 2.35,
``(g m GM ω²)² S_ζ``, is dimensionally off (it has units (N·m/s²)²·m²·s, not (N·m)²·s): it
lacks the 1/g of the wave number and would be g² ≈ 96 times too large in power.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import gamma as gamma_function

from ..units import G

__all__ = [
    "PM_ALPHA",
    "PM_BETA",
    "ISSC_PEAK_TO_MEAN",
    "general_pm",
    "pierson_moskowitz",
    "bretschneider",
    "pierson_moskowitz_wind",
    "pierson_moskowitz_hs",
    "ittc",
    "issc",
    "jonswap",
    "jonswap_normalisation",
    "spectral_moment",
    "significant_height",
    "mean_period",
    "zero_crossing_period",
    "peak_period",
    "roll_moment_spectrum",
]

#: Phillips constant α of the one-parameter PM spectrum (thesis eq 2.22, ITTC 2002).
PM_ALPHA = 0.0081
#: β of the wind form of the one-parameter PM spectrum (thesis eq 2.23, U at 19.5 m).
PM_BETA = 0.74
#: ISSC peak/mean frequency ratio f_p/f̄ (thesis prints 0.722, a typo).
ISSC_PEAK_TO_MEAN = 0.772


# ---------------------------------------------------------------------------- spectra
def _omega(omega) -> np.ndarray:
    return np.asarray(omega, dtype=float)


def general_pm(omega, a: float, b: float) -> np.ndarray:
    """Generalised PM / Bretschneider form ``S(ω) = A ω⁻⁵ exp(−B ω⁻⁴)`` (thesis eq 2.21).

    Parameters
    ----------
    omega : array_like
        Angular frequency [rad/s]; S = 0 at ω <= 0.
    a : float
        A [m²·rad⁴/s⁴].
    b : float
        B [rad⁴/s⁴].

    Returns
    -------
    ndarray
        S(ω) [m²·s/rad]; its m0 = A/(4B).
    """
    w = _omega(omega)
    out = np.zeros_like(w)
    pos = w > 0
    wp = w[pos]
    out[pos] = a * wp**-5 * np.exp(-b * wp**-4)
    return out


def pierson_moskowitz(omega, hs: float, tp: float) -> np.ndarray:
    """Two-parameter Pierson-Moskowitz (Bretschneider / ITTC modified) spectrum.

    ``S(ω) = (5/16) Hs² ωp⁴ ω⁻⁵ exp(−(5/4)(ωp/ω)⁴)``, ωp = 2π/Tp (thesis eqs 2.24-2.25
    written in rad/s; physics.md §3.2).

    Parameters
    ----------
    omega : array_like
        Angular frequency [rad/s].
    hs : float
        Significant wave height [m].
    tp : float
        Peak period [s].
    """
    wp = 2.0 * math.pi / tp
    return general_pm(omega, 5.0 / 16.0 * hs**2 * wp**4, 1.25 * wp**4)


def bretschneider(omega, hs: float, tp: float) -> np.ndarray:
    """Bretschneider spectrum: identical to :func:`pierson_moskowitz` (Hs, Tp)."""
    return pierson_moskowitz(omega, hs=hs, tp=tp)


def pierson_moskowitz_wind(omega, wind_speed: float, g: float = G) -> np.ndarray:
    """One-parameter PM spectrum of a fully developed sea from the wind speed U19.5.

    ``A = α g²``, ``B = β (g/U)⁴`` with α = 0.0081, β = 0.74 (thesis eqs 2.22-2.23).
    Gives Hs ≈ 0.209 U²/g and ωp = 0.877 g/U (physics.md §3.2).

    Parameters
    ----------
    omega : array_like
        Angular frequency [rad/s].
    wind_speed : float
        Wind speed at 19.5 m above the sea [m/s].
    g : float
        Gravitational acceleration [m/s²].
    """
    return general_pm(omega, PM_ALPHA * g**2, PM_BETA * (g / wind_speed) ** 4)


def pierson_moskowitz_hs(omega, hs: float, g: float = G) -> np.ndarray:
    """One-parameter PM spectrum from Hs: ``A = α g²``, ``B = 4 α g²/Hs²`` (eq 2.23).

    B ≈ 3.116/Hs² [rad⁴/s⁴]; 4√m0 = Hs exactly.
    """
    a = PM_ALPHA * g**2
    return general_pm(omega, a, 4.0 * a / hs**2)


def ittc(omega, hs: float, t1: float) -> np.ndarray:
    """ITTC spectrum from Hs and the mean period T1 (thesis eqs 2.28-2.30).

    ``B = (2π / (Γ(3/4) T1))⁴ = 691.2/T1⁴``, ``A = B Hs²/4 = 172.8 Hs²/T1⁴`` (the exact values
    of the rounded 691 / 173 of ITTC; physics.md §3.2). The thesis's K-form is the same
    spectrum in Hz.
    """
    b = (2.0 * math.pi / (float(gamma_function(0.75)) * t1)) ** 4
    return general_pm(omega, b * hs**2 / 4.0, b)


def issc(omega, hs: float, mean_frequency: float) -> np.ndarray:
    """ISSC spectrum from Hs and the mean frequency f̄ = 1/T1 [Hz] (thesis eqs 2.26-2.27).

    In Hz, ``S(f) = 0.1107 Hs² f̄⁴ f⁻⁵ exp(−0.4427 f̄⁴ f⁻⁴)`` (PM with f_p = 0.772 f̄; the
    thesis's 0.722 is a typo); converted here to rad/s, S(ω) = S(f)/(2π) with f = ω/(2π).
    """
    scale = (2.0 * math.pi) ** 4
    return general_pm(
        omega, 0.1107 * hs**2 * mean_frequency**4 * scale, 0.4427 * mean_frequency**4 * scale
    )


def jonswap_normalisation(gamma: float, exact: bool = False) -> float:
    """JONSWAP normalisation factor A_γ (physics.md §3.3).

    ``exact=False``: the usual ``1 − 0.287 ln γ`` (DNV; 0.657 at γ = 3.3, 1.6 % off at γ = 7).
    ``exact=True``: the factor that makes 4√m0 = Hs exactly, by quadrature.
    """
    if not exact:
        return 1.0 - 0.287 * math.log(gamma)
    omega = np.linspace(0.05, 40.0, 40001)
    shape = jonswap(omega, hs=1.0, tp=2.0 * math.pi, gamma=gamma, normalize=False)
    return (1.0 / 16.0) / spectral_moment(shape, omega, 0)


def jonswap(
    omega,
    hs: float,
    tp: float,
    gamma: float = 3.3,
    sigma_a: float = 0.07,
    sigma_b: float = 0.09,
    normalize: bool = True,
) -> np.ndarray:
    """JONSWAP spectrum, standard normalised form (physics.md §3.3).

    ``S_J(ω) = A_γ S_PM(ω) γ^r``, ``r = exp(−(ω − ωp)² / (2 σ² ωp²))``, σ = ``sigma_a`` for
    ω <= ωp and ``sigma_b`` above, ``A_γ = 1 − 0.287 ln γ`` if ``normalize``.
    Replaces the thesis's garbled eqs 2.31-2.32 (zero forward speed).

    Parameters
    ----------
    omega : array_like
        Angular frequency [rad/s].
    hs, tp : float
        Significant height [m] and peak period [s].
    gamma : float
        Peak enhancement factor (1 gives :func:`pierson_moskowitz`).
    sigma_a, sigma_b : float
        Peak widths below / above ωp.
    normalize : bool
        Apply A_γ so that 4√m0 ≈ Hs.
    """
    w = _omega(omega)
    wp = 2.0 * math.pi / tp
    sigma = np.where(w <= wp, sigma_a, sigma_b)
    r = np.exp(-((w - wp) ** 2) / (2.0 * sigma**2 * wp**2))
    scale = jonswap_normalisation(gamma) if normalize else 1.0
    return scale * pierson_moskowitz(w, hs=hs, tp=tp) * gamma**r


# ---------------------------------------------------------------------------- moments
def spectral_moment(spectrum, omega, n: int) -> float:
    """Spectral moment ``m_n = ∫ ωⁿ S(ω) dω`` by the trapezoidal rule (physics.md §3.1)."""
    w = _omega(omega)
    return float(np.trapezoid(w**n * np.asarray(spectrum, dtype=float), w))


def significant_height(spectrum, omega) -> float:
    """Significant wave height ``Hs = 4√m0`` [m] of a sampled spectrum [m²·s/rad]."""
    return 4.0 * math.sqrt(spectral_moment(spectrum, omega, 0))


def mean_period(spectrum, omega) -> float:
    """Mean period ``T1 = 2π m0/m1`` [s]."""
    return 2.0 * math.pi * spectral_moment(spectrum, omega, 0) / spectral_moment(
        spectrum, omega, 1
    )


def zero_crossing_period(spectrum, omega) -> float:
    """Zero-crossing period ``Tz = 2π √(m0/m2)`` [s]."""
    return 2.0 * math.pi * math.sqrt(
        spectral_moment(spectrum, omega, 0) / spectral_moment(spectrum, omega, 2)
    )


def peak_period(spectrum, omega) -> float:
    """Peak period ``Tp = 2π/ω_peak`` [s] of a sampled spectrum (grid resolution)."""
    w = _omega(omega)
    return 2.0 * math.pi / float(w[int(np.argmax(spectrum))])


def roll_moment_spectrum(
    omega, elevation, ship_mass: float, gm: float, slope_coefficient: float = 1.0,
    g: float = G,
) -> np.ndarray:
    """Roll excitation moment spectrum from the wave slope (physics.md §3.5).

    ``S_τ(ω) = (r m g GM k)² S_ζ(ω)`` with k = ω²/g, i.e. ``(r m GM ω²)² S_ζ``. Beam seas
    (sin χ = 1). Corrects the thesis's eq 2.35, which lacks the 1/g of k.

    Parameters
    ----------
    omega : array_like
        Angular frequency [rad/s].
    elevation : array_like
        Wave elevation spectrum S_ζ at ``omega`` [m²·s/rad].
    ship_mass : float
        m = ρ∇ [kg].
    gm : float
        Metacentric height [m].
    slope_coefficient : float
        Effective wave-slope coefficient r.
    g : float
        Gravitational acceleration [m/s²].

    Returns
    -------
    ndarray
        S_τ(ω) [(N·m)²·s/rad].
    """
    w = _omega(omega)
    wave_number = w**2 / g
    return (slope_coefficient * ship_mass * g * gm * wave_number) ** 2 * np.asarray(
        elevation, dtype=float
    )
