"""PNG plots of a gyrostabilizer co-simulation run (matplotlib, Agg backend).

Four figures, as in the thesis's chapter 6 (Figs 6.1-6.8), each titled with the system, the
parameter set and the overrides (``context``) so that it can be pasted into a report:

* ``roll.png`` – ship roll angle φ (``ship.roll``) [deg] against time, the undamped baseline
  of the same sea behind it, the controller enable time and the operation window marked;
* ``precession.png`` – precession angle α (``motor.precession``) [deg], same markings, with
  the controller's braking angle and the gimbal's end stops (``limits``);
* ``current.png`` – the precession motor's current (``motor.current``) [A] with its limit;
* ``spectra.png`` – one-sided amplitude spectra of roll and precession in the operation window,
  damped against baseline (Fig 6.8 compares FFTs the same way), with the verdict's band, the
  FFT-area and PSD-area ratios and the 0.15 goal (``figures``, a run summary).

Signals are in SI units (radians) in the results and converted to degrees only here.
Time series are drawn from their envelope (:func:`envelope`: the first and last sample, and
the minimum and maximum of every bucket of samples, :data:`PLOT_BUCKETS` buckets, several
per pixel column), the same picture as every sample at a fraction of the drawing time;
spectra are drawn up to the plotted frequency only.
The functions take any object with ``.time`` (1-D array [s]), ``.names`` and ``result[name]``,
so :class:`cosim.SimulationResult` and simple test doubles both work.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ROLL",
    "PRECESSION",
    "CURRENT",
    "LIMIT_NAMES",
    "amplitude_spectrum",
    "envelope",
    "preload",
    "PLOT_BUCKETS",
    "plot_time_series",
    "plot_spectra",
    "plot_run",
    "run_context",
]

#: Variable holding the ship roll angle φ [rad].
ROLL = "ship.roll"
#: Variable holding the precession (gimbal) angle α [rad].
PRECESSION = "motor.precession"
#: Variable holding the precession motor's current [A].
CURRENT = "motor.current"
#: The parameters drawn as limits: ``limits`` keys of :func:`plot_run` (SI: rad, rad, A).
LIMIT_NAMES = {"braking": "controller.precession_limit", "end_stop": "motor.stop_angle",
               "current": "motor.current_limit"}

_DAMPED_COLOUR = "tab:blue"
_BASELINE_COLOUR = "tab:gray"
_MAX_PLOTTED_FREQUENCY = 3.0  # [Hz]; past the verdict band (0-2 Hz), so its edge shows
#: Buckets of a time series' envelope: 3 per pixel column of the 10 in x 110 dpi figures.
PLOT_BUCKETS = 3300


def preload() -> None:
    """Import matplotlib now (a process that will plot, while it waits)."""
    _pyplot()


def _pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported at the first plot: the names of this
    module cost no matplotlib import)."""
    import matplotlib

    matplotlib.use("Agg")  # never needs a display; must precede pyplot
    import matplotlib.pyplot as plt

    return plt


def _has(result: Any, name: str) -> bool:
    return result is not None and name in tuple(result.names)


def _time(result: Any) -> np.ndarray:
    return np.asarray(result.time, dtype=float)


