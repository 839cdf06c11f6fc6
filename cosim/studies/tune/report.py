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

__all__ = ["write", "gains_table", "outcome_text", "robustness_table", "pareto_plot",
           "write_json", "write_rows_csv"]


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
                 limits: Any, objective: str, base_label: str = "thesis",
                 base_screen: Any = None) -> str:
    """In words: whether the tuned gains beat the base (thesis's) gains and why, and whether
    the base gains were kept.

    ``verified[s][j]`` are the time-domain figures of controller ``j`` on sea (and seed)
    ``s`` (:func:`gyrostab.design.tuning.time_domain_figures`; ``j = 0`` the base gains),
    ``best`` the selected controller. The objective is the FFT-area ratio (lower is better).
    ``base_screen`` is the base gains' :class:`gyrostab.design.tuning.Evaluation`: a noise or
    margin bound it breaks is named too.
    """
    from gyrostab.design import tuning

    agg = np.mean if objective == "mean" else np.max
    base = [float(v[0]["ratio"]) for v in verified]
    tuned = [float(v[best]["ratio"]) for v in verified]
    broken = _robustness_broken(base_screen, limits) if base_screen is not None else []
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
    head = (f"The {base_label} gains break a limit ("
            + "; ".join(broken) + "), so they cannot be the answer; the tuned gains are the "
            f"best that meet every limit ({figures}).")
    if agg(tuned) >= agg(base):
        return (head + f" They are worse than the {base_label} gains on {len(seas) - better} "
                f"of {len(seas)} seas: the price of staying within the limits. The "
                f"{base_label} gains are not kept.")
    return head + f" They are also better on {better} of {len(seas)} seas."


def _robustness_broken(ev: Any, limits: Any) -> list[str]:
    """The noise and margin bounds an evaluation breaks, in words."""
    out = []
    for key, label in (("rate_cmd", "rate command"), ("current", "current")):
        gain = ev.noise_gain.get(key, math.nan)
        if gain > limits.noise_gain:
            out.append(f"noise gain to the {label} {gain:.2f} x > {limits.noise_gain:g} x")
    worst = ev.worst_margins
    if worst and not worst.get("stable", 1.0):
        out.append(f"unstable on a ship of +-{100 * limits.ship_spread:g} %")
    elif worst:
        if worst["gain_margin_db"] < limits.gain_margin_db:
            out.append(f"gain margin {worst['gain_margin_db']:.1f} dB < "
                       f"{limits.gain_margin_db:g} dB")
        if worst["phase_margin_deg"] < limits.phase_margin_deg:
            out.append(f"phase margin {worst['phase_margin_deg']:.1f} deg < "
                       f"{limits.phase_margin_deg:g} deg (worst over the ship "
                       f"+-{100 * limits.ship_spread:g} %)")
    return out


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


def _run_table(runs: Sequence[Any], verified: Sequence[Sequence[Mapping[str, Any]]],
               j_base: int, j_tuned: int, base_label: str) -> list[str]:
    """Markdown rows: per sea and seed, the base and the tuned gains side by side."""
    b, t = base_label, "tuned"
    lines = [f"| sea, seed | ratio {b} | ratio {t} | roll RMS {b} [deg] | roll RMS {t} [deg] "
             f"| max precession {b} [deg] | max precession {t} [deg] | max current {b} [A] | "
             f"max current {t} [A] | at current limit {b} [s] | at current limit {t} [s] | "
             f"command step RMS {b} [rad/s] | command step RMS {t} [rad/s] |",
             "|---|" + "---:|" * 12]

    def cell(v: Mapping[str, Any]) -> tuple[str, ...]:
        flag = "" if v["feasible"] else " (!)"
        return (f"{v['ratio']:.4f}", f"{math.degrees(v['roll_rms']):.3f}",
                f"{math.degrees(v['max_precession']):.1f}{flag}", f"{v['max_current']:.2f}",
                f"{v['time_at_current_limit']:.2f}", f"{v.get('command_step_rms', math.nan):.4f}")

    for r, run in enumerate(runs):
        vb, vt = cell(verified[r][j_base]), cell(verified[r][j_tuned])
        lines.append(f"| {run.name} | " + " | ".join(x for pair in zip(vb, vt, strict=True)
                                                     for x in pair) + " |")
    for name, agg in (("mean", np.mean), ("worst", np.max)):
        rb = agg([v[j_base]["ratio"] for v in verified])
        rt = agg([v[j_tuned]["ratio"] for v in verified])
        pb = max(math.degrees(v[j_base]["max_precession"]) for v in verified)
        pt = max(math.degrees(v[j_tuned]["max_precession"]) for v in verified)
        ib = max(v[j_base]["max_current"] for v in verified)
        it = max(v[j_tuned]["max_current"] for v in verified)
        tb = max(v[j_base]["time_at_current_limit"] for v in verified)
        tt = max(v[j_tuned]["time_at_current_limit"] for v in verified)
        peaks = (f"{pb:.1f} | {pt:.1f} | {ib:.2f} | {it:.2f} | {tb:.2f} | {tt:.2f}"
                 if name == "worst" else " | | | | | ")
        lines.append(f"| **{name}** | {rb:.4f} | {rt:.4f} | | | {peaks} | | |")
    return lines


