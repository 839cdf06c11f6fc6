"""Report section 9: seed statistics, the wave-band assumption and the PV-PI readings.

Every figure here comes from the fast monolithic reference
(:func:`cosim.studies.seeds.reference_seed_rows`: :func:`gyrostab.reference.simulate_batch`,
vectorised engine), not the FMUs (tests/cosim/test_vs_reference.py bounds the difference).
Tables:

* 9.1 mean ± sd over :data:`cosim.studies.seeds.DEFAULT_SEED_COUNT` seeds for every performance row
  of section 8, with the thesis's figure and its distance in sd;
* 9.2 the wave band 1 / 2 / 3 Hz (component count scaled to keep the bin width);
* 9.3 the PV-PI readings tried against the thesis's simulated PV-PI advantage
  (0.2385° vs LQR 0.3497°, Tables 6.2 / 6.5), with the closed-loop poles of each;
* a plain list of what is reproduced and what is not.

``--quick`` uses 3 seeds, 20 s runs (controller at 2 s), only the 1000 rpm rows and the band
table of LQR.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .document import Report, cell, md_table

__all__ = ["BANDS_HZ", "PVPI_READINGS", "CONSISTENT_SD", "section_seeds"]

#: Synthesis-band upper edges of the sensitivity table [Hz].
BANDS_HZ = (1.0, 2.0, 3.0)
#: A thesis figure within this many sd of our mean counts as reproduced.
CONSISTENT_SD = 2.0
#: PV-PI readings of Fig 6.1 / section 4.3 / Table 6.1 tried (label, controller overrides).
PVPI_READINGS: tuple[tuple[str, dict[str, float]], ...] = (
    ("R0: Fig 6.1 gains, eq 4.16 read as α/φ (default)", {}),
    ("R1: Table 6.1 exp 7 (K_E 0.01)", {"controller.ke": 0.01}),
    ("R2: Table 5.4 set (K_T 7, K_E 0.01)", {"controller.kt": 7.0, "controller.ke": 0.01}),
    ("R3: K_P and K_V swapped (e = 9 φ' + 1 φ)", {"controller.kp": 1.0, "controller.kv": 9.0}),
    ("R4: Table 6.1 exp 5 (K_P 20, K_E 0.01)", {"controller.kp": 20.0, "controller.ke": 0.01}),
)
_QUICK_ROWS = ("lqr_1000", "pvpi_1000")
_QUICK_SEEDS = 3


def _quick_overrides() -> dict[str, float]:
    return {"controller.enable_time": 2.0, "controller.ramp_time": 3.0,
            "gyro.spin_acceleration": 0.0}


def _thesis_ref(thesis: Mapping[str, Any], key: str) -> tuple[float | None, str]:
    """The thesis's simulated figure, else its experiment's (labelled)."""
    if isinstance(thesis.get(key), (int, float)):
        return float(thesis[key]), "sim"
    if isinstance(thesis.get("exp_" + key), (int, float)):
        return float(thesis["exp_" + key]), "exp"
    return None, ""


def _cell(stat: Mapping[str, Any], ref: float | None, kind: str, spec: str) -> str:
    from cosim.studies.seeds import format_mean_sd, sd_distance

    text = format_mean_sd(stat, spec)
    if ref is None:
        return text
    dist = sd_distance(ref, stat.get("mean"), stat.get("sd"))
    return text + f" ({kind} {ref:{spec}}" + ("" if dist is None else f", {dist:+.1f} sd") + ")"


def _pvpi_poles(overrides: Mapping[str, float], case: str = "pvpi_1000") -> str:
    """Oscillatory closed-loop poles (ideal actuator) of a PV-PI reading, and stability."""
    from gyrostab import controller, parameters

    p = parameters.system(case).with_overrides(dict(overrides))
    s, g, c = p.ship, p.gyro, p.controller
    momentum = g.spin_inertia * g.target_spin_speed
    roots = np.roots(controller.pvpi_characteristic_polynomial(
        s.inertia, s.damping, s.stiffness, momentum, c.kp, c.kv, c.kt, c.ki, c.ke, c.kei,
        n_gyros=g.n_gyros))
    osc = sorted((z for z in roots if z.imag > 1e-9), key=lambda z: z.imag)
    text = ", ".join(f"{z.real:.2f} ± {z.imag:.2f}j ({z.imag / (2 * math.pi):.2f} Hz)"
                     for z in osc)
    return (text or "real poles only") + ("" if np.all(roots.real < 0) else " UNSTABLE")


def _literal_eq_4_16_poles() -> str:
    from gyrostab import controller, parameters

    p = parameters.system("pvpi_1000")
    s, g, c = p.ship, p.gyro, p.controller
    roots = np.roots(controller.thesis_eq_4_17_polynomial(
        s.inertia, s.damping, s.stiffness, g.spin_inertia * g.target_spin_speed,
        c.kp, c.kv, c.kt, c.ki, c.ke, c.kei))
    worst = max(roots, key=lambda z: z.real)
    return (f"rightmost pole {worst.real:+.2f} ± {abs(worst.imag):.2f}j: "
            + ("unstable" if worst.real > 0 else "stable"))


def _paired_ratio(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]],
                  key: str = "roll_rms_deg") -> dict[str, float | None]:
    """Mean ± sd over seeds of a[key] / b[key] paired by seed."""
    by_seed = {s["seed"]: s.get(key) for s in b}
    ratios = []
    for s in a:
        ref = by_seed.get(s["seed"])
        if s.get(key) is not None and ref:
            ratios.append(float(s[key]) / float(ref))
    arr = np.array(ratios)
    return {"mean": float(arr.mean()) if arr.size else None,
            "sd": float(arr.std(ddof=1)) if arr.size > 1 else None, "n": float(arr.size)}


def section_seeds(rep: Report, perf_rows: Sequence[tuple[str, str, str]]) -> None:
    """Add section 9 to the report ``rep`` (a ``cosim.studies.report.document.Report``).

    Parameters
    ----------
    rep : Report
        Collects the markdown, the summary rows and the figures; ``rep.quick`` selects the
        short variant.
    perf_rows : sequence of (case, baseline case, thesis label)
        The performance rows of section 8.
    """
    from cosim.studies import seeds as sd
    from gyrostab import parameters
    from gyrostab.design import metrics

    quick = bool(rep.quick)
    n_seeds = _QUICK_SEEDS if quick else sd.DEFAULT_SEED_COUNT
    seed_set = sd.seed_list(n_seeds)
    extra = _quick_overrides() if quick else {}
    stop = 20.0 if quick else None
    window = (8.0, 20.0) if quick else None
    labels = {case: label for case, _, label in perf_rows}
    cases = [c for c in labels if not quick or c in _QUICK_ROWS]
    rows: list[tuple[str, str, dict[str, Any]]] = [(c, c, dict(extra)) for c in cases]
    same_as_default = {}  # band rows equal to the case's own sea reuse the 9.1 runs
    band_cases = _QUICK_ROWS[:1] if quick else _QUICK_ROWS
    seas = {case: parameters.system(case).wave for case in band_cases}
    for band in BANDS_HZ:
        ov = sd.band_overrides(band)
        for case in band_cases:
            if (math.isclose(ov["wave.omega_max"], seas[case].omega_max)
                    and ov["wave.n_components"] == seas[case].n_components):
                same_as_default[f"{case}@{band:g}"] = case
            else:
                rows.append((f"{case}@{band:g}", case, {**extra, **ov}))
    if not quick:
        rows += [(label, "pvpi_1000", dict(ov)) for label, ov in PVPI_READINGS[1:]]
    from ...interrupt import check

    results = sd.reference_seed_rows(rows, seed_set, stop_time=stop, window=window,
                                     between_batches=check)  # a stop ends the section
    for label, case in same_as_default.items():
        results[label] = results[case]
    goal = metrics.GOAL_FFT_AREA_RATIO
    band_hz = metrics.FFT_AREA_BAND_HZ

    # ---- 9.1 every performance row
    table1 = []
    verdicts: list[str] = []
    for case in cases:
        ss = results[case]
        st = sd.aggregate(ss)
        thesis = ss[0].get("thesis") or {}
        cells = []
        for key, spec in (("roll_rms_deg", ".4f"), ("roll_max_deg", ".3f"),
                          ("precession_rms_deg", ".2f"), ("precession_max_deg", ".1f"),
                          ("fft_area_ratio", ".3f")):
            ref, kind = _thesis_ref(thesis, key) if not quick else (None, "")
            cells.append(_cell(st[key], ref, kind, spec))
            dist = sd.sd_distance(ref, st[key]["mean"], st[key]["sd"])
            if key in ("roll_rms_deg", "fft_area_ratio") and dist is not None:
                verdicts.append(
                    f"{case} {key.replace('_deg', '').replace('_', ' ')}: thesis {kind} "
                    f"{ref:.4g} vs ours {sd.format_mean_sd(st[key], '.4g')} → {dist:+.1f} sd, "
                    + ("**reproduced**" if abs(dist) <= CONSISTENT_SD else "**not reproduced**"))
        share = st["passed"]["mean"]
        table1.append([case, labels[case], *cells, cell(st["psd_area_ratio"]["mean"], ".4f"),
                       "–" if share is None else f"{100 * share:.0f} %"])
    head = (f"## 9. Seed statistics, wave band, PV-PI readings (fast reference, "
            f"{n_seeds} seeds)\n\n"
            f"Source of every figure in this section: the fast monolithic reference "
            f"(`gyrostab.reference.simulate_batch`, vectorised engine), not the FMUs; it agrees "
            f"with the co-simulation to ~0.1 % in roll RMS. Seeds {seed_set[0]}, "
            f"{', '.join(str(s) for s in seed_set[1:4])}, … set both the sea (`wave.seed`) and "
            f"the sensor noise (`sensor.seed`); each damped run has its undamped twin. Cells: "
            f"mean ± sd (thesis figure, sim = simulation or exp = experiment, and how many sd "
            f"it lies from our mean). FFT-area ratio over 0–{band_hz:g} Hz; the goal is "
            f"< {goal:g}.\n\n")
    if quick:
        head += ("**--quick:** 3 seeds of 20 s runs (controller on at 2 s): the machinery "
                 "only, not comparable with the thesis.\n\n")
    text = head + "### 9.1 Every performance row\n\n" + md_table(
        ["case", "thesis", "roll RMS [deg]", "roll MAX [deg]", "precession RMS [deg]",
         "precession MAX [deg]", f"FFT-area ratio (f ≤ {band_hz:g} Hz)",
         "PSD-area ratio (mean)", f"seeds with ratio < {goal:g}"], table1)

    # ---- 9.2 the wave band
    table2 = []
    for case in band_cases:
        for band in BANDS_HZ:
            ss = results[f"{case}@{band:g}"]
            st = sd.aggregate(ss)
            n_comp = sd.band_overrides(band)["wave.n_components"]
            share = st["passed"]["mean"]
            table2.append([case, f"0.1–{band:g}", n_comp,
                           sd.format_mean_sd(st["baseline_roll_rms_deg"], ".3f"),
                           sd.format_mean_sd(st["roll_rms_deg"], ".4f"),
                           sd.format_mean_sd(st["fft_area_ratio"], ".4f"),
                           sd.format_mean_sd(st["psd_area_ratio"], ".4f"),
                           "–" if share is None else f"{100 * share:.0f} %"])
    text += ("\n\n### 9.2 The wave band (an assumption of ours; default 0.1–2 Hz)\n\n"
             "The thesis gives no synthesis band. The moment spectrum falls only as 1/ω above "
             "its peak, so the band decides how much excitation reaches the closed-loop "
             "resonances (ideal actuator, identified rig: LQR 1.30–1.42 Hz, PV-PI 1.41–1.69 Hz "
             "damped, at 1000–2000 rpm; open loop 0.82 Hz). A 1 Hz cut leaves them unexcited "
             "and flatters both controllers. Component count scaled to keep the 3.0 mHz bin; "
             "Hs and m0 are the formula's in every row.\n\n" + md_table(
                 ["case", "band [Hz]", "components", "undamped roll RMS [deg]",
                  "roll RMS [deg]", f"FFT-area ratio (f ≤ {band_hz:g} Hz)", "PSD-area ratio",
                  f"seeds < {goal:g}"], table2))

    # ---- 9.3 the PV-PI readings
    if not quick:
        lqr = results["lqr_1000"]
        table3 = []
        for label, ov in PVPI_READINGS:
            ss = results["pvpi_1000"] if not ov else results[label]
            st = sd.aggregate(ss)
            ratio = _paired_ratio(ss, lqr)
            th = ss[0].get("thesis") or {}
            table3.append([label, _cell(st["roll_rms_deg"], th.get("roll_rms_deg"), "sim", ".4f"),
                           _cell(st["precession_max_deg"], th.get("precession_max_deg"), "sim",
                                 ".1f"),
                           sd.format_mean_sd(st["fft_area_ratio"], ".3f"),
                           _cell(ratio, 0.2385 / 0.3497, "thesis", ".3f"), _pvpi_poles(ov)])
        text += ("\n\n### 9.3 PV-PI readings tried (1000 rpm, T_M 1, default band)\n\n"
                 "The thesis's simulated PV-PI roll RMS is 0.2385° against LQR 0.3497° "
                 "(Tables 6.2 / 6.5): PV-PI/LQR = 0.68. 'PV-PI/LQR' below is the roll-RMS ratio "
                 "paired by seed. Poles: closed loop with an ideal actuator.\n\n" + md_table(
                     ["reading", "roll RMS [deg]", "precession MAX [deg]", "FFT-area ratio",
                      "PV-PI/LQR roll RMS", "closed-loop poles"], table3)
                 + "\n\nNot simulated: eq 4.16 read literally (its left side θ̇₂/θ₁, i.e. the "
                   "upper controller's output integrated once more), which gives exactly the "
                   f"printed eq 4.17 polynomial: {_literal_eq_4_16_poles()} with the Fig 6.1 "
                   "gains, so that reading cannot be what the thesis simulated.")
    if verdicts:
        text += ("\n\n### 9.4 What is reproduced and what is not\n\n"
                 f"A thesis figure within {CONSISTENT_SD:g} sd of our seed mean counts as "
                 "reproduced.\n\n" + "\n".join(f"* {v}" for v in verdicts))
    rep.add(text)
    if not quick:
        for case in ("lqr_1000", "pvpi_1000"):
            st = sd.aggregate(results[case])
            th = results[case][0].get("thesis") or {}
            dist = sd.sd_distance(th.get("roll_rms_deg"), st["roll_rms_deg"]["mean"],
                                  st["roll_rms_deg"]["sd"])
            rep.row(f"{case}: roll RMS, {n_seeds} seeds (fast reference)",
                    sd.format_mean_sd(st["roll_rms_deg"], ".4f"),
                    cell(th.get("roll_rms_deg"), ".4f"),
                    "–" if dist is None else f"{dist:+.1f} sd")