def amplitude_spectrum(
    time: np.ndarray, signal: np.ndarray, window: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of a uniformly sampled signal.

    Parameters
    ----------
    time : ndarray
        Sample times [s], uniformly spaced.
    signal : ndarray
        Samples (any unit; the spectrum has the same unit).
    window : (t0, t1), optional
        Only samples with ``t0 <= t <= t1`` are used [s].

    Returns
    -------
    frequency : ndarray
        Frequencies [Hz], ``0 .. f_Nyquist``.
    amplitude : ndarray
        ``2 |X_k| / N`` (``|X_0| / N`` at DC), so a sine of amplitude A shows a peak of
        height A at its frequency when it falls on a bin.

    Notes
    -----
    This is a display helper only. The thesis's performance figure (the FFT-area ratio, area under
    the Fourier transform) is computed by :mod:`gyrostab.design.metrics`.
    """
    time = np.asarray(time, dtype=float)
    signal = np.asarray(signal, dtype=float)
    if window is not None:
        keep = (time >= window[0]) & (time <= window[1])
        time, signal = time[keep], signal[keep]
    n = signal.size
    if n < 2:
        return np.zeros(0), np.zeros(0)
    dt = (time[-1] - time[0]) / (n - 1)
    spectrum = np.abs(np.fft.rfft(signal)) / n
    spectrum[1:] *= 2.0
    if n % 2 == 0:
        spectrum[-1] /= 2.0  # the Nyquist bin has no mirror image
    return np.fft.rfftfreq(n, dt), spectrum


def envelope(time: np.ndarray, signal: np.ndarray, buckets: int = PLOT_BUCKETS
              ) -> tuple[np.ndarray, np.ndarray]:
    """The samples a line plot of ``signal`` against ``time`` shows at ``buckets`` columns.

    Parameters
    ----------
    time, signal : ndarray
        Samples in time order (same length).
    buckets : int
        Consecutive groups of equal sample count; a signal of at most ``2 * buckets``
        samples is returned whole.

    Returns
    -------
    time, signal : ndarray
        The first and the last sample and, in each bucket, the samples of its minimum and of
        its maximum, in time order (a subset of the input: no value is made up).
    """
    time = np.asarray(time, dtype=float)
    signal = np.asarray(signal, dtype=float)
    n = signal.size
    if n <= 2 * buckets:
        return time, signal
    per = n // buckets
    full = per * buckets
    blocks = signal[:full].reshape(buckets, per)
    low, high = blocks.argmin(axis=1), blocks.argmax(axis=1)
    start = np.arange(buckets) * per
    keep = np.concatenate([[0], start + np.minimum(low, high), start + np.maximum(low, high),
                           np.arange(full, n), [n - 1]])
    keep = np.unique(keep)  # sorted: time order; a flat bucket gives one sample
    return time[keep], signal[keep]


def _mark_operation(ax: Any, enable_time: float | None, window: tuple[float, float] | None) -> None:
    if window is not None:
        ax.axvspan(window[0], window[1], color="tab:green", alpha=0.08, label="operation window")
    if enable_time is not None:
        ax.axvline(enable_time, color="tab:red", linestyle="--", linewidth=1.0,
                   label=f"controller on ({enable_time:g} s)")


def plot_time_series(
    result: Any,
    name: str,
    path: str | Path,
    *,
    baseline: Any = None,
    enable_time: float | None = None,
    window: tuple[float, float] | None = None,
    ylabel: str | None = None,
    title: str | None = None,
    context: str | None = None,
    limits: Sequence[tuple[float, str, str]] = (),
    to_display: Any = np.degrees,
) -> Path:
    """Plot one variable against time and save it as PNG (angles: rad → deg).

    Parameters
    ----------
    result : SimulationResult-like
        The (damped) run.
    name : str
        Variable to plot, e.g. ``"ship.roll"``.
    path : str or Path
        Output PNG file.
    baseline : SimulationResult-like, optional
        Undamped run of the same sea, drawn behind in grey.
    enable_time : float, optional
        Time the controller is switched on [s] (dashed red line).
    window : (t0, t1), optional
        Operation window [s] (shaded).
    ylabel, title : str, optional
        Axis label and title.
    context : str, optional
        The run (system, set, overrides) as the figure's first title line.
    limits : sequence of (value, label, colour)
        Horizontal lines at ±value (display units), e.g. the braking angle.
    to_display : callable
        SI → display units (default :func:`numpy.degrees`; identity for a current).

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    try:
        if _has(baseline, name):
            ax.plot(*envelope(_time(baseline), to_display(baseline[name])),
                    color=_BASELINE_COLOUR, linewidth=0.8, label="undamped (controller off)")
        ax.plot(*envelope(_time(result), to_display(result[name])), color=_DAMPED_COLOUR,
                linewidth=0.9, label="gyrostabilized")
        _mark_operation(ax, enable_time, window)
        for value, label, colour in limits:
            ax.axhline(value, color=colour, linestyle=":", linewidth=1.0, label=label)
            ax.axhline(-value, color=colour, linestyle=":", linewidth=1.0)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel or f"{name} [deg]")
        ax.set_title(title or name, loc="left")
        if context:
            fig.suptitle(context, x=0.01, ha="left", fontsize="medium")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3, fontsize="small",
                  frameon=False)
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def _plotted(frequency: np.ndarray, amplitude: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The spectrum up to the first line above the plotted frequency range."""
    last = int(np.searchsorted(frequency, _MAX_PLOTTED_FREQUENCY, side="right")) + 1
    return frequency[:last], amplitude[:last]


def plot_spectra(
    result: Any,
    path: str | Path,
    *,
    names: Sequence[tuple[str, str]] = ((ROLL, "roll φ"), (PRECESSION, "precession α")),
    baseline: Any = None,
    window: tuple[float, float] | None = None,
    baseline_names: Sequence[str] = (ROLL,),
    context: str | None = None,
    figures: Mapping[str, Any] | Callable[[], Mapping[str, Any]] | None = None,
) -> Path:
    """Amplitude spectra [deg] in the operation window, damped against baseline, as PNG.

    Parameters
    ----------
    result : SimulationResult-like
        The (damped) run.
    path : str or Path
        Output PNG file.
    names : sequence of (variable, label)
        One subplot per variable present in ``result``.
    baseline : SimulationResult-like, optional
        Undamped run of the same sea.
    window : (t0, t1), optional
        Time window of the spectra [s] (default: the whole run).
    baseline_names : sequence of str
        Variables whose baseline spectrum is drawn (default roll only: with the controller
        off the precession is zero).
    context : str, optional
        The run (system, set, overrides) as the figure's first title line.
    figures : mapping or callable, optional
        A run summary (:func:`cosim.studies.summary.summarize`): its ``fft_area_ratio``,
        ``psd_area_ratio``, ``fft_area_band_hz``, ``goal_fft_area_ratio`` and ``passed`` are
        written on the roll spectrum, and the band is shaded. A function returning it is
        called once the spectra are computed, before anything is drawn.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    present = [(n, label) for n, label in names if _has(result, n)]
    spectra = [(_plotted(*amplitude_spectrum(_time(baseline), np.degrees(baseline[name]),
                                             window))
                if name in baseline_names and _has(baseline, name) else None,
                _plotted(*amplitude_spectrum(_time(result), np.degrees(result[name]), window)))
               for name, _label in present]
    if callable(figures):
        figures = figures()
    plt = _pyplot()
    fig, axes = plt.subplots(max(len(present), 1), 1, figsize=(10, 3.2 * max(len(present), 1)),
                             constrained_layout=True, squeeze=False)
    try:
        span = "" if window is None else f", {window[0]:g}-{window[1]:g} s"
        for ax, (name, label), (undamped, (f, a)) in zip(axes[:, 0], present, spectra,
                                                          strict=False):
            if undamped is not None:
                ax.plot(*undamped, color=_BASELINE_COLOUR, linewidth=0.9,
                        label="undamped (controller off)")
            ax.plot(f, a, color=_DAMPED_COLOUR, linewidth=0.9, label="gyrostabilized")
            ax.set_xlim(0.0, _MAX_PLOTTED_FREQUENCY)
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel("amplitude [deg]")
            ax.set_title(f"{label} spectrum ({name}{span})")
            if name == ROLL and figures:
                _mark_verdict(ax, figures)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize="small")
        if context:
            fig.suptitle(context, x=0.01, ha="left", fontsize="medium")
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def _mark_verdict(ax: Any, figures: Mapping[str, Any]) -> None:
    """Shade the verdict's band and write both area ratios and the goal on the roll axes."""
    band = float(figures.get("fft_area_band_hz") or 2.0)
    goal = float(figures.get("goal_fft_area_ratio") or 0.15)
    ax.axvspan(0.0, band, color="tab:green", alpha=0.06, label=f"verdict band 0-{band:g} Hz")
    ax.axvline(band, color="tab:green", linewidth=0.8, linestyle="--")

    def ratio(key: str) -> str:
        value = figures.get(key)
        return "-" if value is None else f"{float(value):.4f}"

    passed = figures.get("passed")
    verdict = ("not judged" if passed is None else "PASS" if passed else "FAIL")
    text = (f"FFT-area ratio {ratio('fft_area_ratio')} (goal < {goal:g}: {verdict})\n"
            f"PSD-area ratio {ratio('psd_area_ratio')} (2nd figure)")
    ax.text(0.98, 0.55, text, transform=ax.transAxes, ha="right", va="top",
            fontsize="small", bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.8})


