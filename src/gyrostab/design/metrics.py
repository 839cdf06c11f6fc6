"""Performance metrics of the thesis (§1.2, §6): RMS / MAX in a window, roll reduction and
the spectral "power" comparison of damped and undamped roll.

Definitions
-----------
* :func:`rms` is the root mean square *about zero*, ``√(mean(y²))`` over the samples with
  ``t0 <= t <= t1`` (the thesis's "RMS" of roll and precession angles, Tables 6.2-6.6). It is
  not the standard deviation: a precession drift counts.
* :func:`peak` is ``max |y|`` over the same samples (the tables' "|θ| MAX").
* :func:`roll_reduction` is ``100 (1 − σ_ctrl/σ_unctrl)`` % from RMS values (physics.md §5,
  Perez 2005); :func:`variance_reduction` ``100 (1 − σ_ctrl²/σ_unctrl²)`` % = the spectral-area
  form.
* :func:`power_area` is the area under the one-sided power spectral density of the windowed,
  mean-removed signal, ``∫ P(f) df`` with ``P`` from :func:`scipy.signal.welch` (default) or
  :func:`scipy.signal.periodogram`; by Parseval it equals the signal's variance.
  :func:`psd_area_ratio` is ``power_area(damped) / power_area(undamped)``: 1 for a signal with
  itself, 0.25 for half its amplitude, ``(1 − RR/100)²`` in terms of roll reduction.
* :func:`fft_area` reproduces the thesis's figure of merit (§6.3, Figs 6.8/6.10: "the area
  under the curve (power) for the undamped signal is 0.3890 ..."), read as the area under the
  single-sided FFT *amplitude* spectrum ``A(f) = 2|Y(f)|/N`` (MATLAB's ``fft`` recipe),
  ``Σ A(f) Δf``. Unlike :func:`power_area` it scales with the amplitude (half amplitude gives
  0.5) and, for broadband signals, with the record length; the thesis gives no unit or
  window, so it is comparable with the thesis's numbers only in ratio.
  :func:`fft_area_ratio` = ``fft_area(damped) / fft_area(undamped)`` over
  ``0 <= f <= FFT_AREA_BAND_HZ`` is THE figure judged against the thesis goal
  ``GOAL_FFT_AREA_RATIO`` = 0.15 (:func:`meets_goal`); the thesis's own 0.0389/0.3890 = 0.100
  (Fig 6.8) is this ratio.

Verdict band
------------
The FFT area is integrated up to ``FFT_AREA_BAND_HZ`` = 2 Hz: the band holds the wave
excitation (default sea 0.1-2 Hz, ``wave.toml``), the open-loop roll resonance of the rig
(0.82 Hz) and the PV-PI closed-loop resonance (1.32 Hz). Above it the roll is sensor-noise
response whose amplitude spectrum is flat; since the area of a flat amplitude floor grows with
the bandwidth, integrating to the Nyquist frequency (500 Hz) lets noise set the ratio
(docs/report.md gives the measured band dependence).

All functions take sample times ``t`` [s] and values ``y`` (any unit; the ``*_deg`` helpers
convert radians to degrees for the thesis tables).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError

__all__ = [
    "FFT_AREA_BAND_HZ",
    "GOAL_FFT_AREA_RATIO",
    "select_window",
    "rms",
    "peak",
    "roll_reduction",
    "variance_reduction",
    "window_stats",
    "power_spectrum",
    "power_area",
    "psd_area_ratio",
    "fft_amplitude_spectrum",
    "fft_area",
    "fft_area_ratio",
    "meets_goal",
]

#: Upper limit [Hz] of the band over which the verdict's FFT areas are integrated.
FFT_AREA_BAND_HZ: float = 2.0
#: Thesis goal (§1.2): damped / undamped roll FFT area below this.
GOAL_FFT_AREA_RATIO: float = 0.15

Window = Sequence[float] | None


def _fail(name: str, value: object, reason: str) -> ParameterError:
    return ParameterError("metrics", name, value, reason)


def select_window(t, y, window: Window = None) -> tuple[np.ndarray, np.ndarray]:
    """The samples of ``(t, y)`` with ``t0 <= t <= t1`` (all samples if ``window`` is None).

    Raises
    ------
    ParameterError
        (block ``"metrics"``) if ``t`` and ``y`` differ in length, are not 1-D, contain
        NaN/inf, or the window is malformed or holds fewer than 2 samples.
    """
    t_arr = np.asarray(t, dtype=float)
    y_arr = np.asarray(y, dtype=float)
    if t_arr.ndim != 1 or y_arr.ndim != 1 or t_arr.shape != y_arr.shape:
        raise _fail("y", y_arr.shape, f"t and y must be 1-D of equal length (t: {t_arr.shape})")
    if not (np.all(np.isfinite(t_arr)) and np.all(np.isfinite(y_arr))):
        raise _fail("y", "non-finite", "t and y must be finite")
    if window is None:
        mask = np.ones(t_arr.shape, dtype=bool)
    else:
        if len(window) != 2 or not window[0] < window[1]:
            raise _fail("window", window, "must be (t0, t1) with t0 < t1")
        mask = (t_arr >= window[0] - 1e-12) & (t_arr <= window[1] + 1e-12)
    if np.count_nonzero(mask) < 2:
        raise _fail("window", window, "holds fewer than 2 samples")
    return t_arr[mask], y_arr[mask]


def rms(t, y, window: Window = None) -> float:
    """Root mean square about zero, ``√(mean(y²))``, over the window (thesis Tables 6.2-6.6).

    Parameters
    ----------
    t : array_like
        Sample times [s] (any spacing; samples are weighted equally).
    y : array_like
        Signal (unit preserved).
    window : (float, float), optional
        ``(t0, t1)`` [s], inclusive.
    """
    _, values = select_window(t, y, window)
    return float(np.sqrt(np.mean(values * values)))


def peak(t, y, window: Window = None) -> float:
    """Largest magnitude ``max |y|`` over the window (the thesis's "|θ| MAX")."""
    _, values = select_window(t, y, window)
    return float(np.max(np.abs(values)))


def roll_reduction(controlled_rms: float, uncontrolled_rms: float) -> float:
    """Roll reduction ``100 (1 − σ_ctrl / σ_unctrl)`` [%] from RMS values (physics.md §5)."""
    if not uncontrolled_rms > 0:
        raise _fail("uncontrolled_rms", uncontrolled_rms, "must be > 0")
    return 100.0 * (1.0 - controlled_rms / uncontrolled_rms)


def variance_reduction(controlled_rms: float, uncontrolled_rms: float) -> float:
    """Spectral-area (variance) reduction ``100 (1 − σ_ctrl² / σ_unctrl²)`` [%]."""
    if not uncontrolled_rms > 0:
        raise _fail("uncontrolled_rms", uncontrolled_rms, "must be > 0")
    return 100.0 * (1.0 - (controlled_rms / uncontrolled_rms) ** 2)


def window_stats(t, roll, precession, window: Window = None) -> dict[str, float]:
    """RMS and MAX of roll and precession in degrees, keyed like ``ThesisCase.thesis``.

    Parameters
    ----------
    t : array_like
        Sample times [s].
    roll, precession : array_like
        Roll φ and precession α [rad].
    window : (float, float), optional
        Operation window ``(t0, t1)`` [s] (e.g. ``ThesisCase.window``).

    Returns
    -------
    dict
        ``roll_rms_deg``, ``roll_max_deg``, ``precession_rms_deg``, ``precession_max_deg``.
    """
    deg = 180.0 / math.pi
    return {
        "roll_rms_deg": deg * rms(t, roll, window),
        "roll_max_deg": deg * peak(t, roll, window),
        "precession_rms_deg": deg * rms(t, precession, window),
        "precession_max_deg": deg * peak(t, precession, window),
    }


def _sample_rate(t: np.ndarray) -> float:
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise _fail("t", dt, "spectra need uniformly spaced, increasing sample times")
    return 1.0 / dt


def power_spectrum(
    t, y, window: Window = None, method: str = "welch", segment_duration: float = 20.0
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided power spectral density of the windowed, mean-removed signal.

    Parameters
    ----------
    t, y : array_like
        Uniformly sampled signal.
    window : (float, float), optional
        Time window [s].
    method : {"welch", "periodogram"}
        :func:`scipy.signal.welch` (Hann segments of ``segment_duration``, 50 % overlap) or a
        single boxcar :func:`scipy.signal.periodogram`.
    segment_duration : float
        Welch segment length [s] (clipped to the window length); sets the resolution 1/T.

    Returns
    -------
    f : ndarray
        Frequencies [Hz].
    psd : ndarray
        PSD [unit²/Hz]; ``∫ psd df`` = variance.
    """
    from scipy import signal as sps  # here: importing it costs a run summary ~0.5 s

    times, values = select_window(t, y, window)
    fs = _sample_rate(times)
    if method == "welch":
        nperseg = int(min(values.size, max(8, round(segment_duration * fs))))
        return sps.welch(values, fs=fs, nperseg=nperseg, detrend="constant")
    if method == "periodogram":
        return sps.periodogram(values, fs=fs, detrend="constant")
    raise _fail("method", method, "must be 'welch' or 'periodogram'")


def _band_integral(f: np.ndarray, values: np.ndarray, f_max: float | None) -> float:
    if f_max is not None:
        keep = f <= f_max
        f, values = f[keep], values[keep]
    if f.size < 2:
        raise _fail("f_max", f_max, "leaves fewer than 2 spectral lines")
    return float(np.trapezoid(values, f))


def power_area(
    t, y, window: Window = None, method: str = "welch", f_max: float | None = None,
    segment_duration: float = 20.0,
) -> float:
    """Area under the PSD, ``∫₀^f_max P(f) df`` [unit²] (= variance for ``f_max=None``)."""
    f, psd = power_spectrum(t, y, window, method, segment_duration)
    return _band_integral(f, psd, f_max)


def psd_area_ratio(
    t, damped, undamped, window: Window = None, method: str = "welch",
    f_max: float | None = None, undamped_t=None, undamped_window: Window = None,
    segment_duration: float = 20.0,
) -> float:
    """PSD-area ratio ``power_area(damped) / power_area(undamped)`` (thesis §1.2, §6.3; a
    second figure: the goal is judged on :func:`fft_area_ratio`).

    ``undamped_t`` / ``undamped_window`` default to ``t`` / ``window`` (two runs on the same
    grid); the thesis compares the operation window of each run.
    """
    t_u = t if undamped_t is None else undamped_t
    w_u = window if undamped_window is None else undamped_window
    reference = power_area(t_u, undamped, w_u, method, f_max, segment_duration)
    if not reference > 0:
        raise _fail("undamped", reference, "has zero power in the window")
    return power_area(t, damped, window, method, f_max, segment_duration) / reference


def fft_amplitude_spectrum(t, y, window: Window = None) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided FFT amplitude spectrum ``A(f) = 2|Y(f)|/N`` (A(0) = |Y(0)|/N).

    A sine of amplitude a on an FFT bin gives A = a at its frequency. No mean removal
    (the thesis's recipe).
    """
    times, values = select_window(t, y, window)
    fs = _sample_rate(times)
    n = values.size
    spectrum = np.abs(np.fft.rfft(values)) / n
    spectrum[1:] *= 2.0
    if n % 2 == 0:
        spectrum[-1] /= 2.0  # the Nyquist line is not doubled
    return np.fft.rfftfreq(n, d=1.0 / fs), spectrum


def fft_area(t, y, window: Window = None, f_max: float | None = None) -> float:
    """The thesis's "area under the FFT curve": ``∫ A(f) df`` of :func:`fft_amplitude_spectrum`.

    Units of y times Hz; depends on the record length for broadband signals (see the module
    docstring). ``f_max`` limits the band [Hz].
    """
    f, amplitude = fft_amplitude_spectrum(t, y, window)
    return _band_integral(f, amplitude, f_max)


def fft_area_ratio(
    t, damped, undamped, window: Window = None, f_max: float | None = FFT_AREA_BAND_HZ, *,
    undamped_t=None, undamped_window: Window = None,
) -> float:
    """The thesis's figure of merit: ``fft_area(damped) / fft_area(undamped)`` over
    ``0 <= f <= f_max`` (default :data:`FFT_AREA_BAND_HZ`; ``None`` = up to Nyquist).

    ``undamped_t`` / ``undamped_window`` default to ``t`` / ``window``. Both windows must hold
    the same number of samples at the same rate: the FFT area of a broadband signal depends on
    the record length, so only equal records give a meaningful ratio.

    Raises
    ------
    ParameterError
        (block ``"metrics"``) for records of different length or rate, a zero undamped area,
        or a band with fewer than 2 spectral lines.
    """
    t_u = t if undamped_t is None else undamped_t
    w_u = window if undamped_window is None else undamped_window
    t_d_win, _ = select_window(t, damped, window)
    t_u_win, _ = select_window(t_u, undamped, w_u)
    if t_d_win.size != t_u_win.size or not math.isclose(
            _sample_rate(t_d_win), _sample_rate(t_u_win), rel_tol=1e-9):
        raise _fail("undamped_t", t_u_win.size,
                    f"the undamped record must match the damped one ({t_d_win.size} samples "
                    "at the same rate)")
    reference = fft_area(t_u, undamped, w_u, f_max)
    if not reference > 0:
        raise _fail("undamped", reference, "has a zero FFT area in the window")
    return fft_area(t, damped, window, f_max) / reference


def meets_goal(ratio: float, goal: float = GOAL_FFT_AREA_RATIO) -> bool:
    """The thesis verdict: ``ratio < goal`` for an :func:`fft_area_ratio` (goal 0.15).

    Raises
    ------
    ParameterError
        If ``ratio`` is not a finite number >= 0.
    """
    if not (math.isfinite(ratio) and ratio >= 0.0):
        raise _fail("ratio", ratio, "must be a finite FFT-area ratio >= 0")
    return bool(ratio < goal)
