"""Statistics over random seeds: mean ± sd of the run-summary figures, thesis distance in sd.

The sea (random phases and in-bin frequencies, ``wave.seed``) and the sensor noise
(``sensor.seed``) are random; one realisation says little (the FFT-area ratio of the default
case spans ~0.11-0.15 over 11 seeds). A *seed set* is the case's own seed first (2024 for the
thesis cases) and then 1, 2, ... (:func:`seed_list`); seed ``s`` sets both ``wave.seed`` and
``sensor.seed`` to ``s``.

The per-seed figures come from the fast monolithic reference: :func:`reference_seed_rows`
(:func:`gyrostab.reference.simulate_batch`, vectorised engine; damped and undamped runs of all
seeds in batches, each run bit for bit its single fast run). The report, the sweep
(``--fast``) and ``python -m cosim run --seeds N`` (:func:`cosim.cli.seeds.run_seeds`) use
it, where FMU runs of 10+ seeds per row would be too slow; it agrees with the co-simulation to
~0.1 % in roll RMS (tests/cosim/test_vs_reference.py), and ``run --seeds`` runs its first seed
through the FMUs as the check and reports the difference. Every table says which engine made
its figures.

:func:`aggregate` turns a list of summaries into mean, sample sd (ddof = 1) and n per figure,
with no sd below :data:`MIN_SD_COUNT` values (two values give an sd of one degree of freedom,
which put a thesis figure "−581 sd" away); :func:`sd_distance` is ``(thesis − mean) / sd``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_SEED_COUNT",
    "MIN_SD_COUNT",
    "N_TOO_SMALL",
    "PERFORMANCE_KEYS",
    "seed_list",
    "seeded_overrides",
    "band_overrides",
    "reference_seed_summaries",
    "reference_seed_rows",
    "MAX_BATCH_RUNS",
    "aggregate",
    "sd_distance",
    "format_mean_sd",
    "format_seed_table",
]

#: Seeds per performance row in the report and the sweep (the issue asks for >= 10).
DEFAULT_SEED_COUNT = 11
#: Fewest values of which a standard deviation is given (fewer: "n too small").
MIN_SD_COUNT = 3
#: What a table prints in place of an sd (or a distance in sd) below MIN_SD_COUNT values.
N_TOO_SMALL = f"n too small for an sd (< {MIN_SD_COUNT})"
#: Summary figures that get a mean ± sd (keys of :func:`cosim.studies.summary.summarize`).
PERFORMANCE_KEYS = (
    "roll_rms_deg", "roll_max_deg", "precession_rms_deg", "precession_max_deg",
    "baseline_roll_rms_deg", "roll_reduction_percent", "fft_area_ratio", "psd_area_ratio",
)
_LABELS = {
    "roll_rms_deg": "roll RMS [deg]", "roll_max_deg": "roll MAX [deg]",
    "precession_rms_deg": "precession RMS [deg]", "precession_max_deg": "precession MAX [deg]",
    "baseline_roll_rms_deg": "undamped roll RMS [deg]", "roll_reduction_percent": "RR [%]",
    "fft_area_ratio": "FFT-area ratio", "psd_area_ratio": "PSD-area ratio (2nd figure)",
}


def seed_list(n: int, first: int = 2024) -> list[int]:
    """``n`` distinct seeds: ``first``, then 1, 2, ... (skipping ``first``).

    Raises
    ------
    ValueError
        If ``n < 1``.
    """
    if n < 1:
        raise ValueError(f"seeds: n = {n}; need at least 1 seed")
    seeds = [int(first)]
    candidate = 1
    while len(seeds) < n:
        if candidate != first:
            seeds.append(candidate)
        candidate += 1
    return seeds


def seeded_overrides(seed: int) -> dict[str, int]:
    """The parameter overrides of one seed: the sea and the sensor noise."""
    return {"wave.seed": int(seed), "sensor.seed": int(seed)}


def band_overrides(f_max_hz: float, wave_set: str = "tm1") -> dict[str, float | int]:
    """Overrides for a synthesis band 0.1 Hz .. ``f_max_hz`` with the wave set's bin width.

    The component count scales with the band so that the frequency resolution Δω of the
    set (3.0 mHz for the default) is kept: 300 components up to 1 Hz, 633 to 2 Hz, 966 to 3 Hz.

    Raises
    ------
    ValueError
        If ``f_max_hz`` is not above the set's lower band edge.
    """
    from gyrostab import parameters

    p = parameters.load("wave", wave_set)
    omega_max = 2.0 * math.pi * float(f_max_hz)
    if not omega_max > p.omega_min:
        raise ValueError(f"seeds: band edge {f_max_hz:g} Hz must exceed "
                         f"{p.omega_min / (2 * math.pi):g} Hz")
    width = (p.omega_max - p.omega_min) / p.n_components
    return {"wave.omega_max": omega_max,
            "wave.n_components": max(1, round((omega_max - p.omega_min) / width))}


def reference_seed_summaries(
    case: str,
    seeds: Sequence[int],
    overrides: Mapping[str, Any] | None = None,
    *,
    stop_time: float | None = None,
    window: tuple[float, float] | None = None,
) -> list[dict[str, Any]]:
    """Run summaries of one thesis case for each seed, by the fast monolithic reference.

    One damped and one undamped (``controller.mode = "off"``) run per seed; see
    :func:`reference_seed_rows` (this is its one-row form).
    """
    rows = reference_seed_rows([(case, case, dict(overrides or {}))], seeds,
                               stop_time=stop_time, window=window)
    return rows[case]


#: Largest number of runs simulated in one vectorised batch (memory: the two signals the
#: summaries need at every 1 ms step, 180 001 samples x 8 B x 2 = 2.9 MB per 180 s run, 1.5 GB
#: for a full batch; the engine's own working set per run is a few kB). A batch's step costs
#: ~60 µs whatever its runs (~330 µs with the rigid-body gyro) plus ~0.6 µs per run: fewer,
#: larger batches, split across the cores by the batch itself, take less time.
MAX_BATCH_RUNS = 512


def reference_seed_rows(
    rows: Sequence[tuple[str, str, Mapping[str, Any]]],
    seeds: Sequence[int],
    *,
    stop_time: float | None = None,
    window: tuple[float, float] | None = None,
    max_batch_runs: int = MAX_BATCH_RUNS,
    baseline: bool = True,
    engine: str = "vectorised",
    processes: int | None = None,
    between_batches: Callable[[], None] | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Per-seed run summaries of several rows ``(label, thesis case, overrides)``.

    All damped runs and their undamped twins (``controller.mode = "off"``, same seed) go
    through :func:`gyrostab.reference.simulate_batch` (``engine``: the vectorised one by
    default; ``"loop"`` with ``processes`` for runs it does not carry, e.g. the rigid-body
    gyro) in batches of at most ``max_batch_runs`` runs with a common stop time and sample
    period. Each run is its single fast run bit for bit (:func:`gyrostab.reference.simulate`,
    ``engine="fast"``).

    Parameters
    ----------
    rows : sequence of (str, str, mapping)
        Row label, thesis case name, ``"block.variable"`` overrides for every run of the row.
    seeds : sequence of int
        Seed ``s`` sets ``wave.seed = sensor.seed = s`` (:func:`seeded_overrides`).
    stop_time : float, optional
        [s]; default each case's own.
    window : (t0, t1), optional
        Statistics window [s]; default each case's operation window.
    max_batch_runs : int
        Largest batch (memory: :data:`MAX_BATCH_RUNS`).
    baseline : bool
        Simulate the undamped twins (without them: no area ratios, no roll reduction).
    engine : {"vectorised", "loop"}
        :func:`gyrostab.reference.simulate_batch`'s engine.
    processes : int, optional
        :func:`gyrostab.reference.simulate_batch`'s processes (default its own: the vectorised
        engine's chunks in up to 2 processes, the ``"loop"`` engine in this one).
    between_batches : callable, optional
        Called before each batch (the report passes :func:`cosim.interrupt.check`: a stop
        request then ends the rows between two batches with ``StopRequested``).

    Returns
    -------
    dict
        label -> list of :func:`cosim.studies.summary.summarize` dicts (one per seed, in order) with
        ``seed`` and ``engine = "reference-fast (vectorised batch)"`` added.
    """
    from gyrostab import parameters, reference

    from . import summary

    jobs: dict[tuple[float, float], list[tuple[str, int, Any, Any, Any]]] = {}
    for label, case, overrides in rows:
        thesis_case = parameters.thesis_case(case)
        stop = float(stop_time if stop_time is not None else thesis_case.stop_time)
        base = thesis_case.params.with_overrides(dict(overrides))
        for seed in seeds:
            damped = base.with_overrides(seeded_overrides(seed))
            undamped = damped.with_overrides({"controller.mode": "off"})
            # a batch shares its time grid: the stop time and the sample period
            key = (stop, damped.controller.sample_period)
            jobs.setdefault(key, []).append((label, int(seed), thesis_case, damped, undamped))
    out: dict[str, list[dict[str, Any]]] = {label: [] for label, _, _ in rows}
    per_batch = max(1, max_batch_runs // 2 if baseline else max_batch_runs)
    for (stop, _), items in jobs.items():
        # batches of equal size (a short last batch costs a step's fixed cost for few runs)
        size = -(-len(items) // -(-len(items) // per_batch))
        for start in range(0, len(items), size):
            if between_batches is not None:
                between_batches()
            chunk = items[start:start + size]
            params = [it[3] for it in chunk] + ([it[4] for it in chunk] if baseline else [])
            batch = reference.simulate_batch(params, stop, engine=engine,
                                             processes=processes,
                                             signals=(summary.ROLL, summary.PRECESSION))
            n = len(chunk)
            for i, (label, seed, thesis_case, _, _) in enumerate(chunk):
                s = summary.summarize(batch.run(i),
                                      baseline=batch.run(n + i) if baseline else None,
                                      window=window, thesis_case=thesis_case)
                s["seed"] = seed
                s["engine"] = ("reference-fast (vectorised batch)" if engine == "vectorised"
                               else "reference-fast (one run at a time)")
                out[label].append(s)
    return out


def aggregate(summaries: Sequence[Mapping[str, Any]],
              keys: Sequence[str] = PERFORMANCE_KEYS) -> dict[str, dict[str, float | None]]:
    """Mean, sample standard deviation (ddof = 1) and count of each figure over the seeds.

    Missing (``None``) values are left out; a figure with no value has mean and sd ``None``,
    one with fewer than :data:`MIN_SD_COUNT` values sd ``None``.
    """
    stats: dict[str, dict[str, float | None]] = {}
    for key in keys:
        values = np.array([float(s[key]) for s in summaries if s.get(key) is not None])
        stats[key] = {
            "mean": float(np.mean(values)) if values.size else None,
            "sd": float(np.std(values, ddof=1)) if values.size >= MIN_SD_COUNT else None,
            "n": float(values.size),
        }
    passed = [bool(s["passed"]) for s in summaries if s.get("passed") is not None]
    stats["passed"] = {"mean": (sum(passed) / len(passed)) if passed else None, "sd": None,
                       "n": float(len(passed))}
    return stats


def sd_distance(value: float | None, mean: float | None, sd: float | None) -> float | None:
    """``(value − mean) / sd``: how many standard deviations ``value`` lies from the mean."""
    if value is None or mean is None or not sd:
        return None
    return (float(value) - mean) / sd


def format_mean_sd(stat: Mapping[str, float | None], spec: str = ".4f") -> str:
    """``"0.4550 ± 0.0240"``; ``"-"`` when missing; ``"0.4550 (n = 2, n too small for an
    sd)"`` for 2 values, the value alone for 1."""
    mean, sd = stat.get("mean"), stat.get("sd")
    if mean is None:
        return "-"
    n = int(stat.get("n") or 0)
    if sd is None and n > 1:
        return f"{mean:{spec}} (n = {n}, n too small for an sd)"
    return f"{mean:{spec}}" + ("" if sd is None else f" ± {sd:{spec}}")


def _thesis_value(key: str, thesis: Mapping[str, Any]) -> float | None:
    value = thesis.get(key)
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None


def format_seed_table(stats: Mapping[str, Mapping[str, float | None]],
                      thesis: Mapping[str, Any] | None = None, *, source: str = "") -> str:
    """Aligned text table: figure, mean ± sd (n), thesis value, distance in sd."""
    thesis = thesis or {}
    rows = [("figure", "mean ± sd", "n", "thesis", "(thesis − mean)/sd")]
    for key in PERFORMANCE_KEYS:
        stat = stats.get(key)
        if stat is None or stat.get("mean") is None:
            continue
        ref = _thesis_value(key, thesis)
        dist = sd_distance(ref, stat["mean"], stat["sd"])
        too_small = ref is not None and stat["sd"] is None
        rows.append((_LABELS.get(key, key), format_mean_sd(stat), f"{stat['n']:.0f}",
                     "-" if ref is None else f"{ref:.4f}",
                     "n too small" if too_small else "-" if dist is None else f"{dist:+.1f}"))
    from gyrostab.design.metrics import GOAL_FFT_AREA_RATIO

    passed = stats.get("passed", {})
    share = passed.get("mean")
    if share is not None:
        rows.append((f"goal FFT-area ratio < {GOAL_FFT_AREA_RATIO:g}",
                     f"{100 * share:.0f} % of seeds pass",
                     f"{passed['n']:.0f}", "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(f"{c:<{w}}" for c, w in zip(r, widths, strict=True)).rstrip()
             for r in rows]
    if source:
        lines.insert(0, source)
    return "\n".join(lines)
