"""Run summary: the thesis's performance figures for one co-simulation run.

:func:`summarize` turns a :class:`cosim.SimulationResult` (and, optionally, the undamped
baseline run of the same sea) into a flat, JSON-serialisable dict:

* roll φ (``ship.roll``) and precession α (``motor.precession``) RMS and MAX |·| in the
  operation window, in degrees (thesis Tables 6.2-6.6);
* the thesis's figure of merit, the FFT-area ratio — area under the FFT amplitude spectrum
  of the damped roll over that of the undamped roll, integrated over
  ``0 <= f <= gyrostab.design.metrics.FFT_AREA_BAND_HZ`` (thesis §1.2 / §6.3; goal: below 0.15) —
  which decides pass/fail; as a second, labelled figure the PSD-area ratio (≈ the RMS ratio
  squared, far more lenient) and the RMS roll reduction ``RR = 1 − σ_damped / σ_undamped``
  (physics.md §5, Perez 2005);
* wall time, real-time factor, step count, algorithm and step size, the run's overrides and
  events, and the thesis's own figures for the thesis case when there are some;
* ``warnings``: what makes the figures unfit for a verdict (a window that straddles the
  controller's start, a run in which the controller never switches on); with a warning there
  is no verdict (``passed`` is ``None``).

The maths (both ratios, the verdict, RMS/MAX in a window, roll reduction) is
:mod:`gyrostab.design.metrics`; this module only picks the signals and the window and arranges the
numbers.

Window rule: an explicit ``window`` wins; otherwise the operation window of the thesis case
the caller says the run is a run of (``thesis_case=``: the command that made the run knows it;
nothing here looks a case up by a set's name); otherwise the last 60 % of the run.

Thesis rule: the thesis's figures are comparable (``thesis_comparable``, the thesis column of
:func:`format_summary`) only for a run of a thesis case over its whole window, without
overrides (other than the seeds, :data:`SEED_PARAMETERS`: another realisation of the same
sea), without events and without warnings; ``thesis_not_comparable`` says why otherwise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gyrostab.design import metrics
from gyrostab.errors import ParameterError
from gyrostab.recorded import RecordedRun

__all__ = [
    "ROLL",
    "PRECESSION",
    "GOAL_FFT_AREA_RATIO",
    "FFT_AREA_BAND_HZ",
    "DEFAULT_WINDOW_FRACTION",
    "SEED_PARAMETERS",
    "ENABLE_TIME",
    "summarize",
    "resolve_window",
    "write_summary",
    "format_summary",
]

#: Ship roll angle φ [rad].
ROLL = "ship.roll"
#: Precession angle α [rad].
PRECESSION = "motor.precession"
#: Thesis goal (§1.2): damped / undamped roll FFT area must be below this.
GOAL_FFT_AREA_RATIO = metrics.GOAL_FFT_AREA_RATIO
#: Upper limit [Hz] of the band of the verdict's FFT areas.
FFT_AREA_BAND_HZ = metrics.FFT_AREA_BAND_HZ
#: Without a thesis case's window the statistics use this trailing fraction of the run.
DEFAULT_WINDOW_FRACTION = 0.6
#: Overrides that choose another realisation of the same sea and noise (not another case).
SEED_PARAMETERS = ("wave.seed", "sensor.seed")
#: The parameter that switches the controller on [s].
ENABLE_TIME = "controller.enable_time"


# ----------------------------------------------------------------------------- helpers
def _meta(result: RecordedRun) -> Mapping[str, Any]:
    meta = getattr(result, "meta", None)
    return meta if isinstance(meta, Mapping) else {}


def _time(result: RecordedRun) -> np.ndarray:
    return np.asarray(result.time, dtype=float)


def _has(result: RecordedRun, name: str) -> bool:
    return name in result


def _finite_or_none(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def resolve_window(
    result: RecordedRun, window: tuple[float, float] | None = None, thesis_case: Any = None
) -> tuple[tuple[float, float], str]:
    """Pick the operation window of a run and say where it came from.

    Parameters
    ----------
    result : gyrostab.recorded.RecordedRun
        Provides ``.time`` [s].
    window : (t0, t1), optional
        Explicit window [s]; wins when given.
    thesis_case : gyrostab.parameters.ThesisCase, optional
        Thesis case whose ``.window`` is used when it lies inside the run.

    Returns
    -------
    window : (float, float)
        ``(t0, t1)`` [s], clipped to the simulated interval.
    source : str
        ``"explicit"``, ``"thesis case <name>"`` or ``"last 60 % of the run"``.

    Raises
    ------
    ValueError
        If the run has fewer than two samples or an explicit window is empty / outside it.
    """
    time = _time(result)
    if time.size < 2:
        raise ValueError(f"summary: the run has {time.size} sample(s); need at least 2")
    t_start, t_end = float(time[0]), float(time[-1])
    if window is not None:
        t0, t1 = float(window[0]), float(window[1])
        if not (t0 < t1) or t1 < t_start or t0 > t_end:
            raise ValueError(
                f"summary: window = ({t0:g}, {t1:g}) s is empty or outside the run "
                f"({t_start:g}..{t_end:g} s)"
            )
        return (max(t0, t_start), min(t1, t_end)), "explicit"
    if thesis_case is not None:
        t0, t1 = (float(v) for v in thesis_case.window)
        # The thesis case's window applies when the run covers its start (a shortened run keeps
        # the window start and ends early; a run ending before it falls back to the rule).
        if t0 < t_end:
            return (max(t0, t_start), min(t1, t_end)), f"thesis case {thesis_case.name}"
    t0 = t_end - DEFAULT_WINDOW_FRACTION * (t_end - t_start)
    return (t0, t_end), f"last {100 * DEFAULT_WINDOW_FRACTION:.0f} % of the run"


def _angle_stats(result: RecordedRun, name: str, window: tuple[float, float]
                 ) -> dict[str, float | None]:
    """RMS and MAX |·| of an angle in the window, in degrees (thesis Table 6.x columns)."""
    if not _has(result, name):
        return {"rms_deg": None, "max_deg": None}
    time, signal = _time(result), np.asarray(result[name], dtype=float)
    return {
        "rms_deg": _finite_or_none(np.degrees(metrics.rms(time, signal, window))),
        "max_deg": _finite_or_none(np.degrees(metrics.peak(time, signal, window))),
    }


def _event_text(event: Any) -> str:
    """``"60:sensor.roll_meas set 0"`` from an event dict of ``meta["events"]`` or an Event."""
    get = event.get if isinstance(event, Mapping) else (lambda k: getattr(event, k, None))
    when = _finite_or_none(get("time"))
    at = "?" if when is None else f"{when:g}"
    return f"{at}:{get('target')} {get('action') or 'set'} {get('value')!r}"


def enable_time_of(result: RecordedRun) -> float | None:
    """When the controller of a run switches on [s], from its metadata, or ``None``.

    An event on :data:`ENABLE_TIME` wins over a ``params`` override, which wins over the
    run's parameter values (``meta["parameter_values"]``, written by :class:`cosim.Execution`).
    """
    meta = _meta(result)
    for event in meta.get("events") or ():
        if isinstance(event, Mapping) and event.get("target") == ENABLE_TIME and (
                event.get("action", "set") == "set"):
            return _finite_or_none(event.get("value"))
    params = meta.get("params") or {}
    if ENABLE_TIME in params:
        return _finite_or_none(params[ENABLE_TIME])
    inst, _, var = ENABLE_TIME.partition(".")
    values = (meta.get("parameter_values") or {}).get(inst) or {}
    return _finite_or_none(values.get(var)) if var in values else None


def window_warnings(window: tuple[float, float], stop_time: float,
                    enable_time: float | None) -> list[str]:
    """Why a window's figures are unfit for a verdict: the controller never switched on
    before ``stop_time``, or ``window`` straddles its start (both [s]); ``[]`` if neither."""
    if enable_time is None:
        return []
    t0, t1 = window
    if enable_time >= stop_time:
        return [f"the controller never switches on in this run ({ENABLE_TIME} = "
                f"{enable_time:g} s, the run ends at {stop_time:g} s): every figure is the "
                "uncontrolled rig's"]
    if t0 < enable_time < t1:
        return [f"the window {t0:g}..{t1:g} s straddles the controller's start at "
                f"{enable_time:g} s: its figures mix uncontrolled and controlled roll (run to "
                "the thesis case's stop time, or give a window after the start: --window T0,T1)"]
    return []


def _run_info(result: RecordedRun) -> dict[str, Any]:
    meta = _meta(result)
    time = _time(result)
    simulated = float(time[-1] - time[0]) if time.size else 0.0
    wall = _finite_or_none(getattr(result, "wall_time", meta.get("wall_time")))
    steps = getattr(result, "steps", meta.get("steps"))
    return {
        "system": str(meta.get("system", meta.get("source", ""))) or None,
        "parameter_set": meta.get("parameter_set") or None,
        "algorithm": meta.get("algorithm"),
        "step_size": _finite_or_none(meta.get("step_size")),
        "start_time": float(time[0]) if time.size else None,
        "stop_time": float(time[-1]) if time.size else None,
        "steps": int(steps) if steps is not None else None,
        "completed": meta.get("completed"),
        "wall_time": wall,
        "real_time_factor": (simulated / wall) if wall else None,
        "real_time": dict(meta["real_time"]) if isinstance(meta.get("real_time"), Mapping)
        else None,
    }


# ----------------------------------------------------------------------------- summary
def summarize(
    result: RecordedRun,
    *,
    baseline: RecordedRun | None = None,
    window: tuple[float, float] | None = None,
    thesis_case: Any = None,
    goal: float = GOAL_FFT_AREA_RATIO,
    enable_time: float | None = None,
) -> dict[str, Any]:
    """Performance figures of one run, as a flat JSON-serialisable dict.

    Parameters
    ----------
    result : gyrostab.recorded.RecordedRun
        ``.time`` [s], ``.names``, ``result[name]`` (SI, rad), and optionally ``.wall_time``
        [s], ``.steps`` and ``.meta`` (``parameter_set``, ``algorithm``, ``step_size``, ...).
    baseline : gyrostab.recorded.RecordedRun, optional
        The undamped run of the *same sea* (same system and set, ``controller.mode = "off"``).
        Without it the area ratios and roll reduction are ``None``.
    window : (t0, t1), optional
        Operation window [s]; see :func:`resolve_window` for the default.
    thesis_case : gyrostab.parameters.ThesisCase, optional
        The thesis case the run is a run of (its window and the thesis's figures); the
        caller knows it (the command that made the run), this module never looks a case up
        by a set's name. Without it there is no thesis column and the window is the
        default rule's.
    goal : float, optional
        FFT-area-ratio goal (thesis §1.2: 0.15).
    enable_time : float, optional
        When the controller switches on [s]; default :func:`enable_time_of` the result.

    Returns
    -------
    dict
        Keys: ``system``, ``parameter_set``, ``thesis_case``, ``algorithm``, ``step_size`` [s],
        ``start_time``/``stop_time`` [s], ``steps``, ``completed`` (the master reached its
        stop time; ``None`` if unknown), ``wall_time`` [s], ``real_time_factor``,
        ``real_time`` (a paced run's :meth:`cosim.pacing.RealTimePacer.report`, else
        ``None``), ``window`` [s, s], ``window_source``, ``roll_rms_deg``, ``roll_max_deg``,
        ``precession_rms_deg``, ``precession_max_deg``, ``baseline_roll_rms_deg``,
        ``baseline_roll_max_deg``, ``baseline_wall_time`` [s], ``psd_area_ratio``,
        ``fft_area_ratio``, ``fft_area_band_hz``, ``roll_reduction_percent``,
        ``goal_fft_area_ratio``, ``passed`` (the verdict on ``fft_area_ratio``; ``None``
        without a baseline, on unequal records or with a warning), ``params`` (the run's
        overrides), ``events`` (``"T:inst.var action value"``), ``enable_time`` [s],
        ``warnings`` (list of str), ``thesis`` (the thesis case's figures plus their
        ``fft_area_ratio``, ``{}`` if none), ``thesis_comparable`` (see the module's thesis
        rule) and ``thesis_not_comparable`` (why not, or ``None``). Missing figures are
        ``None``.

    Notes
    -----
    ``fft_area_ratio`` is the ratio of the areas under the FFT *amplitude* spectra of the roll
    in the window, up to ``FFT_AREA_BAND_HZ`` (:func:`gyrostab.design.metrics.fft_area_ratio`): what
    the thesis printed in §6.3 (0.0389 LQR / 0.0427 PV-PI against 0.3890 undamped, i.e.
    0.100 / 0.110). Half the roll amplitude gives 0.5. The verdict is
    :func:`gyrostab.design.metrics.meets_goal` on it.

    ``psd_area_ratio`` = P_damped / P_undamped with P the area under the power spectral
    density (:func:`gyrostab.design.metrics.psd_area_ratio`): half the roll amplitude gives
    0.25, so it passes 0.15 for any roll reduction above ~61 %; a second figure, never the
    verdict.

    Roll reduction RR = 100 (1 − RMS_damped / RMS_undamped) [%]
    (:func:`gyrostab.design.metrics.roll_reduction`).
    """
    (t0, t1), source = resolve_window(result, window, thesis_case)
    win = (t0, t1)
    meta = _meta(result)
    if enable_time is None:
        enable_time = enable_time_of(result)

    summary: dict[str, Any] = _run_info(result)
    summary["thesis_case"] = getattr(thesis_case, "name", None)
    summary["window"] = [t0, t1]
    summary["window_source"] = source
    summary["params"] = dict(meta.get("params") or {})
    summary["events"] = [_event_text(e) for e in meta.get("events") or ()]
    summary["enable_time"] = enable_time
    warnings = window_warnings(win, float(_time(result)[-1]), enable_time)
    summary["warnings"] = warnings
    roll = _angle_stats(result, ROLL, win)
    precession = _angle_stats(result, PRECESSION, win)
    summary.update(
        roll_rms_deg=roll["rms_deg"],
        roll_max_deg=roll["max_deg"],
        precession_rms_deg=precession["rms_deg"],
        precession_max_deg=precession["max_deg"],
        baseline_roll_rms_deg=None,
        baseline_roll_max_deg=None,
        baseline_wall_time=None,
        psd_area_ratio=None,
        fft_area_ratio=None,
        fft_area_band_hz=float(FFT_AREA_BAND_HZ),
        roll_reduction_percent=None,
        goal_fft_area_ratio=float(goal),
        passed=None,
    )
    if baseline is not None and _has(result, ROLL) and _has(baseline, ROLL):
        base = _angle_stats(baseline, ROLL, win)
        summary["baseline_roll_rms_deg"] = base["rms_deg"]
        summary["baseline_roll_max_deg"] = base["max_deg"]
        summary["baseline_wall_time"] = _finite_or_none(getattr(baseline, "wall_time", None))
        t_damped, roll_damped = _time(result), np.asarray(result[ROLL], dtype=float)
        t_base, roll_base = _time(baseline), np.asarray(baseline[ROLL], dtype=float)
        summary["psd_area_ratio"] = _finite_or_none(metrics.psd_area_ratio(
            t_damped, roll_damped, roll_base, win, undamped_t=t_base))
        ratio = None
        if t_base.shape == t_damped.shape and np.allclose(t_base, t_damped):
            try:
                ratio = _finite_or_none(metrics.fft_area_ratio(
                    t_damped, roll_damped, roll_base, win, FFT_AREA_BAND_HZ))
            except ParameterError:  # window too short for 2 lines in the band: no verdict
                ratio = None
        summary["fft_area_ratio"] = ratio
        if roll["rms_deg"] is not None and base["rms_deg"]:
            summary["roll_reduction_percent"] = _finite_or_none(
                metrics.roll_reduction(roll["rms_deg"], base["rms_deg"]))
        summary["passed"] = None if (ratio is None or warnings) else metrics.meets_goal(
            ratio, goal)
    thesis = getattr(thesis_case, "thesis", None)
    thesis = {k: v for k, v in dict(thesis or {}).items()
              if isinstance(v, (int, float, str, bool))}
    if thesis.get("power_area") and thesis.get("power_area_undamped"):
        # The thesis's own figure of merit: ratio of the areas under the FFT curves (§6.3).
        thesis["fft_area_ratio"] = thesis["power_area"] / thesis["power_area_undamped"]
    summary["thesis"] = thesis
    reason = _not_comparable(summary, thesis_case, (t0, t1), source) if thesis else None
    summary["thesis_comparable"] = bool(thesis) and reason is None
    summary["thesis_not_comparable"] = reason
    return summary


def _not_comparable(summary: Mapping[str, Any], thesis_case: Any, window: tuple[float, float],
                    source: str) -> str | None:
    """Why the thesis's figures do not apply to this run (the module's thesis rule)."""
    if thesis_case is None:
        return "no thesis case"
    if source != f"thesis case {thesis_case.name}" or window != tuple(
            float(v) for v in thesis_case.window):
        w0, w1 = (float(v) for v in thesis_case.window)
        return f"window {window[0]:g}..{window[1]:g} s is not the thesis's {w0:g}..{w1:g} s"
    changed = [f"{k}={v!r}" for k, v in summary.get("params", {}).items()
               if k not in SEED_PARAMETERS]
    if changed:
        return "overrides " + ", ".join(changed)
    if summary.get("events"):
        return "events " + ", ".join(summary["events"])
    if summary.get("warnings"):
        return "see the warnings"
    return None


# ----------------------------------------------------------------------------- output
def write_summary(summary: Mapping[str, Any], path: str | Path) -> Path:
    """Write a summary as pretty-printed JSON (``NaN`` never appears: missing is ``null``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return path


def _fmt(value: Any, spec: str = ".4f", suffix: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:{spec}}{suffix}"
    return f"{value}{suffix}"


def format_summary(summary: Mapping[str, Any]) -> str:
    """The summary as a small aligned text table (what ``python -m cosim run`` prints)."""
    thesis = (summary.get("thesis") or {}) if summary.get("thesis_comparable") else {}
    t0, t1 = summary.get("window") or (None, None)
    band = summary.get("fft_area_band_hz") or FFT_AREA_BAND_HZ
    params = summary.get("params") or {}
    rows: list[tuple[str, str, str]] = [
        ("system", _fmt(summary.get("system")), ""),
        ("parameter set", _fmt(summary.get("parameter_set") or "(default)"), ""),
    ]
    if params:
        rows.append(("overrides", ", ".join(f"{k}={v!r}" for k, v in params.items()), ""))
    if summary.get("events"):
        rows.append(("events", ", ".join(summary["events"]), ""))
    rows += [
        ("algorithm / step", f"{_fmt(summary.get('algorithm'))} / "
         f"{_fmt(summary.get('step_size'), 'g', ' s')}", ""),
        ("simulated", f"{_fmt(summary.get('start_time'), 'g')}..."
         f"{_fmt(summary.get('stop_time'), 'g', ' s')} in {_fmt(summary.get('steps'))} steps",
         ""),
        ("wall time", _fmt(summary.get("wall_time"), ".2f", " s")
         + (" (ended early)" if summary.get("completed") is False else ""), ""),
        ("real-time factor", _fmt(summary.get("real_time_factor"), ".1f", "x"), ""),
    ]
    paced = summary.get("real_time")
    if paced:
        rows.append(("real-time pacing", f"factor {paced['factor']:g}: "
                     f"{paced['deadline_misses']} of {paced['steps']} steps late, worst "
                     f"{1e3 * paced['worst_lateness']:.3g} ms", ""))
    rows += [
        ("window", f"{_fmt(t0, 'g')}..{_fmt(t1, 'g', ' s')} ({summary.get('window_source')})",
         ""),
        ("roll RMS", _fmt(summary.get("roll_rms_deg"), ".4f", " deg"),
         _fmt(thesis.get("roll_rms_deg"), ".4f", " deg")),
        ("roll MAX", _fmt(summary.get("roll_max_deg"), ".4f", " deg"),
         _fmt(thesis.get("roll_max_deg"), ".4f", " deg")),
        ("precession RMS", _fmt(summary.get("precession_rms_deg"), ".3f", " deg"),
         _fmt(thesis.get("precession_rms_deg"), ".3f", " deg")),
        ("precession MAX", _fmt(summary.get("precession_max_deg"), ".3f", " deg"),
         _fmt(thesis.get("precession_max_deg"), ".3f", " deg")),
        ("undamped roll RMS", _fmt(summary.get("baseline_roll_rms_deg"), ".4f", " deg"), ""),
        ("roll reduction", _fmt(summary.get("roll_reduction_percent"), ".1f", " %"), ""),
        (f"FFT-area ratio (f <= {band:g} Hz)", _fmt(summary.get("fft_area_ratio"), ".4f"),
         _fmt(thesis.get("fft_area_ratio"), ".4f")),
        ("PSD-area ratio (2nd figure)", _fmt(summary.get("psd_area_ratio"), ".4f"), ""),
    ]
    passed = summary.get("passed")
    verdict = "-" if passed is None else ("PASS" if passed else "FAIL")
    if summary.get("warnings") and summary.get("fft_area_ratio") is not None:
        verdict = "not judged (see the warning)"
    goal = summary.get("goal_fft_area_ratio", GOAL_FFT_AREA_RATIO)
    rows.append((f"goal FFT-area ratio < {goal:g}", verdict, ""))
    if summary.get("thesis") and not summary.get("thesis_comparable"):
        rows.append(("thesis figures", "not shown: " + str(
            summary.get("thesis_not_comparable") or "not comparable"), ""))
    show_thesis = any(r[2] not in ("", "-") for r in rows)
    width = max(len(r[0]) for r in rows)
    value_width = max(len(r[1]) for r in rows if r[2] not in ("", "-")) if show_thesis else 0
    lines = [f"WARNING: {w}" for w in summary.get("warnings") or ()]
    if show_thesis:
        lines.append(f"{'':{width}}  {'this run':<{value_width}}  thesis")
    for label, value, ref in rows:
        line = f"{label:<{width}}  {value:<{value_width}}"
        if show_thesis and ref not in ("", "-"):
            line += f"  {ref}"
        lines.append(line.rstrip())
    return "\n".join(lines)
