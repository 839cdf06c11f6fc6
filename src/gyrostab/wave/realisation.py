"""Wave block parameters and signals: the seeded realisation of eq 2.36 and ``tau_wave(t)``.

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
Tp = T1/0.772 = 5.18 s); the wave set ``tp_reading`` (``spectrum = "pm"``, thesis cases ``*_tp``)
as the peak period. Why, and the effect on the thesis's comparison figures:
docs/wave-model.md.

Other signals: ``chirp`` (linear sweep ``f_start`` → ``f_end`` over ``chirp_duration``, then
0; thesis Fig 5.5), ``sine`` (``frequency``), ``step`` and ``none``. Every signal is zero before
``start_time``, runs on ``t − start_time`` afterwards and is multiplied by ``gain`` (T_M).

The spectra are in :mod:`gyrostab.wave.spectra`, the block and its grid fast path in
:mod:`gyrostab.wave` and :mod:`gyrostab.wave.grid`.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ..schema import BlockParams, param
from .spectra import (
    bretschneider,
    issc,
    ittc,
    jonswap,
    pierson_moskowitz,
    pierson_moskowitz_hs,
    pierson_moskowitz_wind,
    roll_moment_spectrum,
)

__all__ = [
    "WaveParams",
    "SIGNALS",
    "SPECTRA",
    "elevation_spectrum",
    "moment_spectrum",
    "Realisation",
    "realisation",
    "tau_wave",
    "outputs",
]

SIGNALS = ("spectrum", "chirp", "sine", "step", "none")
SPECTRA = ("pm", "pm_wind", "pm_hs", "bretschneider", "ittc", "issc", "jonswap")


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
            return np.zeros_like(np.asarray(omega, dtype=float))
        return pierson_moskowitz_hs(omega, hs=p.hs)
    if kind == "ittc":
        return ittc(omega, hs=p.hs, t1=p.t1)
    if kind == "issc":
        return issc(omega, hs=p.hs, mean_frequency=1.0 / p.t1)
    return jonswap(omega, hs=p.hs, tp=p.tp, gamma=p.gamma)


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