def robustness_table(evaluations: Sequence[Any], labels: Sequence[str], limits: Any) -> str:
    """Markdown: noise gains and stability margins of the linear loop per controller."""
    lines = ["| figure | bound | " + " | ".join(labels) + " |",
             "|---|---|" + "---:|" * len(labels)]

    def row(name: str, bound: str, values: Sequence[str]) -> None:
        lines.append(f"| {name} | {bound} | " + " | ".join(values) + " |")

    row("noise gain to the rate command [x base]", f"<= {limits.noise_gain:g}",
        [f"{e.noise_gain['rate_cmd']:.2f}" for e in evaluations])
    row("noise gain to the current [x base]", f"<= {limits.noise_gain:g}",
        [f"{e.noise_gain['current']:.2f}" for e in evaluations])
    row("noise sigma of the rate command [rad/s]", "",
        [f"{e.noise['rate_cmd']:.4f}" for e in evaluations])
    row("noise sigma of the current [A]", "", [f"{e.noise['current']:.3f}" for e in evaluations])
    row("gain margin, nominal ship [dB]", "", [f"{e.margins.gain_margin_db:.1f}"
                                               for e in evaluations])
    row("phase margin, nominal ship [deg]", "", [f"{e.margins.phase_margin_deg:.1f}"
                                                 for e in evaluations])
    row("disk margin, nominal ship [dB / deg]", "",
        [f"{e.margins.disk_gain_margin_db:.1f} / {e.margins.disk_phase_margin_deg:.1f}"
         for e in evaluations])
    row("crossover frequency, nominal ship [rad/s]", "",
        [f"{e.margins.gain_crossover_frequency:.3g}" for e in evaluations])
    spread = f"ship +-{100 * limits.ship_spread:g} %"
    row(f"gain margin, worst {spread} [dB]", f">= {limits.gain_margin_db:g}",
        [f"{e.worst_margins['gain_margin_db']:.1f}" for e in evaluations])
    row(f"phase margin, worst {spread} [deg]", f">= {limits.phase_margin_deg:g}",
        [f"{e.worst_margins['phase_margin_deg']:.1f}" for e in evaluations])
    row(f"disk margin alpha, worst {spread}", "",
        [f"{e.worst_margins['disk_margin']:.3f}" for e in evaluations])
    row(f"stable on every ship of {spread}", "",
        ["yes" if e.worst_margins["stable"] else "NO" for e in evaluations])
    return "\n".join(lines)


def _failures(runs: Sequence[Any], verified: Sequence[Sequence[Mapping[str, Any]]], j: int,
              limits: Any) -> list[str]:
    from gyrostab.design import tuning

    out = []
    for r, run in enumerate(runs):
        v = verified[r][j]
        for name in tuning.CONSTRAINTS:
            if v["violation"][name] >= 0.0:
                out.append(f"{_limit_text(name, v[f'max_{name}'], getattr(limits, name))} on "
                           f"{run.name}")
    return out


