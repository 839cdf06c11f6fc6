"""Outputs of ``python -m cosim tune``: tune.csv, tune.md, tune.json and pareto.png.

Angles in degrees and rates in rad/s at this edge only; the inputs are SI.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write", "gains_table", "outcome_text", "pareto_plot", "write_json",
           "write_rows_csv"]


def _fmt(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}g}" if math.isfinite(value) else "inf"


def gains_table(family: Any, base: Any, tuned: Any, base_label: str = "thesis") -> str:
    """Markdown table of the base (thesis's) and the tuned gains side by side; a base of
    another mode shows its mode and, for body-state control, its gain instead."""
    lines = [f"| gain | {base_label} | tuned |", "|---|---:|---:|",
             f"| mode | {base.mode} | {tuned.mode} |"]
    g_n = family.gains(tuned)
    if base.mode == tuned.mode:
        g_t = family.gains(base)
        lines += [f"| {k} | {_fmt(float(g_t[k]))} | {_fmt(float(g_n[k]))} |" for k in g_n]
    else:
        lines += [f"| {k} | - | {_fmt(float(g_n[k]))} |" for k in g_n]
        if base.mode == "body_state":
            lines.append(f"| k_body | {_fmt(float(base.k_body))} | - |")
    return "\n".join(lines)


def _limit_text(name: str, peak: float, limit: float) -> str:
    if name == "precession":
        return f"precession {math.degrees(peak):.1f} deg > {math.degrees(limit):.1f} deg"
    unit = "rad/s" if name == "precession_rate" else "A"
    label = "precession rate" if name == "precession_rate" else name
    return f"{label} {peak:.3g} {unit} > {limit:.3g} {unit}"


def outcome_text(verified: Sequence[Sequence[Mapping[str, Any]]], best: int, seas: Sequence[Any],
                 limits: Any, objective: str, base_label: str = "thesis") -> str:
    """In words: whether the tuned gains beat the base (thesis's) gains and why, and whether
    the base gains were kept.

    ``verified[s][j]`` are the time-domain figures of controller ``j`` on sea ``s``
    (:func:`gyrostab.design.tuning.time_domain_figures`; ``j = 0`` the base gains), ``best``
    the selected controller. The objective is the FFT-area ratio (lower is better).
    """
    from gyrostab.design import tuning

    agg = np.mean if objective == "mean" else np.max
    base = [float(v[0]["ratio"]) for v in verified]
    tuned = [float(v[best]["ratio"]) for v in verified]
    broken = []
    for s, sea in enumerate(seas):
        v = verified[s][0]
        for name in tuning.CONSTRAINTS:
            if v["violation"][name] >= 0.0:
                broken.append(f"{_limit_text(name, v[f'max_{name}'], getattr(limits, name))}"
                              f" on {sea.name}")
    base_ok = not broken
    figures = (f"{objective} FFT-area ratio {base_label} {agg(base):.4f}, tuned "
               f"{agg(tuned):.4f}")
    if best == 0:
        return (f"The {base_label} gains are kept: no verified candidate meets every limit "
                f"with a lower {objective} FFT-area ratio ({agg(base):.4f}). The tuned gains "
                f"ARE the {base_label} gains.")
    better = sum(t < b for t, b in zip(tuned, base, strict=True))
    if base_ok:
        if agg(tuned) < agg(base):
            return (f"The tuned gains beat the {base_label} gains ({figures}; lower on "
                    f"{better} of {len(seas)} seas), and both meet every limit. The "
                    f"{base_label} gains are not kept.")
        return (f"The tuned gains replace the {base_label} gains although they do not "
                f"lower the objective ({figures}).")
    head = (f"The {base_label} gains break a limit in the time domain ("
            + "; ".join(broken) + "), so they cannot be the answer; the tuned gains are the "
            f"best that meet every limit ({figures}).")
    if agg(tuned) >= agg(base):
        return (head + f" They are worse than the {base_label} gains on {len(seas) - better} "
                f"of {len(seas)} seas: the price of staying within the limits. The "
                f"{base_label} gains are not kept.")
    return head + f" They are also better on {better} of {len(seas)} seas."


def pareto_plot(path: Path, result: Any, verified: Sequence[Sequence[Mapping[str, Any]]],
                limits: Any, objective: str) -> None:
    """Power ratio (objective) against precession use (kσ / limit) of every screened point,
    its non-dominated front, and the time-domain figures of the verified controllers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gyrostab.design import tuning

    cloud = result.cloud
    col = 0 if objective == "mean" else 1
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ok = cloud[:, 3] > 0
    ax.scatter(cloud[~ok, 2], cloud[~ok, col], s=4, c="0.8", label="screened, infeasible")
    ax.scatter(cloud[ok, 2], cloud[ok, col], s=4, c="tab:blue", alpha=0.4,
               label="screened, feasible")
    front = tuning.pareto_front(cloud[ok][:, [2, col]])
    pts = cloud[ok][front]
    ax.plot(pts[:, 2], pts[:, col], "k-", lw=1.2, label="Pareto front (screen)")
    agg = np.mean if objective == "mean" else np.max
    for j, label, marker in ((0, "base gains (time domain)", "s"),):
        x = max(v[j]["max_precession"] for v in verified) / limits.precession
        ax.plot(x, agg([v[j]["ratio"] for v in verified]), marker, c="tab:red", ms=8,
                label=label)
    for j in range(1, len(verified[0])):
        x = max(v[j]["max_precession"] for v in verified) / limits.precession
        feasible = all(v[j]["feasible"] for v in verified)
        ax.plot(x, agg([v[j]["ratio"] for v in verified]), "o" if feasible else "x",
                c="tab:green", ms=7, label="candidates (time domain)" if j == 1 else None)
    ax.set_xlabel(f"precession use: max |precession| / limit (screen: {limits.peak_factor:g} "
                  "sigma / limit)")
    ax.set_ylabel(f"{objective} FFT-area ratio (roll, damped / undamped)")
    ax.set_yscale("log")
    ax.axhline(0.15, c="0.5", ls=":", lw=1, label="thesis goal 0.15")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """``json.dump`` with numpy values, atomically (whole or absent; a failed write names
    the file: :class:`cosim.errors.WriteError`)."""
    from ...results_file import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=2, default=_json_default))


