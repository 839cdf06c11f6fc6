"""Wave block: the roll excitation moment ``tau_wave`` [N.m] acting on the ship.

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

Time-domain synthesis (thesis eq 2.36, physics.md §3.6)
-------------------------------------------------------
``τ(t) = T_M Σ √(2 S_τ(ωᵢ) Δω) cos(ωᵢ t + ψᵢ)`` over ``n_components`` equal bins of
[``omega_min``, ``omega_max``]; ψᵢ ~ U[0, 2π) and ωᵢ uniformly random *inside* its bin, both
from ``numpy.random.default_rng(seed)``, so the signal does not repeat after 2π/Δω. Its
variance is T_M² Σ S_τ(ωᵢ) Δω ≈ T_M² m0(S_τ) over the band. Note that S_τ decays only as ω⁻¹
above the peak (ω⁴ · ω⁻⁵), so the moment's variance depends on ``omega_max``; it is a
parameter, default 4π rad/s (2 Hz), above the rig's 0.82 Hz roll resonance and the shipped
closed-loop resonances (wave.toml, docs/report.md).

Reading of the thesis's "T = 4 s"
---------------------------------
``spectrum = "ittc", t1 = 4`` (the default) reads it as the *mean* period T1 (peak period
Tp = T1/0.772 = 5.18 s); the wave set ``tp_reading`` (``spectrum = "pm"``, scenarios ``*_tp``)
as the peak period. Why, and the effect on the thesis's comparison figures:
docs/wave-model.md.

Other signals: ``chirp`` (linear sweep ``f_start`` → ``f_end`` over ``chirp_duration``, then
0; thesis Fig 5.5), ``sine`` (``frequency``), ``step`` and ``none``. Every signal is zero before
``start_time``, runs on ``t − start_time`` afterwards and is multiplied by ``gain`` (T_M).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import numpy as np
from scipy.special import gamma as gamma_function

from .block import SourceBlock
from .schema import BlockParams, param
from .units import G

__all__ = [
    "BLOCK",
    "WaveParams",
    "SIGNALS",
    "SPECTRA",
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
    "elevation_spectrum",
    "roll_moment_spectrum",
    "moment_spectrum",
    "Realisation",
    "realisation",
    "tau_wave",
    "outputs",
]

SIGNALS = ("spectrum", "chirp", "sine", "step", "none")
SPECTRA = ("pm", "pm_wind", "pm_hs", "bretschneider", "ittc", "issc", "jonswap")

#: Phillips constant α of the one-parameter PM spectrum (thesis eq 2.22, ITTC 2002).
PM_ALPHA = 0.0081
#: β of the wind form of the one-parameter PM spectrum (thesis eq 2.23, U at 19.5 m).
PM_BETA = 0.74
#: ISSC peak/mean frequency ratio f_p/f̄ (thesis prints 0.722, a typo).
ISSC_PEAK_TO_MEAN = 0.772


@dataclasses.dataclass(frozen=True)
class WaveParams(BlockParams):
    """Parameters of the wave block (SI units; frequencies of the chirp/sine in Hz).

    Attributes
    ----------
    signal : {"spectrum", "chirp", "sine", "step", "none"}
        Which excitation ``tau_wave`` is.
    spectrum : {"pm", "pm_wind", "pm_hs", "bretschneider", "ittc", "issc", "jonswap"}
        Elevation spectrum of the ``spectrum`` signal (module docstring table).
    hs, tp, t1 : float
        Significant height [m], peak period [s], mean period [s] (thesis test sea: Hs 0.5 m,
        Tp 4 s).
    wind_speed : float
        U19.5 [m/s] (``pm_wind``).
    gamma : float
        JONSWAP peak enhancement.
    ship_mass, gm, slope_coefficient : float
        m [kg], GM [m] and r of the roll moment spectrum (thesis: 17 kg, 0.15 m; r = 1).
    seed, n_components : int
        Random-number seed and number of harmonic components of eq 2.36.
    omega_min, omega_max : float
        Synthesis band [rad/s] (default 0.1-2 Hz).
    gain : float
        Disturbance gain multiplier T_M (1, 1.25, 1.5 in the thesis's tests).
    amplitude : float
        Amplitude of chirp / sine / step [N·m] (before ``gain``).
    f_start, f_end, chirp_duration : float
        Chirp sweep [Hz], [Hz], [s].
    frequency : float
        Sine frequency [Hz].
    start_time : float
        Signal onset [s].
    """

    block = "wave"

    signal: str = param(
        "", "Excitation signal: spectrum (eq 2.36), chirp (Fig 5.5), sine, step, none",
        kind="string", choices=SIGNALS,
    )
    spectrum: str = param(
        "", "Wave spectrum for signal = spectrum (thesis §2.2, physics.md §3)",
        kind="string", choices=SPECTRA,
    )
    hs: float = param("m", "Significant wave height Hs = 4√m0", minimum=0.0)
    tp: float = param(
        "s", "Peak period Tp = 2π/ωp (pm, bretschneider, jonswap)", minimum=0.0,
        exclusive_minimum=True,
    )
    t1: float = param(
        "s", "Mean period T1 = 2π m0/m1 (ittc; issc uses f̄ = 1/T1)", minimum=0.0,
        exclusive_minimum=True,
    )
    wind_speed: float = param(
        "m/s", "Wind speed U at 19.5 m (pm_wind)", minimum=0.0, exclusive_minimum=True
    )
    gamma: float = param("", "JONSWAP peak enhancement γ (1-7)", minimum=1.0, maximum=7.0)
    ship_mass: float = param(
        "kg", "Ship mass m = ρ∇ in the roll moment spectrum (physics.md §3.5)", minimum=0.0
    )
    gm: float = param(
        "m", "Metacentric height GM in the roll moment spectrum (physics.md §3.5)", minimum=0.0
    )
    slope_coefficient: float = param(
        "", "Effective wave-slope coefficient r (physics.md §3.5; 1 = thesis eq 2.35)",
        minimum=0.0,
    )
    seed: int = param("", "Seed of the random phases and frequencies", kind="integer", minimum=0)
    n_components: int = param(
        "", "Number of harmonic components N (eq 2.36)", kind="integer", minimum=1
    )
    omega_min: float = param(
        "rad/s", "Lower edge of the synthesis band", minimum=0.0, exclusive_minimum=True
    )
    omega_max: float = param(
        "rad/s", "Upper edge of the synthesis band", minimum=0.0, exclusive_minimum=True
    )
    gain: float = param("", "Disturbance gain multiplier T_M (thesis §6)", minimum=0.0)
    amplitude: float = param("N.m", "Amplitude of the chirp / sine / step signals")
    f_start: float = param("Hz", "Chirp start frequency", minimum=0.0, exclusive_minimum=True)
    f_end: float = param("Hz", "Chirp end frequency", minimum=0.0, exclusive_minimum=True)
    chirp_duration: float = param(
        "s", "Chirp sweep duration (signal is 0 afterwards)", minimum=0.0,
        exclusive_minimum=True,
    )
    frequency: float = param("Hz", "Sine frequency", minimum=0.0)
    start_time: float = param("s", "Time at which the signal starts", minimum=0.0)

    def _check(self) -> None:
        if not self.omega_max > self.omega_min:
            raise self._fail(
                "omega_max", self.omega_max, f"must be > omega_min = {self.omega_min:g}"
            )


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


def elevation_spectrum(omega, p: WaveParams) -> np.ndarray:
    """Wave elevation spectrum S_ζ(ω) [m²·s/rad] selected by ``p.spectrum``."""
    kind = p.spectrum
    if kind == "pm":
        return pierson_moskowitz(omega, hs=p.hs, tp=p.tp)
    if kind == "bretschneider":
        return bretschneider(omega, hs=p.hs, tp=p.tp)
    if kind == "pm_wind":
        return pierson_moskowitz_wind(omega, wind_speed=p.wind_speed)
    if kind == "pm_hs":
        if p.hs == 0.0:
            return np.zeros_like(_omega(omega))
        return pierson_moskowitz_hs(omega, hs=p.hs)
    if kind == "ittc":
        return ittc(omega, hs=p.hs, t1=p.t1)
    if kind == "issc":
        return issc(omega, hs=p.hs, mean_frequency=1.0 / p.t1)
    return jonswap(omega, hs=p.hs, tp=p.tp, gamma=p.gamma)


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


def moment_spectrum(omega, p: WaveParams) -> np.ndarray:
    """Roll moment spectrum of the wave block, *without* the gain T_M [(N·m)²·s/rad]."""
    return roll_moment_spectrum(
        omega, elevation_spectrum(omega, p), p.ship_mass, p.gm, p.slope_coefficient
    )


# ---------------------------------------------------------------------------- synthesis
@dataclasses.dataclass(frozen=True, eq=False)
class Realisation:
    """One seeded realisation of eq 2.36: ``τ(t) = Σ aᵢ cos(ωᵢ t + ψᵢ)`` (gain included).

    Attributes
    ----------
    frequencies : ndarray
        ωᵢ [rad/s], one uniformly random point inside each equal bin.
    amplitudes : ndarray
        aᵢ = T_M √(2 S_τ(ωᵢ) Δω) [N·m].
    phases : ndarray
        ψᵢ [rad].
    bin_width : float
        Δω [rad/s].
    """

    frequencies: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray
    bin_width: float

    @property
    def variance(self) -> float:
        """Time-average variance Σ aᵢ²/2 [(N·m)²] of the realisation."""
        return float(0.5 * np.sum(self.amplitudes**2))


@functools.lru_cache(maxsize=32)
def realisation(p: WaveParams) -> Realisation:
    """The (cached) harmonic components of the ``spectrum`` signal for parameters ``p``.

    Random numbers: ``rng = numpy.random.default_rng(p.seed)``; first ``n_components``
    uniform in-bin offsets, then ``n_components`` phases in [0, 2π).
    """
    n = p.n_components
    width = (p.omega_max - p.omega_min) / n
    rng = np.random.default_rng(p.seed)
    offsets = rng.uniform(0.0, 1.0, n)
    phases = rng.uniform(0.0, 2.0 * math.pi, n)
    frequencies = p.omega_min + (np.arange(n) + offsets) * width
    amplitudes = p.gain * np.sqrt(2.0 * moment_spectrum(frequencies, p) * width)
    for array in (frequencies, amplitudes, phases):
        array.setflags(write=False)
    return Realisation(frequencies, amplitudes, phases, width)


_CHUNK = 4096


def _spectrum_signal(tau, p: WaveParams):
    rel = realisation(p)
    if np.ndim(tau) == 0:
        return float(rel.amplitudes @ np.cos(rel.frequencies * tau + rel.phases))
    flat = np.ravel(tau)
    out = np.empty(flat.shape)
    for start in range(0, flat.size, _CHUNK):  # bounded memory: CHUNK x n_components
        block = flat[start:start + _CHUNK]
        out[start:start + _CHUNK] = np.cos(
            np.multiply.outer(block, rel.frequencies) + rel.phases
        ) @ rel.amplitudes
    return out.reshape(np.shape(tau))


def tau_wave(t, p: WaveParams):
    """Roll excitation moment τ_wave(t) [N·m]; scalar ``t`` gives a float, arrays an array.

    Zero before ``start_time``; afterwards ``gain`` times the selected signal of
    ``t − start_time`` (see the module docstring).
    """
    scalar = np.ndim(t) == 0
    t_arr = np.asarray(t, dtype=float)
    tau = t_arr - p.start_time
    active = tau >= 0.0
    kind = p.signal
    if kind == "none":
        value = np.zeros_like(tau)
    elif kind == "spectrum":
        value = np.asarray(_spectrum_signal(float(tau) if scalar else tau, p))
    elif kind == "step":
        value = np.full_like(tau, p.gain * p.amplitude)
    elif kind == "sine":
        value = p.gain * p.amplitude * np.sin(2.0 * math.pi * p.frequency * tau)
    else:  # chirp: instantaneous frequency f_start + (f_end - f_start) tau / duration
        rate = (p.f_end - p.f_start) / p.chirp_duration
        phase = 2.0 * math.pi * (p.f_start * tau + 0.5 * rate * tau * tau)
        value = p.gain * p.amplitude * np.sin(phase)
        active = active & (tau <= p.chirp_duration)
    value = np.where(active, value, 0.0)
    return float(value) if scalar else value


def outputs(t: float, p: WaveParams) -> np.ndarray:
    """``[tau_wave]`` at time ``t`` [N·m] (the :class:`~gyrostab.block.SourceBlock` API)."""
    if p.signal == "spectrum" and t >= p.start_time:  # fast scalar path
        rel = realisation(p)
        return np.array(
            [float(rel.amplitudes @ np.cos(rel.frequencies * (t - p.start_time) + rel.phases))]
        )
    return np.array([tau_wave(float(t), p)])


#: Samples per chunk of :class:`GridSynthesis` (its basis holds chunk x 2 n_components floats).
#: Small enough that the chunk's matrix product stays below OpenBLAS's threading threshold:
#: a threaded product of a few hundred kB stalls on a loaded 2-core machine (measured 2-17 ms
#: per 512-sample chunk of the 633-component sea, against ~0.1 ms per 128-sample chunk).
GRID_CHUNK = 128
#: Bound on the first-order correction error of :class:`GridSynthesis`, relative to the
#: realisation's RMS: a query this close to a grid point uses value + slope there.
_GRID_CORRECTION_ERROR = 1e-14
#: Grid points computed on each side of a chunk for the central-difference slope.
_PAD = 2
#: Chunks per anchor of :class:`GridSynthesis`'s phasors (z of the anchor chunk is computed
#: directly, the others by one rotation from it).
_ANCHOR_SPAN = 64


def _grid_tolerance(rel: Realisation, h: float) -> float:
    """Largest ``|t - grid point|`` [s] served by value + slope (:class:`GridSynthesis`).

    The correction ``value + δ slope`` errs by at most ``½ δ² Σ|a| ω²`` (the neglected second
    order) plus ``δ`` times the slope's error: the five-point difference's truncation
    ``h⁴/30 Σ|a| ω⁵`` and its rounding, ``1.5/h`` times the values' worst-case matrix-product
    rounding ``2 n ε Σ|a|``. ``δ`` is bounded so that both halves stay below half of
    ``_GRID_CORRECTION_ERROR`` RMS (and below ``1e-6 h``).
    """
    a, w = np.abs(rel.amplitudes), rel.frequencies
    budget = 0.5 * _GRID_CORRECTION_ERROR * math.sqrt(rel.variance)
    curvature = float(np.sum(a * w**2))
    rounding = 2 * w.size * np.finfo(float).eps * float(np.sum(a))
    slope_error = h**4 / 30.0 * float(np.sum(a * w**5)) + 1.5 * rounding / h
    return min(1e-6 * h, math.sqrt(2.0 * budget / curvature), budget / slope_error)


class GridSynthesis:
    """``τ_wave(t)`` for a uniform grid ``t = start_time + k h``, synthesised ahead in chunks.

    For the ``"spectrum"`` signal the chunk of samples ``k = c B + j`` (``j < B``,
    ``B = GRID_CHUNK``) is ``Re(E z_c)`` with ``E[j, i] = exp(i ω_i j h)`` (fixed) and
    ``z_c,i = a_i exp(i (ω_i c B h + ψ_i))``: one matrix-vector product per B samples instead
    of n_components cosines per sample. ``z_c`` is computed directly every
    ``_ANCHOR_SPAN`` chunks and rotated from there by the fixed ``exp(i ω_i m B h)`` (and
    the few-ulp rest of ``c B h``). The slope at each sample is the five-point central
    difference of the values (``E`` has two extra rows at each end). A query at
    ``τ = t − start_time`` within ``tol`` of the grid point ``k h`` returns
    ``value_k + (τ − k h) slope_k`` (``tol``, :func:`_grid_tolerance`, keeps the error of
    that correction below ``1e-14`` of the RMS); any other ``t`` (and every other signal)
    is evaluated directly by :func:`outputs`. Agreement with the sum of cosines of eq 2.36:
    within 1e-12 of the RMS (tests/unit/test_wave.py).

    A pure function of ``t``: which chunk is cached never changes a value, so an FMU holding
    one needs no extra state. :attr:`sample` is the same function returning ``[τ_wave(t)]``
    (the :class:`~gyrostab.block.SourceBlock` ``grid_outputs`` callable).

    Parameters
    ----------
    p : WaveParams
    h : float
        Grid step [s], > 0.
    """

    __slots__ = ("p", "h", "tolerance", "sample", "_basis", "_omega", "_amplitudes",
                 "_phases", "_span", "_shift", "_anchor")

    def __init__(self, p: WaveParams, h: float) -> None:
        self.p = p
        self.h = float(h)
        self.tolerance = -1.0  # no grid path
        if p.signal == "spectrum" and p.gain != 0.0:
            rel = realisation(p)
            self._omega = rel.frequencies
            self._amplitudes = rel.amplitudes
            self._phases = rel.phases
            # rows j = -2 .. B + 1 of the chunk: its B samples and two on each side for the slope
            rows = np.arange(-_PAD, GRID_CHUNK + _PAD) * self.h
            rotation = np.exp(1j * np.multiply.outer(rows, self._omega))
            # Re(E z) = sum_i Re(E_i) Re(z_i) - Im(E_i) Im(z_i): columns interleaved as the
            # real and imaginary parts of a complex vector's float view
            basis = np.empty((rows.size, 2 * self._omega.size))
            basis[:, 0::2] = rotation.real
            basis[:, 1::2] = -rotation.imag
            self._basis = basis
            # z of chunk c = z of its anchor chunk A (c = A + m, A a multiple of _ANCHOR_SPAN)
            # times exp(i ω m B h): one complex product per chunk instead of n exponentials
            span = np.arange(_ANCHOR_SPAN) * (GRID_CHUNK * self.h)
            self._span = span.tolist()
            self._shift = np.exp(1j * np.multiply.outer(span, self._omega))
            self.tolerance = _grid_tolerance(rel, self.h)
        self._anchor: tuple[int, np.ndarray | None] = (-1, None)
        self.sample = self._sampler()

    def _fill(self, chunk: int) -> tuple[list[float], list[float]]:
        """Values and slopes of the grid points ``k = chunk B + j``, ``j < B``."""
        anchor, m = divmod(chunk, _ANCHOR_SPAN)
        t_anchor = anchor * _ANCHOR_SPAN * GRID_CHUNK * self.h
        if self._anchor[0] != anchor:
            self._anchor = (anchor, self._amplitudes * np.exp(
                1j * (self._omega * t_anchor + self._phases)))
        z = self._anchor[1] * self._shift[m]
        # the chunk starts at t0 = c B h; t0 - t_anchor is exact (Sterbenz) and differs from the
        # shift's m B h by a few ulp: rotate by that too, to first order (error (ω ε)² ~ 1e-24)
        excess = (chunk * GRID_CHUNK * self.h - t_anchor) - self._span[m]
        if excess != 0.0:
            z = z + (excess * self._omega) * (1j * z)
        v = self._basis @ z.view(np.float64)  # Re(E z), rows j = -2 .. B + 1
        slopes = (v[:-4] - v[4:] + 8.0 * (v[3:-1] - v[1:-3])) * (1.0 / (12.0 * self.h))
        return v[_PAD:-_PAD].tolist(), slopes.tolist()

    def _sampler(self) -> Callable[[float], list[float]]:
        """The closure ``t -> [τ_wave(t)]`` over the chunk in use (see the class docstring)."""
        p, h, tol, start = self.p, self.h, self.tolerance, self.p.start_time
        direct = outputs
        if tol <= 0.0:
            return lambda t: [float(direct(t, p)[0])]
        size = GRID_CHUNK
        offsets = [j * h for j in range(size)]  # j h, as the grid point's time in its chunk
        fill = self._fill
        base, t0 = -2 * size, 0.0  # first grid index and start time of the chunk in use
        values: list[float] = []
        slopes: list[float] = []

        def sample(t: float) -> list[float]:
            nonlocal base, t0, values, slopes
            tau = t - start
            if tau >= 0.0:
                k = int(tau / h + 0.5)
                j = k - base
                if 0 <= j < size:
                    delta = (tau - t0) - offsets[j]
                    if -tol <= delta <= tol:
                        return [values[j] + delta * slopes[j]]
                else:
                    chunk, j = divmod(k, size)
                    delta = (tau - chunk * size * h) - offsets[j]
                    if -tol <= delta <= tol:
                        values, slopes = fill(chunk)
                        base, t0 = chunk * size, chunk * size * h
                        return [values[j] + delta * slopes[j]]
            return [float(direct(t, p)[0])]

        return sample

    def __call__(self, t: float) -> float:
        """``τ_wave(t)`` [N·m] (see the class docstring)."""
        return self.sample(t)[0]


#: (id(p), h) -> GridSynthesis; the stored p keeps the id valid. Shared by all instances.
_GRIDS: dict[tuple[int, float], GridSynthesis] = {}


def grid_synthesis(p: WaveParams, h: float) -> GridSynthesis:
    """The (cached) :class:`GridSynthesis` of ``p`` for grid step ``h`` [s]."""
    key = (id(p), float(h))
    grid = _GRIDS.get(key)
    if grid is None or grid.p is not p:
        if len(_GRIDS) > 16:
            _GRIDS.clear()
        grid = _GRIDS[key] = GridSynthesis(p, h)
    return grid


def grid_outputs(p: WaveParams, h: float):
    """``t -> [tau_wave(t)]`` for the grid of step ``h`` (the SourceBlock ``grid_outputs``)."""
    return grid_synthesis(p, h).sample


BLOCK = SourceBlock(name="wave", params=WaveParams, output_names=("tau_wave",), outputs=outputs,
                    grid_outputs=grid_outputs)