def run_context(summary: Mapping[str, Any]) -> str:
    """``"GyroStabilizer.ssp · set lqr_1000 · wave.gain=1.25 · event 60:..."`` of a summary
    (its ``system``, ``parameter_set``, ``params``, ``events``)."""
    parts = [Path(str(summary.get("system") or "system")).name,
             f"set {summary.get('parameter_set') or '(default)'}"]
    params = summary.get("params") or {}
    if params:
        parts.append(", ".join(f"{k}={v!r}" for k, v in params.items()))
    events = summary.get("events") or ()
    if events:
        parts.append("events " + ", ".join(events))
    return "  ·  ".join(parts)


def plot_run(
    result: Any,
    out_dir: str | Path,
    *,
    baseline: Any = None,
    enable_time: float | None = None,
    window: tuple[float, float] | None = None,
    context: str | None = None,
    limits: Mapping[str, float | None] | None = None,
    figures: Mapping[str, Any] | Callable[[], Mapping[str, Any]] | None = None,
) -> list[Path]:
    """Write ``roll.png``, ``precession.png``, ``current.png`` and ``spectra.png`` for one
    run.

    Variables absent from ``result`` (e.g. a run that did not record the motor) are skipped.

    Parameters
    ----------
    result : SimulationResult-like
        The (damped) run.
    out_dir : str or Path
        Directory (created if missing).
    baseline, enable_time, window, context
        As for :func:`plot_time_series`.
    limits : mapping, optional
        Keys of :data:`LIMIT_NAMES` (SI: ``braking`` and ``end_stop`` [rad], ``current``
        [A]); each one given is drawn.
    figures : mapping or callable, optional
        The run summary, for the spectra (see :func:`plot_spectra`), or a function returning
        it, called once after the time series are drawn and the spectra computed (so the
        summary can be computed meanwhile; give ``context`` then).

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    given = {k: float(v) for k, v in (limits or {}).items() if v is not None}
    if context is None and figures is not None:
        figures = figures() if callable(figures) else figures
        context = run_context(figures)
    if _has(result, ROLL):
        written.append(plot_time_series(
            result, ROLL, out_dir / "roll.png", baseline=baseline, enable_time=enable_time,
            window=window, ylabel="roll φ [deg]", title="Ship roll angle (ship.roll)",
            context=context))
    if _has(result, PRECESSION):
        marks = [(float(np.degrees(given[key])), f"{label} ±{np.degrees(given[key]):.0f}°",
                  colour) for key, label, colour in (("braking", "braking angle", "tab:orange"),
                                                     ("end_stop", "end stops", "tab:red"))
                 if key in given]
        written.append(plot_time_series(
            result, PRECESSION, out_dir / "precession.png", baseline=None,
            enable_time=enable_time, window=window, ylabel="precession α [deg]",
            title="Gyro precession angle (motor.precession)", context=context, limits=marks))
    if _has(result, CURRENT):
        marks = ([(float(given["current"]), f"current limit ±{given['current']:g} A",
                   "tab:red")] if "current" in given else [])
        written.append(plot_time_series(
            result, CURRENT, out_dir / "current.png", baseline=None, enable_time=enable_time,
            window=window, ylabel="current [A]", title="Precession motor current "
            "(motor.current)", context=context, limits=marks, to_display=np.asarray))
    if _has(result, ROLL) or _has(result, PRECESSION):  # a callable figures() is called there
        written.append(plot_spectra(result, out_dir / "spectra.png", baseline=baseline,
                                    window=window, context=context, figures=figures))
    return written