def write_rows_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Rows with the union of their keys as the header."""
    header: list[str] = []
    for r in rows:
        header += [k for k in r if k not in header]
    from ...results_file import atomic_target

    with atomic_target(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header)
        w.writeheader()
        w.writerows(rows)


def write(out: Path, *, args: Any, set_name: str, params: Any, seas: Sequence[Any],
          limits: Any, result: Any, screened: Sequence[Any], controllers: Sequence[Any],
          verified: Sequence[Sequence[Mapping[str, Any]]], best: int,
          fmu: Mapping[str, Any] | None, times: Mapping[str, float],
          load: Mapping[str, Sequence[float]], window: tuple[float, float], stop: float,
          base_label: str = "thesis") -> dict[str, Any]:
    """Write the four outputs into ``out``; returns the JSON report (with
    ``markdown_table``, the per-sea objective table)."""
    from gyrostab.design import tuning

    out.mkdir(parents=True, exist_ok=True)
    fam = tuning.family(result.family)
    screen = list(screened)
    rows = []
    for j, c in enumerate(controllers):
        role = base_label if j == 0 else ("tuned" if j == best else f"candidate {j}")
        if j == 0 and best == 0:
            role = f"{base_label} (= tuned)"
        for s, sea in enumerate(seas):
            v = verified[s][j]
            rows.append({"controller": role, "sea": sea.name,
                         "screen_ratio": screen[j].ratio[s], "ratio": v["ratio"],
                         "roll_rms_deg": math.degrees(v["roll_rms"]),
                         "undamped_roll_rms_deg": math.degrees(v["undamped_roll_rms"]),
                         "max_precession_deg": math.degrees(v["max_precession"]),
                         "max_precession_rate": v["max_precession_rate"],
                         "max_current": v["max_current"], "feasible": v["feasible"],
                         **{k: float(x) for k, x in fam.gains(c).items()}})
    write_rows_csv(out / "tune.csv", rows)
    pareto_plot(out / "pareto.png", result, verified, limits, result.objective)

    def per_sea(j: int) -> list[float]:
        return [float(verified[s][j]["ratio"]) for s in range(len(seas))]

    table = [f"| sea | {base_label} ratio | tuned ratio | {base_label} roll RMS [deg] | tuned "
             "roll RMS [deg] | tuned max precession [deg] |", "|---|---:|---:|---:|---:|---:|"]
    for s, sea in enumerate(seas):
        vt, vb = verified[s][0], verified[s][best]
        table.append(f"| {sea.name} | {vt['ratio']:.4f} | {vb['ratio']:.4f} | "
                     f"{math.degrees(vt['roll_rms']):.3f} | {math.degrees(vb['roll_rms']):.3f}"
                     f" | {math.degrees(vb['max_precession']):.1f} |")
    for name, agg in (("mean", np.mean), ("worst", np.max)):
        table.append(f"| **{name}** | {agg(per_sea(0)):.4f} | {agg(per_sea(best)):.4f} | | | |")
    markdown_table = "\n".join(table)
    outcome = outcome_text(verified, best, seas, limits, result.objective, base_label)
    stage_lines = [f"| {k} | {v:.1f} |" for k, v in times.items()]
    md = [
        f"# Tuning: {result.family} on `{set_name}` ({result.objective} over {len(seas)} seas)",
        "",
        "Objective: the FFT-area ratio of roll (damped / undamped, band 0-"
        f"{tuning.BAND_HZ:g} Hz), time domain (gyrostab.reference fast path, {stop:g} s, "
        f"window {window[0]:g}-{window[1]:g} s). Limits: precession "
        f"{math.degrees(limits.precession):.1f} deg, rate {limits.precession_rate:g} rad/s, "
        f"current {limits.current:g} A (screen: {limits.peak_factor:g} sigma).",
        "",
        "## Outcome", "", outcome, "",
        "## Gains", "", gains_table(fam, controllers[0], controllers[best], base_label), "",
        "## Objective per sea state (time domain)", "", markdown_table, "",
        "## Stages", "", "| stage | wall time [s] |", "|---|---:|", *stage_lines, "",
        f"Load average (1, 5, 15 min) at start {tuple(round(x, 2) for x in load['start'])}, "
        f"at end {tuple(round(x, 2) for x in load['end'])}. Screen: "
        f"{result.n_evaluations} candidates, {result.microseconds_per_evaluation:.0f} us per "
        f"candidate over all {len(seas)} seas (the figures of one candidate on one sea cost "
        f"{result.microseconds_per_evaluation / len(seas):.0f} us).", "",
    ]
    if fmu is not None:
        md += ["## FMU co-simulation of the tuned gains", "",
               f"Sea {fmu['sea']}: FFT-area ratio {fmu['ratio']:.4f} (reference fast path "
               f"{verified[0][best]['ratio']:.4f}), roll RMS {fmu['roll_rms_deg']:.3f} deg, "
               f"max precession {fmu['precession_max_deg']:.1f} deg; wall "
               f"{fmu['wall_time']:.1f} s (+ baseline {fmu['baseline_wall_time']:.1f} s).", ""]
    from ...results_file import atomic_write_text

    atomic_write_text(out / "tune.md", "\n".join(md))
    report = {"set": set_name, "family": result.family, "objective": result.objective,
              "base_label": base_label,
              "seas": [s.name for s in seas],
              "thesis_gains": fam.gains(controllers[0]),
              "tuned_gains": fam.gains(controllers[best]),
              "base_ratio": per_sea(0), "tuned_ratio": per_sea(best),
              "screen_us_per_candidate": result.microseconds_per_evaluation,
              "n_screened": result.n_evaluations, "times": dict(times),
              "load": {k: list(v) for k, v in load.items()}, "fmu": fmu, "rows": rows,
              "base_gains_kept": best == 0, "outcome": outcome,
              "markdown_table": markdown_table}
    write_json(out / "tune.json", report)
    return report