def _rows(role: str, split: str, runs: Sequence[Any], verified: Sequence[Sequence[Any]],
          j: int, controller: Any, fam: Any, screen: Any, screen_ratio: Sequence[float]
          ) -> list[dict[str, Any]]:
    rows = []
    for r, run in enumerate(runs):
        v = verified[r][j]
        rows.append({"controller": role, "split": split, "sea": run.name,
                     "seed": run.seed, "screen_ratio": screen_ratio[r], "ratio": v["ratio"],
                     "roll_rms_deg": math.degrees(v["roll_rms"]),
                     "undamped_roll_rms_deg": math.degrees(v["undamped_roll_rms"]),
                     "max_precession_deg": math.degrees(v["max_precession"]),
                     "max_precession_rate": v["max_precession_rate"],
                     "max_current": v["max_current"],
                     "time_at_current_limit": v["time_at_current_limit"],
                     "command_step_rms": v.get("command_step_rms", math.nan),
                     "feasible": v["feasible"],
                     "noise_gain_rate_cmd": screen.noise_gain["rate_cmd"],
                     "noise_gain_current": screen.noise_gain["current"],
                     "gain_margin_db": screen.margins.gain_margin_db,
                     "phase_margin_deg": screen.margins.phase_margin_deg,
                     "worst_gain_margin_db": screen.worst_margins["gain_margin_db"],
                     "worst_phase_margin_deg": screen.worst_margins["phase_margin_deg"],
                     **{k: float(x) for k, x in fam.gains(controller).items()}})
    return rows


