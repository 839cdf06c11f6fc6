"""Robust controller tuning across seas and seeds: ``python -m cosim tune [options]``.

Stages, each timed:

1. **screen** — :func:`gyrostab.design.tuning.tune` searches the controller family (LQR weights
   or PV-PI gains) with :func:`scipy.optimize.differential_evolution` on the frequency-domain
   model (:mod:`gyrostab.design.spectral`) of the training seas, under the peak constraints
   (``peak_factor`` σ of precession, rate and current within their limits), the noise gains
   (sensor noise to the rate command and to the current, at most ``--noise-gain`` × the base
   gains') and the stability margins of the loop broken at the rate command (gain and phase
   margin on the nominal ship and on the ship with ±``--ship-spread`` % of its inertia,
   damping and stiffness). It runs as one dask task (dask's workers start with
   single-threaded BLAS, several times faster for these small matrices on a shared machine);
2. **verify** — the candidates (one per screening margin) and the base (thesis's) gains run in
   the time domain with :func:`gyrostab.reference.simulate_batch` (vectorised; one dask task
   per sea and seed with its undamped baseline), and every limit is checked over the WHOLE
   run, starter ramp included; a second round re-ranks the screen where the time domain
   showed larger peaks than the screen's factor. The best controller that meets the noise and
   margin bounds and every limit on every training sea and seed is the result (a base that
   breaks one cannot be); none ⇒ exit 2 naming the binding constraint;
3. **held-out** — the result and the base gains on seeds (and ``--held-out-sea`` seas) the
   search never saw, reported separately; a limit broken there ⇒ exit 3 (the outputs are
   written and say which sea, seed and limit);
4. **fmu** — the result (and its undamped baseline) through the FMU co-simulation
   (:func:`cosim.simulate` on ``build/GyroStabilizer.ssp``) on the first training sea and seed.

Seeds: seed ``s`` sets ``wave.seed`` and ``sensor.seed`` to ``s``
(:mod:`cosim.studies.seeds`); the training seeds are the first ``--seeds`` of the seed set
(2024, 1, 2, ...), the held-out seeds the next ``--held-out-seeds``.

Outputs in ``--out``: ``tune.csv`` (one row per controller, sea and seed, both domains),
``tune.md`` (gains, margins, noise gains, the train and held-out tables, stage wall times
with the load average), ``pareto.png`` and ``tune.json``.

Exit status: 0 done, 2 bad input or infeasible limits (one line naming the constraint), 3 the
result fails the held-out check (one line naming it).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time as _time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import UsageError
from .. import DefaultSystem, system_to_run
from ..inputs import SEA_HELP, parse_sea, parse_ship_size

__all__ = ["build_parser", "parse_sea", "main", "run_tune", "UsageError", "HeldOutError",
           "DEFAULT_SEAS", "EXIT_HELD_OUT"]

_SIGNALS = ("ship.roll", "motor.precession", "motor.precession_rate", "motor.current",
            "controller.rate_cmd")
#: What ``tune`` writes into its output directory.
TUNE_OUTPUTS = ("tune.md", "tune.csv", "tune.json", "pareto.png")
#: Time step of the verification runs [s] (the reference's step on the rig), for the bound
#: on their memory.
_VERIFY_STEP = 1e-3
_FAMILY_SETS = {"lqr": "lqr_1000", "pvpi": "pvpi_1000"}
#: The default training seas: the thesis's sea, the same at T_M 1.25 (its Tables 6.3 / 6.6)
#: and its "T = 4 s" read as the peak period (the set tp_reading).
DEFAULT_SEAS = ("thesis", "thesis*1.25", "tp")
#: Exit status of a result that breaks a limit on a held-out sea or seed.
EXIT_HELD_OUT = 3


class HeldOutError(Exception):
    """The tuned result breaks a limit on a held-out sea or seed (exit status 3); ``report``
    is the report that was written."""

    def __init__(self, message: str, report: dict[str, Any]) -> None:
        super().__init__(message)
        self.report = report


def _ship_from_size(params: Any, text: str) -> Any:
    """Replace the ship (and the wave's ship mass / GM, the LQR design plant) by the
    size-based estimate of eqs 2.17-2.21 (:func:`gyrostab.design.sizing.apply_ship_size`)."""
    from gyrostab.design import sizing

    return sizing.apply_ship_size(params, **parse_ship_size(text))


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m cosim tune``."""
    from ...command_options import OneLineParser, count, real, scheduler_address

    p = OneLineParser(prog="python -m cosim tune", fromfile_prefix_chars="@", description=(
        "Tune LQR weights or PV-PI gains over a set of seas and seeds: frequency-domain "
        "screen with noise-gain and stability-margin bounds, time-domain verification over "
        "the whole run on every sea and seed, a held-out check, an FMU run. @FILE reads "
        "arguments from FILE, one per line (e.g. the tune.args that 'size --out' writes)."))
    p.add_argument("--family", choices=("lqr", "pvpi"), default="lqr")
    p.add_argument("--set", dest="set_name", default=None,
                   help="base thesis case / SSP parameter set (default lqr_1000 or pvpi_1000)")
    p.add_argument("--ship-size", default=None, metavar="length=L,beam=B,draft=T,"
                   "displacement=KG,gm=GM", help="ship from its size (eqs 2.17-2.21; m, m, "
                   "m, kg, m)")
    p.add_argument("--param", action="append", default=[], metavar="BLOCK.NAME=VALUE",
                   help="parameter override in SI units, e.g. gyro.spin_inertia=0.02 "
                   "(repeatable)")
    p.add_argument("--sea", action="append", default=None, metavar="SEA",
                   help=f"training sea, repeatable: {SEA_HELP}. Default: "
                   + ", ".join(DEFAULT_SEAS))
    p.add_argument("--held-out-sea", action="append", default=[], metavar="SEA",
                   help="a sea the search does not see, checked with every training and "
                   "held-out seed (repeatable; default none)")
    p.add_argument("--seeds", type=count(1, 1000), default=3,
                   help="training seeds per sea (default 3: 2024, 1, 2)")
    p.add_argument("--held-out-seeds", type=count(0, 1000), default=3,
                   help="held-out seeds per sea, the next ones of the seed set (default 3; "
                   "0: no held-out check)")
    p.add_argument("--length-scale", type=real(above=0), default=1.0,
                   help="Froude scale model/full applied to Table 2.1 codes (default 1)")
    p.add_argument("--objective", choices=("mean", "worst"), default="mean")
    p.add_argument("--target", type=real(above=0), default=None,
                   help="also require the objective FFT-area ratio <= TARGET")
    p.add_argument("--max-precession-deg", type=real(above=0, below=90), default=None,
                   help="precession limit [deg] (default the controller's braking angle)")
    p.add_argument("--max-rate", type=real(above=0), default=None,
                   help="precession-rate limit [rad/s] (default the controller's rate limit)")
    p.add_argument("--max-current", type=real(above=0), default=None,
                   help="current limit [A] (default 99 %% of the motor's current limit)")
    p.add_argument("--peak-factor", type=real(above=0), default=None,
                   help="screen peak = factor x sigma (default "
                   f"{_defaults()['peak_factor']:g})")
    p.add_argument("--noise-gain", type=_noise_gain, default=None,
                   help="largest sigma of the noise-driven rate command and current as a "
                   f"multiple of the base gains' (default {_defaults()['noise_gain']:g}; inf: "
                   "no bound)")
    p.add_argument("--gain-margin-db", type=real(0), default=None,
                   help=f"smallest gain margin [dB] (default {_defaults()['gain_margin_db']:g})")
    p.add_argument("--phase-margin-deg", type=real(0, below=180), default=None,
                   help="smallest phase margin [deg] (default "
                   f"{_defaults()['phase_margin_deg']:g})")
    p.add_argument("--ship-spread", type=real(0, below=100), default=None, metavar="PERCENT",
                   help="margins also on the ship with its inertia, damping and stiffness "
                   f"+-PERCENT %% (default {100 * _defaults()['ship_spread']:g})")
    p.add_argument("--maxiter", type=count(1, 100_000), default=40,
                   help="DE generations (default 40)")
    p.add_argument("--popsize", type=count(1, 1000), default=12,
                   help="DE population per dimension (default 12)")
    p.add_argument("--seed", type=count(0, 2**32 - 1), default=1,
                   help="seed of the search (default 1)")
    p.add_argument("--stop-time", type=real(above=0), default=None,
                   help="verification runs [s]")
    p.add_argument("--workers", type=count(1, 256), default=min(2, os.cpu_count() or 1))
    p.add_argument("--scheduler", type=scheduler_address, default=None, metavar="ADDRESS")
    p.add_argument("--no-fmu", action="store_true", help="skip the FMU stage")
    p.add_argument("--ssp", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default results/tune-<digest> of the options; "
                   "locked while the tuning lasts, an earlier tuning's files moved to "
                   "DIR/previous-<time>/)")
    return p


def _defaults() -> dict[str, float]:
    """The :class:`gyrostab.design.tuning.Limits` defaults (one source for the help)."""
    import dataclasses

    from gyrostab.design import tuning

    return {f.name: f.default for f in dataclasses.fields(tuning.Limits)
            if f.default is not dataclasses.MISSING}


def _noise_gain(text: str) -> float:
    """An argparse type: ``--noise-gain``, a number > 0 or ``inf`` (no bound)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:  # nan and <= 0 refused, inf allowed
        raise argparse.ArgumentTypeError(f"{text!r} must be a number > 0 (inf: no bound)")
    return value


# =========================================================================== stages
def _screen_task(params: Any, seas: list[Any], limits: Any, options: dict[str, Any],
                 queue_name: str | None) -> Any:
    from gyrostab.design import tuning

    queue = None
    if queue_name is not None:
        from distributed import Queue

        queue = Queue(queue_name)

    def progress(gen: int, total: int) -> None:
        if queue is not None:
            queue.put(gen)

    try:
        return tuning.tune(params, seas, limits, progress=progress, **options)
    except tuning.InfeasibleError as exc:  # an answer, not a worker failure: no worker log
        return exc


def _verify_task(runs: list[Any], stop_time: float, window: tuple[float, float],
                 limits: Any, drive_current_limit: float) -> list[dict[str, Any]]:
    """One sea and seed: ``runs[0]`` is the undamped baseline; figures of every other run
    (limits over the whole run)."""
    from gyrostab import reference
    from gyrostab.design import tuning

    # one dask task per sea: the worker's one thread (its cluster holds one per core)
    res = reference.simulate_batch(runs, stop_time, engine="vectorised", signals=_SIGNALS,
                                   processes=1)
    t = res.time
    out = []
    for i in range(1, len(runs)):
        signals = {"precession": res["motor.precession"][i],
                   "precession_rate": res["motor.precession_rate"][i],
                   "current": res["motor.current"][i],
                   "rate_cmd": res["controller.rate_cmd"][i]}
        out.append(tuning.time_domain_figures(t, res["ship.roll"][i], res["ship.roll"][0],
                                              signals, window, limits,
                                              drive_current_limit=drive_current_limit))
    return out


def _verify(client: Any, params: Any, runs: Sequence[Any], controllers: Sequence[Any],
            stop: float, window: tuple[float, float], limits: Any, label: str
            ) -> list[list[dict[str, Any]]]:
    """Time-domain figures ``[run][controller]``: one dask task per sea and seed (with its
    baseline)."""
    futures = []
    drive = float(params.motor.current_limit)
    for sea in runs:
        base = sea.apply(params)
        batch = [base.replace("controller", mode="off")]
        batch += [base.replace(controller=c) for c in controllers]
        futures.append(client.submit(_verify_task, batch, stop, window, limits, drive,
                                     pure=False))
    bar = _Bar(label, len(futures))
    verified = []
    for i, f in enumerate(futures):
        verified.append(f.result())
        bar.update(i + 1)
    bar.close()
    return verified


def _param_overrides(texts: Sequence[str]) -> dict[str, Any]:
    """``--param block.name=value`` (SI) as overrides; numbers parsed, other text kept."""
    out: dict[str, Any] = {}
    for text in texts:
        key, sep, raw = text.partition("=")
        if not sep or "." not in key:
            raise UsageError(f"--param {text!r}: expected block.name=value")
        try:
            value: Any = float(raw) if any(c in raw for c in ".eE") else int(raw)
        except ValueError:
            value = {"true": True, "false": False}.get(raw.lower(), raw)
        out[key.strip()] = value
    return out


class _Bar:
    """Stage progress on :class:`cosim.progress.ProgressBar` (count of ``total`` items)."""

    def __init__(self, label: str, total: int) -> None:
        from cosim.progress import ProgressBar

        self.total = max(1, total)
        self.bar = ProgressBar(stop_time=float(self.total), label=label, min_duration=0.0)
        self.bar.line = self._line  # type: ignore[method-assign]
        self.bar.final_line = self._final  # type: ignore[method-assign]

    def _final(self) -> str:
        from cosim.progress import format_duration

        return f"{self.bar.label}: {self.total} done in {format_duration(self.bar.elapsed)}"

    def _line(self) -> str:
        from cosim.progress import format_duration

        b = self.bar
        filled = int(round(b.fraction * b.width))
        return (f"{b.label} [{'#' * filled}{'-' * (b.width - filled)}] {b.time:.0f}/"
                f"{self.total}  elapsed {format_duration(b.elapsed)}  ETA "
                f"{format_duration(b.eta())}")

    def update(self, done: float) -> None:
        self.bar.update(min(float(done), float(self.total)))

    def close(self) -> None:
        self.bar.close(float(self.total))


def _seas_and_seeds(args: argparse.Namespace, params: Any, base_name: str = "thesis sea"
                    ) -> tuple[list[Any], list[Any], list[Any]]:
    """(training seas, training runs = seas x seeds, held-out runs)."""
    from ..seeds import seed_list

    first = int(params.wave.seed)
    seeds = seed_list(args.seeds + args.held_out_seeds, first=first)
    train_seeds, held_seeds = seeds[:args.seeds], seeds[args.seeds:]
    texts = args.sea or list(DEFAULT_SEAS)
    seas = [parse_sea(s, params.wave, args.length_scale, base_name=base_name) for s in texts]
    extra = [parse_sea(s, params.wave, args.length_scale, option="--held-out-sea",
                       base_name=base_name) for s in args.held_out_sea]
    train = [sea.with_seed(s) for sea in seas for s in train_seeds]
    held = [sea.with_seed(s) for sea in seas for s in held_seeds]
    held += [sea.with_seed(s) for sea in extra for s in train_seeds + held_seeds]
    return seas, train, held


def _limits(args: argparse.Namespace, params: Any) -> Any:
    from gyrostab.design import tuning

    return tuning.limits_from_params(
        params, precession=None if args.max_precession_deg is None
        else math.radians(args.max_precession_deg),
        precession_rate=args.max_rate, current=args.max_current,
        peak_factor=args.peak_factor, noise_gain=args.noise_gain,
        gain_margin_db=args.gain_margin_db, phase_margin_deg=args.phase_margin_deg,
        ship_spread=None if args.ship_spread is None else args.ship_spread / 100.0)


def run_tune(args: argparse.Namespace, stream: Any = None,
             default_ssp: DefaultSystem | None = None) -> dict[str, Any]:
    """Run the stages and write the outputs; returns the report dict.

    Raises
    ------
    UsageError, gyrostab.errors.ParameterError
        Bad input; :class:`gyrostab.design.tuning.InfeasibleError` when no candidate meets the
        limits (in the screen or in the time domain on the training seas and seeds).
    HeldOutError
        After the outputs are written, when the result breaks a limit on a held-out run.
    """
    from distributed import Queue

    from gyrostab import parameters
    from gyrostab.design import tuning

    from ..dask_client import dask_client

    set_name = args.set_name or _FAMILY_SETS[args.family]
    case = parameters.thesis_case(set_name)
    params = case.params
    if args.ship_size:
        params = _ship_from_size(params, args.ship_size)
    if args.param:
        params = params.with_overrides(_param_overrides(args.param))
    seas, train, held = _seas_and_seeds(
        args, params, "thesis sea" if case.thesis else f"{set_name} sea")
    limits = _limits(args, params)
    from ...command_options import check_steps

    stop = float(case.stop_time if args.stop_time is None else args.stop_time)
    window = case.window if args.stop_time is None else (0.4 * stop, stop)
    # a verification task holds its sea's runs (baseline, base gains, candidates: ~16) of
    # every recorded signal, one task per worker at a time
    check_steps(f"--stop-time {stop:g}", stop, _VERIFY_STEP, values_per_step=len(_SIGNALS) + 1,
                copies=16 * args.workers)
    times: dict[str, float] = {}
    load = {"start": os.getloadavg()}
    with dask_client(args.workers, args.scheduler) as client:  # no dashboard
        # ------------------------------------------------------------ 1. screen
        started = _time.perf_counter()
        queue_name = f"tune-progress-{os.getpid()}"
        queue = Queue(queue_name)
        options = dict(family_name=args.family, objective=args.objective, target=args.target,
                       maxiter=args.maxiter, popsize=args.popsize, seed=args.seed)
        bar = _Bar("screen: DE generations", args.maxiter)
        fut = client.submit(_screen_task, params, seas, limits, options, queue_name,
                            pure=False)
        while not fut.done():
            _time.sleep(0.25)
            done = queue.get(batch=True)  # whatever is there, without waiting
            if done:
                bar.update(max(done))
        bar.close()
        result = fut.result()
        if isinstance(result, Exception):
            raise result
        times["screen"] = _time.perf_counter() - started
        # ------------------------------------------------------------ 2. verify
        started = _time.perf_counter()
        screened = [result.thesis, *result.candidates]
        sea_of_run = [next(i for i, s in enumerate(seas) if r.name.startswith(s.name + ","))
                      for r in train]
        verified = _verify(client, params, train, [e.controller for e in screened], stop,
                           window, limits, "verify: seas x seeds")
        # round 2: the screen re-ranked where the time domain showed larger peak factors
        extra = tuning.recalibrate(result, screened, verified, limits, sea_of_run=sea_of_run,
                                   only_stricter=True)
        if extra:
            more = _verify(client, params, train, [e.controller for e in extra], stop,
                           window, limits, "verify (recalibrated): seas x seeds")
            screened += extra
            verified = [a + b for a, b in zip(verified, more, strict=True)]
        controllers = [e.controller for e in screened]
        times["verify"] = _time.perf_counter() - started
        # verified[run][controller]; controller 0 is the base (thesis's) and competes too,
        # if it meets the noise and margin bounds
        best = tuning.select_verified(verified, limits, args.objective, first=0,
                                      eligible=[e.robust for e in screened])
        # ------------------------------------------------------------ 3. held-out
        held_verified: list[list[dict[str, Any]]] = []
        if held:
            started = _time.perf_counter()
            pair = [controllers[0], controllers[best]]
            held_verified = _verify(client, params, held, pair, stop, window, limits,
                                    "held-out: seas x seeds")
            times["held_out"] = _time.perf_counter() - started
        # ------------------------------------------------------------ 4. FMU
        fmu = None
        if not args.no_fmu:
            started = _time.perf_counter()
            ssp = system_to_run(args.ssp, default_ssp)
            fmu = _fmu_stage(client, ssp, set_name, train[0].apply(params),
                             controllers[best], stop, window)
            fmu["sea"] = train[0].name
            times["fmu"] = _time.perf_counter() - started
    load["end"] = os.getloadavg()
    from cosim.studies.tune import report as tune_report

    report = tune_report.write(args.out, args=args, set_name=set_name, params=params,
                               seas=train, held_out=held, limits=limits, result=result,
                               screened=screened, controllers=controllers,
                               verified=verified, held_verified=held_verified, best=best,
                               fmu=fmu, times=times, load=load, window=window, stop=stop,
                               base_label="thesis" if case.thesis else "base")
    failures = report["held_out_failures"]
    if failures:
        raise HeldOutError(f"held-out check failed: the tuned gains break {failures[0]}"
                           + (f" (and {len(failures) - 1} more)" if len(failures) > 1 else "")
                           + f"; see {args.out / 'tune.md'}", report)
    return report


def _fmu_stage(client: Any, ssp: Any, set_name: str, params: Any, controller: Any,
               stop: float, window: tuple[float, float]) -> dict[str, Any]:
    """The result and its undamped baseline through the FMUs of ``ssp``; figures over the
    window and the limits' maxima over the whole run."""
    from gyrostab.design import metrics, tuning
    # every parameter of the run (ship size, --param, the sea and its seeds included)
    ov = params.replace(controller=controller).to_dict()
    f_d = client.submit(_fmu_task, str(Path(ssp).resolve()), set_name, ov, stop, pure=False)
    f_u = client.submit(_fmu_task, str(Path(ssp).resolve()), set_name,
                        {**ov, "controller.mode": "off"}, stop, pure=False)
    bar = _Bar("fmu: co-simulations", 2)
    (t, roll, prec, current, wall), (_, roll_u, _, _, wall_u) = f_d.result(), f_u.result()
    bar.close()
    return {"ratio": metrics.fft_area_ratio(t, roll, roll_u, window, f_max=tuning.BAND_HZ),
            "roll_rms_deg": math.degrees(metrics.rms(t, roll, window)),
            "precession_max_deg": math.degrees(float(np.max(np.abs(prec)))),
            "current_max": float(np.max(np.abs(current))),
            "wall_time": wall, "baseline_wall_time": wall_u}


def _fmu_task(ssp: str, set_name: str, overrides: dict[str, Any], stop_time: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    from cosim.run import simulate

    res = simulate(ssp, parameter_set=set_name, params=overrides, stop_time=stop_time,
                   record=("ship.roll", "motor.precession", "motor.current"))
    return (res.time, res["ship.roll"], res["motor.precession"], res["motor.current"],
            float(res.wall_time))


# =========================================================================== CLI
def main(argv: Sequence[str] | None = None, *, default_ssp: DefaultSystem | None = None
         ) -> int:
    """Entry point of ``python -m cosim tune``: 0 ok, 2 bad input or infeasible limits, 3 the
    result fails the held-out check.

    ``default_ssp`` finds the project's system for the FMU stage when ``--ssp`` is not given
    (the command line passes it; :func:`cosim.studies.system_to_run`).
    """
    from gyrostab.errors import ParameterError

    from ...out_dir import default_out_dir, owned_out_dir

    args = build_parser().parse_args(argv)
    if args.out is None:  # every option that changes the tuning names the directory
        args.out = default_out_dir(f"tune-{args.family}", {
            k: (str(v) if isinstance(v, Path) else v) for k, v in sorted(vars(args).items())
            if k not in ("out", "workers", "scheduler")})
    try:
        with owned_out_dir(args.out, TUNE_OUTPUTS, command="tune"):
            report = run_tune(args, default_ssp=default_ssp)
    except (UsageError, ParameterError) as exc:
        print(f"usage error: {exc}", file=sys.stderr)
        return 2
    except HeldOutError as exc:
        _print_report(exc.report, args.out)
        print(f"held-out error: {exc}", file=sys.stderr)
        return EXIT_HELD_OUT
    _print_report(report, args.out)
    return 0


def _print_report(report: dict[str, Any], out: Path) -> None:
    print(report["markdown_table"])
    print(report["outcome"])
    print(f"wrote {out}/tune.md, tune.csv, tune.json, pareto.png")
