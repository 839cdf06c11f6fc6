"""``python -m cosim run --seeds N``: statistics over N seeds, the first seed checked by the FMUs.

Seed ``s`` adds ``wave.seed = sensor.seed = s`` to the ``--param`` overrides; the first seed is
the ``--param wave.seed`` value, else the thesis case's, else 2024
(:func:`cosim.studies.seeds.seed_list`).

1. The check: the first seed runs through the FMUs (and its baseline) exactly as ``run``
   does, into ``DIR/seed_<s>/`` (results.csv, baseline.csv, summary.json).
2. The statistics: every seed (and its undamped twin) by the fast monolithic reference in one
   vectorised batch (:func:`cosim.studies.seeds.reference_seed_rows`), over the FMU run's
   statistics window; mean ± sd are printed.
3. The difference between the FMU run and the batch's run of the same seed, figure by figure,
   printed and kept in ``DIR/seeds.json`` (``check``) beside every summary and the statistics.

When the reference cannot stand for the system (the parameter set names no thesis case, the
run has timed events, starts after 0 s, or an override the reference does not know) every seed
runs through the FMUs one after another instead (``DIR/seed_<s>/`` each), and the output says
why. Exit status as for ``run``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import EXIT_OK, UsageError, one_line
from .run import (
    SEEDS_OUTPUTS,
    RunPlan,
    has_variable,
    keep_interrupted_run,
    plan_run,
    prepare_out_dir,
    print_warnings,
    simulate_both,
    summary_of,
    write_summary,
)

__all__ = ["run_seeds", "batch_unavailable", "check_differences", "BATCH_ENGINE", "FMU_ENGINE"]

FMU_ENGINE = "co-simulation (FMUs)"
BATCH_ENGINE = "reference-fast (vectorised batch)"


def batch_unavailable(plan: RunPlan) -> str | None:
    """Why the fast reference cannot stand for this run's system (None: it can)."""
    if plan.thesis_case is None:
        return f"the parameter set {plan.set_name!r} names no thesis case"
    if plan.events:
        return "the run has timed events"
    if plan.start_time != 0.0:
        return f"the run starts at {plan.start_time:g} s"
    try:
        plan.thesis_case.params.with_overrides(dict(plan.params))
    except Exception as exc:  # a variable of the FMUs the reference's parameters do not have
        return f"an override the reference does not take ({one_line(exc)})"
    return None


def check_differences(fmu: Mapping[str, Any], reference: Mapping[str, Any]
                      ) -> dict[str, dict[str, float | None]]:
    """``{figure: {"fmu", "reference", "difference"}}`` of two summaries of one seed."""
    from ..studies.seeds import PERFORMANCE_KEYS

    out: dict[str, dict[str, float | None]] = {}
    for key in PERFORMANCE_KEYS:
        a, b = fmu.get(key), reference.get(key)
        out[key] = {"fmu": a, "reference": b,
                    "difference": None if a is None or b is None else float(a) - float(b)}
    return out


def _fmu_seed(plan: RunPlan, seed: int, with_baseline: bool, out: Any) -> dict[str, Any]:
    """Run one seed through the FMUs into ``DIR/seed_<seed>/``; its summary."""
    from ..studies.seeds import seeded_overrides

    one = dataclasses.replace(plan, params={**plan.params, **seeded_overrides(seed)},
                              out_dir=plan.out_dir / f"seed_{seed}")
    one.out_dir.mkdir(parents=True, exist_ok=True)  # new: the parent is claimed
    result, baseline = simulate_both(one, with_baseline=with_baseline)
    if baseline is not None:
        baseline.decimated(one.record_every).to_csv(one.out_dir / "baseline.csv")
    s = summary_of(one, result, baseline)
    s["seed"] = seed
    s["engine"] = FMU_ENGINE
    write_summary(s, one.out_dir / "summary.json")
    print_warnings(s)
    print(f"seed {seed} ({FMU_ENGINE}): roll RMS {s.get('roll_rms_deg') or float('nan'):.4f} "
          f"deg, FFT-area ratio {s.get('fft_area_ratio') or float('nan'):.4f}", file=out,
          flush=True)
    return s


def _batch_summaries(plan: RunPlan, seeds: list[int], window: Any, with_baseline: bool
                     ) -> list[dict[str, Any]]:
    """Every seed's summary by the fast reference's vectorised batch."""
    from ..studies.seeds import reference_seed_rows

    case = plan.thesis_case
    stop = plan.stop_time if plan.stop_time is not None else case.stop_time
    rows = reference_seed_rows([("run", case.name, dict(plan.params))], seeds,
                               stop_time=stop, window=window, baseline=with_baseline)
    return rows["run"]


