"""Reproduce the thesis in one command: ``python -m cosim report [--out DIR] [--quick]``.

Every time-domain study runs **through the six FMUs and the co-simulation master**
(:func:`cosim.run.simulate` on ``build/GyroStabilizer.ssp``); the linear analyses (motor
transfer function, controllability, LQR gains, root locus, closed-loop Bode) use
:mod:`gyrostab.design`, and the closed-form free decay / :mod:`gyrostab.reference` appear only
as cross-check columns. The result is ``DIR/report.md`` with PNG figures beside it, each table
holding our figure next to the thesis's own number and a note for every difference.

Sections (thesis numbering in brackets)

1. ship parameters, theoretical (Tab 3.1/3.2 → I44, C44 by eqs 4.11/4.13) vs identified
   (Tab 5.5);
2. precession motor transfer function (Tab 4.1, eq 4.7 with the eq 4.8 correction
   J·L = 1.19e-10, not 1.19e-9) and its Bode plot (corner ≈ 200 rad/s, Fig 4.4);
3. controllability (B44 = 0 vs 1.41) and the LQR gains of Table 6.4;
4. free decay from 20°, LQR vs PV-PI (Fig 4.8);
5. root locus over the flywheel momentum and closed-loop Bode, theoretical vs identified plant
   (Figs 5.10, 5.11);
6. system identification: chirps 0.5→2 Hz at 0.3/0.5/0.75/1 N·m, enclosure 0° / 60°
   (Table 5.1 layout);
7. the wave disturbance (PM, Hs 0.5 m, T 4 s, 17 kg, GM 0.15 m): time series and spectrum,
   for both readings of "T = 4 s" (mean period T1, the default; peak period Tp, ``*_tp``);
8. performance at 1000/1500/2000 rpm (Tables 6.2/6.3/6.5/6.6, Figs 6.1–6.10): RMS/MAX in the
   thesis windows, the FFT-area ratio (the verdict, goal < 0.15) against the thesis's FFT
   areas, the PSD-area ratio as a second figure;
9. seed statistics (mean ± sd over 11 seeds and the thesis's distance in sd), the wave-band
   sensitivity (1 / 2 / 3 Hz) and the PV-PI readings tried, all by the fast monolithic
   reference (:mod:`cosim.studies.report.seeds`), and a list of what is reproduced and what is not;
10. the thesis cases under the rigid-body gimbal (``gyro.model = "rigid_body"``) against the
    thesis's equations, 11 seeds, fast reference (:mod:`cosim.studies.report.rigid_body`).

Independent co-simulations run in parallel processes (``--jobs``, default the number of
cores, at most 2 on the project machine); each process loads the FMUs itself.

``--quick`` shortens every run (controller on at 2 s with a 3 s ramp, 20 s runs, one chirp);
its figures are then *not* comparable with the thesis's and the report says so. Run times:
docs/report.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time as _time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from ...errors import UsageError
from .. import DefaultSystem, system_to_run
from ..run_errors import failure_text
from .cases import PERF_ROWS, Case, Run, build_cases, load_run, run_cases, save_run
from .document import Report, md_table
from .linear import section_lqr, section_motor, section_root_locus, section_ship
from .rigid_body import section_rigid_body
from .runs import section_free_decay, section_performance, section_sysid, section_wave
from .seeds import section_seeds

__all__ = ["Case", "Run", "build_cases", "run_cases", "save_run", "load_run", "write_report",
           "main"]


def write_report(out: Path, runs: Mapping[str, Run], quick: bool, wall: float,
                 ssp: Path, jobs: int, interrupted: str | None = None,
                 planned: int | None = None) -> Path:
    """Compute every section from ``runs`` and write ``out/report.md``; return its path.

    ``interrupted`` (the signal's name) marks a report of the runs done before a stop
    request, of ``planned``: it says so at the top, and the seed statistics and the
    rigid-body section (which run simulations of their own) are left out. A stop request
    while those two sections run (:func:`cosim.interrupt.requested`; their batches check
    for it) leaves them out the same way; :func:`main` then reports the stop."""
    from ...interrupt import StopRequested, requested, signal_name

    out.mkdir(parents=True, exist_ok=True)
    rep = Report(out, quick)
    theo, ident = section_ship(rep, runs)
    sections: list[tuple[str, Callable[[], None]]] = [
        ("2. Precession motor", lambda: section_motor(rep, runs)),
        ("3. Controllability and LQR", lambda: section_lqr(rep, theo, ident, runs)),
        ("4. Free decay", lambda: section_free_decay(rep, runs)),
        ("5. Root locus", lambda: section_root_locus(rep, theo, ident, runs)),
        ("6. System identification", lambda: section_sysid(rep, runs)),
        ("7. Wave disturbance", lambda: section_wave(rep, runs)),
        ("8. Performance", lambda: section_performance(rep, runs)),
        ("9. Seed statistics", lambda: section_seeds(rep, PERF_ROWS)),
        ("10. Rigid-body gimbal", lambda: section_rigid_body(rep)),
    ]
    simulating = {"9. Seed statistics", "10. Rigid-body gimbal"}  # simulations of their own
    for title, make in sections:
        if title in simulating and interrupted is None and (signum := requested()) is not None:
            interrupted = signal_name(signum)
        if title in simulating and interrupted is not None:
            continue
        try:
            with warnings.catch_warnings():  # a figure whose runs failed has no curve to name
                warnings.filterwarnings("ignore", message="No artists with labels found")
                make()
        except StopRequested as stop:  # during the section's own simulations
            interrupted = signal_name(stop.signum)
        except Exception as exc:  # one broken section must not lose the others
            rep.add(f"## {title}\n\n**This section failed:** {failure_text(exc)}")
            rep.row(title, "section failed", "–", failure_text(exc)[:80])
    failed = [r for r in runs.values() if r.error]
    cosim_wall = sum(r.wall_time for r in runs.values())
    head = [
        "# Gyrostabilizer thesis reproduction report" + (" (--quick)" if quick else ""),
        "",
        f"Generated by `python -m cosim report{' --quick' if quick else ''}` from `{ssp}`: "
        f"{len(runs)} co-simulations through the six FMUs ({len(failed)} failed), "
        f"{cosim_wall:.0f} s of co-simulation on {jobs} process(es), {wall:.0f} s wall in total.",
        "",
        "## Summary: our figure vs the thesis's",
        "",
        md_table(["item", "ours", "thesis", "note"], rep.summary),
        "",
    ]
    if interrupted is not None:
        head[1:1] = ["", f"**Interrupted by {interrupted}:** this report holds the {len(runs)} "
                     f"of {planned if planned is not None else '?'} co-simulations done before "
                     f"the stop request; sections that need the others say so, and the seed "
                     f"statistics and the rigid-body gimbal (sections 9 and 10) were not "
                     f"computed. `--reuse` continues it."]
    if failed:
        head += ["**Failed runs:** " + "; ".join(f"{r.case.name}: {r.error}" for r in failed),
                 ""]
    from ...results_file import atomic_write_text

    return atomic_write_text(out / "report.md", "\n".join(head) + "\n"
                             + "\n".join(rep.sections))


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m cosim report`` (one-line usage errors, exit 2)."""
    from ...command_options import OneLineParser, count

    parser = OneLineParser(
        prog="python -m cosim report",
        description="Run the thesis's studies through the FMUs and write DIR/report.md.")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default results/report, results/report-quick "
                             "with --quick; locked while the report runs, an earlier "
                             "report's files moved to DIR/previous-<time>/)")
    parser.add_argument("--quick", action="store_true",
                        help="short runs, fewer cases (about a minute; not thesis-comparable)")
    parser.add_argument("--jobs", type=count(1, MAX_JOBS), default=min(2, os.cpu_count() or 1),
                        metavar="N", help="parallel co-simulation processes (default "
                        "min(2, cores))")
    parser.add_argument("--ssp", type=Path, default=None,
                        help="system to run (default build/GyroStabilizer.ssp, built if stale)")
    parser.add_argument("--reuse", action="store_true",
                        help="reuse runs stored in DIR/runs/*.npz by an earlier report with "
                             "the same case definitions (only the rest is simulated)")
    return parser


