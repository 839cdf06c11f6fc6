"""Sweep output: the CSV columns and cells, and the statistics over seeds (``sweep_stats.csv``).

One CSV row per run (:func:`csv_header`, :func:`csv_cell`); :func:`seed_statistics` groups the
rows by every axis but ``seed`` and gives mean ± sd of :data:`STAT_METRICS` with the thesis's
figures and their distance in sd.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["METRIC_COLUMNS", "STAT_METRICS", "csv_header", "csv_cell",
           "seed_statistics", "write_statistics", "format_statistics"]

#: Metric columns of the CSV (after ``run``, the axes and the ``params`` columns).
METRIC_COLUMNS = (
    "status", "error", "engine", "fft_area_ratio", "passed", "psd_area_ratio",
    "roll_rms_deg", "roll_max_deg", "precession_rms_deg", "precession_max_deg",
    "baseline_roll_rms_deg", "roll_reduction_percent", "window", "wall_time",
    "baseline_wall_time", "worker",
)


def csv_header(points: Sequence[Mapping[str, Any]]) -> list[str]:
    """CSV columns: ``run``, the varied axes / params, then :data:`METRIC_COLUMNS`."""
    axes: list[str] = []
    for p in points:
        for k in p:
            if k not in axes and k not in ("run", "base_set", "stop_time", "step_size",
                                           "window", "baseline"):
                axes.append(k)
    return ["run", *axes, *METRIC_COLUMNS]


def csv_cell(value: Any) -> Any:
    """A CSV cell: "" for None and non-finite floats, floats to 6 significant digits."""
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return value


#: Metrics that get mean ± sd over the seeds of a grid point (``sweep_stats.csv``).
STAT_METRICS = ("roll_rms_deg", "roll_max_deg", "precession_rms_deg", "precession_max_deg",
                "baseline_roll_rms_deg", "roll_reduction_percent", "fft_area_ratio",
                "psd_area_ratio")


def seed_statistics(rows: Sequence[Mapping[str, Any]], points: Sequence[Mapping[str, Any]]
                    ) -> list[dict[str, Any]]:
    """Mean ± sd over the ``seed`` axis of every other combination of the grid's axes.

    One dict per combination (in first-run order): its axis values, ``n_seeds`` (ok runs),
    ``<metric>_mean`` / ``<metric>_sd`` (sample sd, ddof 1) for :data:`STAT_METRICS`,
    ``pass_share`` (share of seeds whose FFT-area ratio meets the goal), ``thesis_comparable``
    and, on a comparable row only (its point leaves the base case's parameters, stop time
    and window unchanged: the thesis's figures are of that one case), the base set's
    ``thesis_roll_rms_deg`` / ``thesis_fft_area_ratio`` and their distance from the mean in
    sd (``*_sd_distance``; ``None`` below :data:`cosim.studies.seeds.MIN_SD_COUNT` seeds).
    """
    from cosim.studies.seeds import aggregate, sd_distance
    from gyrostab import parameters
    from gyrostab.errors import ParameterError

    axes = [k for k in csv_header(points) if k not in ("run", "seed", *METRIC_COLUMNS)]
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    firsts: dict[tuple[Any, ...], int] = {}
    for row in rows:
        key = tuple(json.dumps(row.get(a), sort_keys=True) for a in axes)
        firsts[key] = min(firsts.get(key, int(row.get("run", 0))), int(row.get("run", 0)))
        if row.get("status") == "ok":
            groups.setdefault(key, []).append(row)
        else:
            groups.setdefault(key, [])
    base_set = str(points[0].get("base_set", "lqr_1000")) if points else "lqr_1000"
    try:  # the thesis case every run of the sweep starts from
        case: Any = parameters.thesis_case(base_set)
    except ParameterError:  # an unknown base set: every run failed, no thesis column
        case = None
    thesis = dict(getattr(case, "thesis", {}) or {})
    same_run = bool(points) and case is not None and (
        points[0].get("stop_time") in (None, float(case.stop_time))) and (
        points[0].get("window") in (None, [float(v) for v in case.window]))
    if thesis.get("power_area") and thesis.get("power_area_undamped"):
        thesis["fft_area_ratio"] = thesis["power_area"] / thesis["power_area_undamped"]
    out = []
    for key in sorted(groups, key=lambda k: firsts[k]):
        members = groups[key]
        stats = aggregate(members, STAT_METRICS)
        entry: dict[str, Any] = {a: json.loads(v) for a, v in zip(axes, key, strict=True)}
        entry["n_seeds"] = len(members)
        for metric in STAT_METRICS:
            entry[f"{metric}_mean"] = stats[metric]["mean"]
            entry[f"{metric}_sd"] = stats[metric]["sd"]
        entry["pass_share"] = stats["passed"]["mean"]
        comparable = same_run and _leaves_case_unchanged(case, base_set, entry)
        entry["thesis_comparable"] = comparable
        for metric in ("roll_rms_deg", "fft_area_ratio"):
            ref = thesis.get(metric) if comparable else None
            entry[f"thesis_{metric}"] = ref
            entry[f"{metric}_sd_distance"] = sd_distance(ref, stats[metric]["mean"],
                                                         stats[metric]["sd"])
        out.append(entry)
    return out


def _leaves_case_unchanged(case: Any, base_set: str, axes: Mapping[str, Any]) -> bool:
    """Whether a grid point's overrides (but the seeds) leave the thesis case's parameters
    as they are (then the thesis's figures of that case apply to it)."""
    from cosim.studies.summary import SEED_PARAMETERS

    from .grid import point_overrides

    point = {k: v for k, v in axes.items() if k != "seed"}
    overrides = {k: v for k, v in point_overrides({**point, "base_set": base_set}).items()
                 if k not in SEED_PARAMETERS}
    try:
        return bool(case.params.with_overrides(overrides) == case.params)
    except Exception:  # an override the reference model does not know: another case
        return False


def write_statistics(stats: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Write :func:`seed_statistics` as CSV (empty cells for missing figures), atomically
    (whole or absent; :func:`cosim.results_file.atomic_target`)."""
    from ...results_file import atomic_target

    with atomic_target(path) as tmp:
        with tmp.open("w", newline="") as fh:
            if stats:
                writer = csv.DictWriter(fh, fieldnames=list(stats[0]))
                writer.writeheader()
                for entry in stats:
                    writer.writerow({k: csv_cell(entry.get(k)) for k in stats[0]})
    return path


def format_statistics(stats: Sequence[Mapping[str, Any]]) -> str:
    """A few columns of :func:`seed_statistics` as aligned text (what the CLI prints)."""
    lines = []
    for entry in stats:
        label = ", ".join(f"{k}={v}" for k, v in entry.items()
                          if k not in ("n_seeds", "pass_share", "thesis_comparable")
                          and not k.endswith(
                              ("_mean", "_sd", "_sd_distance")) and not k.startswith("thesis_"))
        parts = [f"n={entry['n_seeds']}"]
        for metric, spec in (("roll_rms_deg", ".4f"), ("fft_area_ratio", ".4f")):
            mean, sd = entry.get(f"{metric}_mean"), entry.get(f"{metric}_sd")
            if mean is None:
                continue
            text = f"{metric} {mean:{spec}}" + (
                f" ± {sd:{spec}}" if sd is not None
                else " (n too small for an sd)" if entry["n_seeds"] > 1 else "")
            ref, dist = entry.get(f"thesis_{metric}"), entry.get(f"{metric}_sd_distance")
            if ref is not None:
                text += f" (thesis {ref:{spec}}: " + (
                    f"{dist:+.1f} sd)" if dist is not None else "n too small)")
            parts.append(text)
        if entry.get("pass_share") is not None:
            parts.append(f"{100 * entry['pass_share']:.0f} % pass")
        lines.append(f"{label or 'base'}: " + "; ".join(parts))
    if stats and not any(e.get("thesis_comparable") for e in stats):
        lines.append("thesis figures: no grid point is the base case as the thesis ran it "
                     "(its parameters, stop time and window), so none is compared")
    return "\n".join(lines)