def _print_check(check: Mapping[str, Mapping[str, float | None]], seed: int, out: Any) -> None:
    parts = []
    for key, label, unit in (("roll_rms_deg", "roll RMS", " deg"),
                             ("precession_rms_deg", "precession RMS", " deg"),
                             ("fft_area_ratio", "FFT-area ratio", "")):
        entry = check.get(key) or {}
        a, b, d = entry.get("fmu"), entry.get("reference"), entry.get("difference")
        if a is None or b is None or d is None:
            continue
        relative = f", {100 * d / b:+.3f} %" if b else ""
        parts.append(f"{label} {a:.5f} vs {b:.5f}{unit} ({d:+.2e}{relative})")
    print(f"check, seed {seed}: FMUs vs the batch's run of the same seed: "
          + ("; ".join(parts) or "no figures to compare"), file=out)


def _write_seeds(path: Path, doc: Mapping[str, Any]) -> Path:
    """``seeds.json``, atomically (whole or absent)."""
    from ..results_file import atomic_write_text

    return atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def run_seeds(args: Any, out: Any) -> int:
    """``python -m cosim run --seeds N`` (see the module docstring)."""
    from ..interrupt import StopRequested, catch_signals, exit_status, requested
    from ..studies.seeds import aggregate, format_seed_table, seed_list

    with catch_signals(), contextlib.ExitStack() as owned:
        plan = plan_run(args)
        for name in ("wave.seed", "sensor.seed"):
            if not has_variable(plan.system, name):
                raise UsageError(f"--seeds: system {plan.system.name!r} has no {name}")
        owned.callback(prepare_out_dir(plan.out_dir, SEEDS_OUTPUTS).release)
        first = plan.params.get("wave.seed")
        if first is None:
            first = plan.thesis_case.params.wave.seed if plan.thesis_case is not None else 2024
        seeds = seed_list(int(args.seeds), int(first))
        with_baseline = not args.no_baseline
        why_not = batch_unavailable(plan)
        fmu_seeds = seeds if why_not is not None else seeds[:1]
        fmu: list[dict[str, Any]] = []
        for seed in fmu_seeds:
            try:
                fmu.append(_fmu_seed(plan, seed, with_baseline, out))
            except StopRequested as stop:
                one = dataclasses.replace(plan, out_dir=plan.out_dir / f"seed_{seed}")
                also = ""
                if fmu:  # the seeds done before: kept, with their statistics
                    path = _write_seeds(plan.out_dir / "seeds.json", {
                        "engine": FMU_ENGINE, "interrupted": True,
                        "stats": aggregate(fmu), "summaries": fmu})
                    also = (f"; the {len(fmu)} seed(s) done before and their statistics in "
                            f"{path}")
                return keep_interrupted_run(one, stop, also=also)
        record: dict[str, Any]
        if why_not is None:
            window = fmu[0].get("window")
            summaries = _batch_summaries(plan, seeds, None if window is None else tuple(window),
                                         with_baseline)
            check = check_differences(fmu[0], summaries[0])
            engine, source = BATCH_ENGINE, "the fast reference (vectorised batch)"
            record = {"engine": engine, "check": {"seed": seeds[0], "engine": FMU_ENGINE,
                                                  "summary": fmu[0], "figures": check}}
        else:
            print(f"--seeds: every seed through the FMUs: {why_not}", file=out)
            summaries, check = fmu, {}
            engine, source = FMU_ENGINE, "co-simulation through the FMUs"
            record = {"engine": engine, "batch_unavailable": why_not}
        stats = aggregate(summaries)
        thesis = summaries[0].get("thesis") if fmu[0].get("thesis_comparable") else {}
        path = _write_seeds(plan.out_dir / "seeds.json",
                            {**record, "stats": stats, "summaries": summaries})
        print(format_seed_table(stats, thesis, source=f"{len(summaries)} seeds, {source}:"),
              file=out)
        if check:
            _print_check(check, seeds[0], out)
        print(f"wrote {path} and " + ", ".join(f"seed_{s['seed']}/" for s in fmu)
              + f" ({FMU_ENGINE})", file=out)
        signum = requested()
        if signum is not None:
            return exit_status(signum)
    return EXIT_OK