#: Most parallel co-simulation processes.
MAX_JOBS = 256
#: What ``report`` writes into its output directory (``runs`` kept with ``--reuse``).
REPORT_OUTPUTS = ("report.md", "*.png", "runs")


def main(argv: Sequence[str] | None = None, *, default_ssp: DefaultSystem | None = None
         ) -> int:
    """Entry point of ``python -m cosim report``; returns the exit status.

    ``default_ssp`` finds the project's system when ``--ssp`` is not given (the command line
    passes it; :func:`cosim.studies.system_to_run`). A stop request (SIGINT, SIGTERM,
    SIGHUP) keeps the co-simulations done (``DIR/runs/``) and writes the report of them;
    exit status 130 / 143 / 129.
    """
    from ...command_options import interrupted
    from ...interrupt import catch_signals, requested, signal_name
    from ...out_dir import owned_out_dir
    from ...ssp.reader import load_system, unpack_fmus

    args = build_parser().parse_args(argv)
    started = _time.perf_counter()
    ssp = system_to_run(args.ssp, default_ssp)
    if not ssp.exists():
        raise UsageError(f"--ssp {ssp}: no such file")
    out = args.out if args.out is not None else Path(
        "results/report-quick" if args.quick else "results/report")
    outputs = [o for o in REPORT_OUTPUTS if not (args.reuse and o == "runs")]
    with catch_signals(), owned_out_dir(out, outputs, command="report"):
        unpack_fmus(load_system(ssp))  # once here: the pool's processes reuse the copies
        cases = build_cases(args.quick)
        print(f"report: {len(cases)} co-simulations on {args.jobs} process(es) ...",
              file=sys.stderr, flush=True)
        store = out / "runs"
        reused = {}
        if args.reuse:
            reused = {c.name: r for c in cases if (r := load_run(c, store)) is not None}
            print(f"report: reusing {len(reused)} stored run(s) from {store}",
                  file=sys.stderr)
        runs = dict(reused)

        def keep(run: Run) -> None:  # stored as it ends: an interrupted report loses none
            if run.error is None:
                save_run(run, store)

        runs.update(run_cases(ssp, [c for c in cases if c.name not in reused], args.jobs,
                              done=keep))
        signum = requested()
        path = write_report(out, runs, args.quick, _time.perf_counter() - started, ssp,
                            args.jobs, interrupted=None if signum is None
                            else signal_name(signum), planned=len(cases))
        signum = requested()  # also a stop while sections 9 and 10 ran
        if signum is not None:
            return interrupted(signum, f"{len(runs)} of {len(cases)} co-simulations kept in "
                               f"{store}, the report of them in {path}")
    print(f"wrote {path}")
    return 0