def write(out: Path, *, args: Any, set_name: str, params: Any, seas: Sequence[Any],
          held_out: Sequence[Any], limits: Any, result: Any, screened: Sequence[Any],
          controllers: Sequence[Any], verified: Sequence[Sequence[Mapping[str, Any]]],
          held_verified: Sequence[Sequence[Mapping[str, Any]]], best: int,
          fmu: Mapping[str, Any] | None, times: Mapping[str, float],
          load: Mapping[str, Sequence[float]], window: tuple[float, float], stop: float,
          base_label: str = "thesis") -> dict[str, Any]:
    """Write the four outputs into ``out``; returns the JSON report (with
    ``markdown_table``, the train and held-out tables, ``outcome`` and
    ``held_out_failures``).

    ``seas`` are the training runs (seas with their seeds), ``verified[run][controller]``
    their time-domain figures; ``held_out`` / ``held_verified[run]`` the held-out runs of the
    base gains (index 0) and the result (index 1).
    """
    from gyrostab.design import tuning

    out.mkdir(parents=True, exist_ok=True)
    fam = tuning.family(result.family)
    screen = list(screened)
    names = [s.name for s in result.seas]

    def screen_ratios(runs: Sequence[Any], j: int) -> list[float]:
        """The screen's ratio of the run's sea (nan for a sea it did not screen)."""
        ratios = []
        for run in runs:
            base = run.name.split(", seed ")[0]
            ratios.append(screen[j].ratio[names.index(base)] if base in names else math.nan)
        return ratios

    rows = []
    for j, c in enumerate(controllers):
        role = base_label if j == 0 else ("tuned" if j == best else f"candidate {j}")
        if j == 0 and best == 0:
            role = f"{base_label} (= tuned)"
        rows += _rows(role, "train", seas, verified, j, c, fam, screen[j],
                      screen_ratios(seas, j))
    if held_out:
        for k, j in ((0, 0), (1, best)):
            role = base_label if k == 0 else "tuned"
            rows += _rows(role, "held-out", held_out, held_verified, k, controllers[j], fam,
                          screen[j], screen_ratios(held_out, j))
    write_rows_csv(out / "tune.csv", rows)
    pareto_plot(out / "pareto.png", result, verified, limits, result.objective)
    train_table = "\n".join(_run_table(seas, verified, 0, best, base_label))
    held_table = ("\n".join(_run_table(held_out, held_verified, 0, 1, base_label))
                  if held_out else "")
    markdown_table = ("Training seas and seeds (time domain, limits over the whole run):\n\n"
                      + train_table)
    if held_out:
        markdown_table += "\n\nHeld-out seeds and seas (not seen by the search):\n\n" \
            + held_table
    failures = _failures(held_out, held_verified, 1, limits) if held_out else []
    outcome = outcome_text(verified, best, seas, limits, result.objective, base_label,
                           base_screen=screen[0])
    if held_out:
        outcome += (" Held-out check: PASSED (every limit met on "
                    f"{len(held_out)} held-out runs)." if not failures else
                    " Held-out check: FAILED (" + "; ".join(failures) + ").")
    labels = [base_label, "tuned"] if best else [f"{base_label} (= tuned)"]
    evals = [screen[0], screen[best]] if best else [screen[0]]
    stage_lines = [f"| {k} | {v:.1f} |" for k, v in times.items()]
    md = [
        f"# Tuning: {result.family} on `{set_name}` ({result.objective} over {len(seas)} "
        "training runs)",
        "",
        "Objective: the FFT-area ratio of roll (damped / undamped, band 0-"
        f"{tuning.BAND_HZ:g} Hz, window {window[0]:g}-{window[1]:g} s), time domain "
        f"(gyrostab.reference fast path, {stop:g} s). Limits over the whole run, starter "
        f"ramp included: precession {math.degrees(limits.precession):.1f} deg, rate "
        f"{limits.precession_rate:g} rad/s, current {limits.current:g} A (screen: "
        f"{limits.peak_factor:g} sigma). Linear loop: noise gains <= {limits.noise_gain:g} x "
        f"the {base_label} gains', gain margin >= {limits.gain_margin_db:g} dB and phase "
        f"margin >= {limits.phase_margin_deg:g} deg on the ship and on it with +-"
        f"{100 * limits.ship_spread:g} % inertia, damping and stiffness.",
        "",
        "## Outcome", "", outcome, "",
        "## Gains", "", gains_table(fam, controllers[0], controllers[best], base_label), "",
        "## Noise gains and stability margins (linear loop, broken at the rate command)", "",
        robustness_table(evals, labels, limits), "",
        "## Training seas and seeds (time domain, limits over the whole run)", "",
        train_table, "",
        "(!) marks a run that breaks a limit.", "",
    ]
    if held_out:
        md += ["## Held-out seeds and seas (not seen by the search)", "", held_table, ""]
    md += [
        "## Stages", "", "| stage | wall time [s] |", "|---|---:|", *stage_lines, "",
        f"Load average (1, 5, 15 min) at start {tuple(round(x, 2) for x in load['start'])}, "
        f"at end {tuple(round(x, 2) for x in load['end'])}. Screen: "
        f"{result.n_evaluations} candidates, {result.microseconds_per_evaluation:.0f} us per "
        f"candidate over {len(names)} seas and every ship of the spread.", "",
    ]
    if fmu is not None:
        md += ["## FMU co-simulation of the tuned gains", "",
               f"{fmu['sea']}: FFT-area ratio {fmu['ratio']:.4f} (reference fast path "
               f"{verified[0][best]['ratio']:.4f}), roll RMS {fmu['roll_rms_deg']:.3f} deg, "
               f"max precession {fmu['precession_max_deg']:.1f} deg (fast path "
               f"{math.degrees(verified[0][best]['max_precession']):.1f}), max current "
               f"{fmu['current_max']:.2f} A; wall {fmu['wall_time']:.1f} s (+ baseline "
               f"{fmu['baseline_wall_time']:.1f} s).", ""]
    from ...results_file import atomic_write_text

    atomic_write_text(out / "tune.md", "\n".join(md))
    report = {"set": set_name, "family": result.family, "objective": result.objective,
              "base_label": base_label,
              "seas": [s.name for s in seas], "held_out": [s.name for s in held_out],
              "thesis_gains": fam.gains(controllers[0]),
              "tuned_gains": fam.gains(controllers[best]),
              "base_ratio": [float(v[0]["ratio"]) for v in verified],
              "tuned_ratio": [float(v[best]["ratio"]) for v in verified],
              "robustness": {lab: _robust_dict(e) for lab, e in zip(labels, evals,
                                                                    strict=True)},
              "limits": {f: getattr(limits, f) for f in (
                  "precession", "precession_rate", "current", "peak_factor", "noise_gain",
                  "gain_margin_db", "phase_margin_deg", "ship_spread")},
              "screen_us_per_candidate": result.microseconds_per_evaluation,
              "n_screened": result.n_evaluations, "times": dict(times),
              "load": {k: list(v) for k, v in load.items()}, "fmu": fmu, "rows": rows,
              "base_gains_kept": best == 0, "outcome": outcome,
              "held_out_failures": failures, "markdown_table": markdown_table}
    write_json(out / "tune.json", report)
    return report


def _robust_dict(ev: Any) -> dict[str, Any]:
    m = ev.margins
    return {"noise_gain": dict(ev.noise_gain), "noise_sigma": dict(ev.noise),
            "nominal": {"gain_margin_db": m.gain_margin_db,
                        "phase_margin_deg": m.phase_margin_deg,
                        "disk_margin": m.disk_margin,
                        "crossover_frequency": m.gain_crossover_frequency},
            "worst": dict(ev.worst_margins)}
