"""Report section 10: the thesis cases under the rigid-body gimbal against the thesis's equations.

The performance rows of section 8 at T_M 1 (LQR and PV-PI at 1000 / 1500 / 2000 rpm), each run
with ``gyro.model = "thesis"`` (the default) and ``"rigid_body"`` (docs/gyro-dynamics.md: the
roll inertia varying with α, the Coriolis, centrifugal and spin-up terms, Table 3.1
inertias), over :data:`cosim.studies.seeds.DEFAULT_SEED_COUNT` seeds, each with its own
undamped twin of the same model, by the fast monolithic reference's vectorised batch
(:func:`cosim.studies.seeds.reference_seed_rows`). Table: roll RMS and FFT-area ratio of both
models and their difference paired by seed; figure ``rigid_body_sensitivity.png``.

``--quick``: 3 seeds of 20 s runs (controller on at 2 s), the 1000 rpm rows only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .document import Report, md_table, pyplot

__all__ = ["RIGID_BODY_ROWS", "paired_difference", "rigid_body_rows", "section_rigid_body"]

#: Thesis cases compared (section 8's rows at T_M 1).
RIGID_BODY_ROWS = ("lqr_1000", "lqr_1500", "lqr_2000", "pvpi_1000", "pvpi_1500", "pvpi_2000")
_QUICK_ROWS = ("lqr_1000", "pvpi_1000")
_MODELS = ("thesis", "rigid_body")


def paired_difference(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]],
                      key: str) -> dict[str, float | None]:
    """Mean ± sd over seeds of ``a[key] − b[key]`` (paired by seed) and of the same relative
    to ``b[key]`` [%]."""
    by_seed = {s["seed"]: s.get(key) for s in b}
    diff, rel = [], []
    for s in a:
        ref = by_seed.get(s["seed"])
        if s.get(key) is not None and ref:
            diff.append(float(s[key]) - float(ref))
            rel.append(100.0 * (float(s[key]) - float(ref)) / float(ref))
    d, r = np.array(diff), np.array(rel)
    return {"mean": float(d.mean()) if d.size else None,
            "sd": float(d.std(ddof=1)) if d.size > 1 else None,
            "rel_mean": float(r.mean()) if r.size else None,
            "rel_sd": float(r.std(ddof=1)) if r.size > 1 else None, "n": float(d.size)}


def rigid_body_rows(cases: Sequence[str], seeds: Sequence[int], *,
                    stop_time: float | None = None, window: tuple[float, float] | None = None,
                    extra: Mapping[str, Any] | None = None) -> dict[str, list[dict[str, Any]]]:
    """Per-seed summaries, label ``"<case>/<model>"``, of every case under both gyro models
    (the fast reference's vectorised batch: each run is its single fast run bit for bit)."""
    from cosim.studies import seeds as sd

    from ...interrupt import check

    # both models in one batch: it steps each model's runs in chunks of their own (the
    # thesis's runs skip the held torques), on two cores one process each
    rows = [(f"{case}/{model}", case, {**dict(extra or {}), "gyro.model": model})
            for model in _MODELS for case in cases]
    return sd.reference_seed_rows(rows, seeds, stop_time=stop_time, window=window,
                                  between_batches=check)


def section_rigid_body(rep: Report) -> None:
    """Add section 10 to ``rep`` (``rep.quick`` selects the short variant)."""
    from cosim.studies import seeds as sd
    from gyrostab import parameters

    quick = bool(rep.quick)
    n_seeds = 3 if quick else sd.DEFAULT_SEED_COUNT
    seed_set = sd.seed_list(n_seeds)
    cases = _QUICK_ROWS if quick else RIGID_BODY_ROWS
    extra = ({"controller.enable_time": 2.0, "controller.ramp_time": 3.0,
              "gyro.spin_acceleration": 0.0} if quick else {})
    results = rigid_body_rows(cases, seed_set, stop_time=20.0 if quick else None,
                              window=(8.0, 20.0) if quick else None, extra=extra)
    gyro = parameters.load("gyro", "rigid_body")
    delta = (gyro.gimbal_inertia_z + gyro.spin_inertia - gyro.gimbal_inertia_x
             - gyro.flywheel_transverse_inertia)
    table = []
    rel: dict[str, tuple[list[float], list[float]]] = {"roll_rms_deg": ([], []),
                                                       "fft_area_ratio": ([], [])}
    for case in cases:
        thesis, rigid = results[f"{case}/thesis"], results[f"{case}/rigid_body"]
        cells: list[str] = [case]
        for key, spec in (("roll_rms_deg", ".4f"), ("fft_area_ratio", ".4f")):
            st_t, st_r = sd.aggregate(thesis)[key], sd.aggregate(rigid)[key]
            diff = paired_difference(rigid, thesis, key)
            cells += [sd.format_mean_sd(st_t, spec), sd.format_mean_sd(st_r, spec),
                      _diff_cell(diff, spec)]
            rel[key][0].append(diff["rel_mean"] if diff["rel_mean"] is not None else np.nan)
            rel[key][1].append(diff["rel_sd"] if diff["rel_sd"] is not None else 0.0)
        max_t = sd.aggregate(thesis)["precession_max_deg"]
        max_r = sd.aggregate(rigid)["precession_max_deg"]
        cells += [sd.format_mean_sd(max_t, ".1f"), sd.format_mean_sd(max_r, ".1f")]
        table.append(cells)
    text = (f"## 10. The rigid-body gimbal (fast reference, {n_seeds} seeds)\n\n"
            "Each thesis case with the thesis's gyro equations (eqs 2.37/2.38, the default) "
            "and with `gyro.model = \"rigid_body\"`: the exact rigid gimbal and flywheel "
            f"(Table 3.1 inertias, ΔI = {delta:.5f} kg·m²; roll inertia I44 + ΔI sin²α, "
            "Coriolis, centrifugal and spin-up terms; docs/gyro-dynamics.md, checked against "
            "MuJoCo in tests/multibody). Same seeds (sea and sensor) for both; each run has "
            "the undamped twin of its own model. Cells: mean ± sd over the seeds; Δ = "
            "rigid body − thesis paired by seed, with the relative difference.\n\n")
    if quick:
        text += ("**--quick:** 3 seeds of 20 s runs (controller on at 2 s): the machinery "
                 "only.\n\n")
    text += md_table(["case", "roll RMS [deg] thesis", "roll RMS rigid body", "Δ roll RMS",
                      "FFT-area ratio thesis", "FFT-area ratio rigid body", "Δ FFT-area ratio",
                      "precession MAX [deg] thesis", "precession MAX rigid body"], table)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    x = np.arange(len(cases))
    for offset, key, label in ((-0.18, "roll_rms_deg", "roll RMS"),
                               (0.18, "fft_area_ratio", "FFT-area ratio")):
        ax.bar(x + offset, rel[key][0], width=0.34, yerr=rel[key][1], capsize=3, label=label)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(x, list(cases))
    ax.set_ylabel("rigid body − thesis [%]")
    ax.set_title(f"Rigid-body gimbal vs eqs 2.37/2.38, {n_seeds} seeds (mean ± sd)")
    ax.legend()
    text += "\n\n" + rep.save(fig, "rigid_body_sensitivity.png")
    rep.add(text)
    for case in cases[:1]:
        diff = paired_difference(results[f"{case}/rigid_body"], results[f"{case}/thesis"],
                                 "roll_rms_deg")
        rep.row(f"{case}: roll RMS, rigid-body gimbal − thesis's equations",
                _diff_cell(diff, ".4f"), "–", f"{n_seeds} seeds, fast reference")


def _diff_cell(diff: Mapping[str, float | None], spec: str) -> str:
    if diff["mean"] is None:
        return "–"
    sd_text = "" if diff["sd"] is None else f" ± {diff['sd']:{spec}}"
    rel_text = "" if diff["rel_mean"] is None else (
        f" ({diff['rel_mean']:+.2f}" + ("" if diff["rel_sd"] is None
                                        else f" ± {diff['rel_sd']:.2f}") + " %)")
    return f"{diff['mean']:+{spec}}{sd_text}{rel_text}"
