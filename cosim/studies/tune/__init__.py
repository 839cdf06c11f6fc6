"""Controller tuning across sea states: ``python -m cosim tune [options]``.

Three stages, each timed:

1. **screen** — :func:`gyrostab.design.tuning.tune` searches the controller family (LQR weights or
   PV-PI gains) with :func:`scipy.optimize.differential_evolution` on the frequency-domain
   model (:mod:`gyrostab.design.spectral`); it runs as one dask task, because dask's worker
   processes start with single-threaded BLAS (``distributed.nanny.pre-spawn-environ``),
   which is several times faster for these 3-8 state matrices on a shared machine;
2. **verify** — the candidates (one per screening margin) and the thesis's gains run in the
   time domain on every sea with :func:`gyrostab.reference.simulate_batch` (vectorised; one
   dask task per sea, with the undamped baseline of that sea): saturations, end stops, the
   real metric :func:`gyrostab.design.metrics.fft_area_ratio`. The best candidate that meets every
   limit there is the result; none ⇒ exit 2 naming the binding constraint;
3. **fmu** — the result (and its undamped baseline) through the FMU co-simulation
   (:func:`cosim.simulate` on ``build/GyroStabilizer.ssp``) on the first sea.

Outputs in ``--out``: ``tune.csv`` (one row per controller and sea, both domains),
``tune.md`` (gains table, objective per sea, stage wall times with the load average),
``pareto.png`` (power ratio against precession use of every screened point, the
non-dominated front and the verified points) and ``tune.json``.

Exit status: 0 done, 2 bad input or infeasible limits (one line naming the constraint).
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

__all__ = ["build_parser", "parse_sea", "main", "run_tune", "UsageError"]

_SIGNALS = ("ship.roll", "motor.precession", "motor.precession_rate", "motor.current")
#: Largest significant wave height [m] and period [s] of a design sea (beyond any ocean's).
MAX_HS, MAX_PERIOD = 50.0, 100.0
#: What ``tune`` writes into its output directory.
TUNE_OUTPUTS = ("tune.md", "tune.csv", "tune.json", "pareto.png")
#: The fields of ``--ship-size`` (m, m, m, kg, m).
SHIP_SIZE_FIELDS = ("length", "beam", "draft", "displacement", "gm")
#: Time step of the verification runs [s] (the reference's step on the rig), for the bound
#: on their memory.
_VERIFY_STEP = 1e-3
_FAMILY_SETS = {"lqr": "lqr_1000", "pvpi": "pvpi_1000"}


# =========================================================================== input
def parse_sea(text: str, base_wave: Any, length_scale: float = 1.0) -> Any:
    """A :class:`gyrostab.design.tuning.SeaState` from ``thesis``, ``ssN`` or ``SPECTRUM:HS:T``.

    ``thesis`` is the base set's own sea; ``ssN`` is Table 2.1 code N (with the base set's
    spectrum, Froude-scaled by ``length_scale``); ``ittc:0.5:4`` gives Hs [m] and the period
    [s] (T1 for ittc/issc, Tp otherwise).
    """
    from gyrostab.design import tuning

    text = text.strip().lower()
    if text == "thesis":
        return tuning.sea_state(base_wave, name="thesis sea")
    if text.startswith("ss") and text[2:].isdigit():
        return tuning.sea_state(base_wave, code=int(text[2:]), length_scale=length_scale)
    parts = text.split(":")
    if len(parts) == 3:
        try:
            hs, period = float(parts[1]), float(parts[2])
        except ValueError:
            raise UsageError(f"--sea {text!r}: Hs and T must be numbers") from None
        if not 0 < hs <= MAX_HS:  # a calm sea has nothing to design for; 1e308 overflows
            raise UsageError(f"--sea {text!r}: Hs = {hs:g} m must be > 0 and at most "
                             f"{MAX_HS:g} m")
        if not 0 < period <= MAX_PERIOD:
            raise UsageError(f"--sea {text!r}: T = {period:g} s must be > 0 and at most "
                             f"{MAX_PERIOD:g} s")
        return tuning.sea_state(base_wave, spectrum=parts[0], hs=hs, period=period)
    raise UsageError(f"--sea {text!r}: expected 'thesis', 'ssN' (Table 2.1) or SPECTRUM:HS:T")


def _ship_from_size(params: Any, text: str) -> Any:
    """Replace the ship (and the wave's ship mass / GM, the LQR design plant) by the
    size-based estimate of eqs 2.17-2.21 (:func:`gyrostab.design.sizing.ship_from_size`)."""
    from gyrostab.design import sizing

    from ...command_options import key_values

    try:
        size = key_values("--ship-size", SHIP_SIZE_FIELDS)(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"--ship-size {exc} (m, m, m, kg, m)") from None
    return sizing.apply_ship_size(params, **size)


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m cosim tune``."""
    from ...command_options import OneLineParser, count, real, scheduler_address

    p = OneLineParser(prog="python -m cosim tune", description=(
        "Tune LQR weights or PV-PI gains over a set of sea states (frequency-domain screen, "
        "time-domain verification, FMU run)."))
    p.add_argument("--family", choices=("lqr", "pvpi"), default="lqr")
    p.add_argument("--set", dest="set_name", default=None,
                   help="base thesis case / SSP parameter set (default lqr_1000 or pvpi_1000)")
    p.add_argument("--ship-size", default=None, metavar="length=L,beam=B,draft=T,"
                   "displacement=KG,gm=GM", help="ship from its size (eqs 2.17-2.21)")
    p.add_argument("--param", action="append", default=[], metavar="BLOCK.NAME=VALUE",
                   help="parameter override in SI units, e.g. gyro.spin_inertia=0.02 "
                   "(repeatable)")
    p.add_argument("--sea", action="append", default=None, metavar="SEA",
                   help="thesis | ssN | SPECTRUM:HS:T (repeatable; default: thesis, its Tp "
                   "reading, JONSWAP, T1 3.5 and 4.5 s)")
    p.add_argument("--length-scale", type=real(above=0), default=1.0,
                   help="Froude scale model/full applied to Table 2.1 codes (default 1)")
    p.add_argument("--objective", choices=("mean", "worst"), default="mean")
    p.add_argument("--target", type=real(above=0), default=None,
                   help="also require the objective power ratio <= TARGET")
    p.add_argument("--max-precession-deg", type=real(above=0, below=90), default=None)
    p.add_argument("--max-rate", type=real(above=0), default=None,
                   help="precession rate [rad/s]")
    p.add_argument("--max-current", type=real(above=0), default=None, help="motor current [A]")
    p.add_argument("--peak-factor", type=real(above=0), default=4.0,
                   help="screen peak = factor x sigma (default 4)")
    p.add_argument("--maxiter", type=count(1, 100_000), default=40,
                   help="DE generations (default 40)")
    p.add_argument("--seed", type=count(0, 2**32 - 1), default=1)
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
                 limits: Any) -> list[dict[str, Any]]:
    """One sea: ``runs[0]`` is the undamped baseline; figures of every other run."""
    from gyrostab import reference
    from gyrostab.design import tuning

    # one dask task per sea: the worker's one thread (its cluster holds one per core)
    res = reference.simulate_batch(runs, stop_time, engine="vectorised", signals=_SIGNALS,
                                   threads=1)
    t = res.time
    out = []
    for i in range(1, len(runs)):
        signals = {"precession": res["motor.precession"][i],
                   "precession_rate": res["motor.precession_rate"][i],
                   "current": res["motor.current"][i]}
        out.append(tuning.time_domain_figures(t, res["ship.roll"][i], res["ship.roll"][0],
                                              signals, window, limits))
    return out


def _verify(client: Any, params: Any, seas: Sequence[Any], controllers: Sequence[Any],
            stop: float, window: tuple[float, float], limits: Any, label: str
            ) -> list[list[dict[str, Any]]]:
    """Time-domain figures ``[sea][controller]``: one dask task per sea (with its baseline)."""
    futures = []
    for sea in seas:
        base = params.replace(wave=sea.wave)
        runs = [base.replace("controller", mode="off")]
        runs += [base.replace(controller=c) for c in controllers]
        futures.append(client.submit(_verify_task, runs, stop, window, limits, pure=False))
    bar = _Bar(label, len(futures))
    verified = []
    for i, f in enumerate(futures):
        verified.append(f.result())
        bar.update(i + 1)
    bar.close()
    return verified


def _fmu_task(ssp: str, set_name: str, overrides: dict[str, Any], stop_time: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    from cosim.run import simulate

    res = simulate(ssp, parameter_set=set_name, params=overrides, stop_time=stop_time,
                   record=("ship.roll", "motor.precession", "motor.current"))
    return (res.time, res["ship.roll"], res["motor.precession"], float(res.wall_time))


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


def run_tune(args: argparse.Namespace, stream: Any = None,
             default_ssp: DefaultSystem | None = None) -> dict[str, Any]:
    """Run the three stages and write the outputs; returns the report dict.

    Raises
    ------
    UsageError, gyrostab.errors.ParameterError
        Bad input; :class:`gyrostab.design.tuning.InfeasibleError` when no candidate meets the
        limits (in the screen or in the time domain).
    """
    from distributed import Queue

    from gyrostab import parameters
    from gyrostab.design import tuning

    from ..dask_client import dask_client

    stream = stream if stream is not None else sys.stderr
    set_name = args.set_name or _FAMILY_SETS[args.family]
    case = parameters.thesis_case(set_name)
    params = case.params
    if args.ship_size:
        params = _ship_from_size(params, args.ship_size)
    if args.param:
        params = params.with_overrides(_param_overrides(args.param))
    sea_texts = args.sea or ["thesis", "pm:0.5:4", "jonswap:0.5:4", "ittc:0.5:3.5",
                             "ittc:0.5:4.5"]
    seas = [parse_sea(s, params.wave, args.length_scale) for s in sea_texts]
    limits = tuning.limits_from_params(
        params, precession=None if args.max_precession_deg is None
        else math.radians(args.max_precession_deg),
        precession_rate=args.max_rate, current=args.max_current)
    limits = tuning.Limits(limits.precession, limits.precession_rate, limits.current,
                           args.peak_factor)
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
                       maxiter=args.maxiter, seed=args.seed)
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
        verified = _verify(client, params, seas, [e.controller for e in screened], stop,
                           window, limits, "verify: sea states")
        # round 2: the screen re-ranked with the peak factors the time domain showed
        extra = tuning.recalibrate(result, screened, verified, limits)
        if extra:
            more = _verify(client, params, seas, [e.controller for e in extra], stop,
                           window, limits, "verify (recalibrated): sea states")
            screened += extra
            verified = [a + b for a, b in zip(verified, more, strict=True)]
        controllers = [e.controller for e in screened]
        times["verify"] = _time.perf_counter() - started
        # verified[sea][controller]; controller 0 is the base (thesis's) and competes too
        best = tuning.select_verified(verified, limits, args.objective, first=0)
        # ------------------------------------------------------------ 3. FMU
        fmu = None
        if not args.no_fmu:
            started = _time.perf_counter()
            ssp = system_to_run(args.ssp, default_ssp)
            # every parameter of the run (ship size, --param and the sea included)
            ov = params.replace(wave=seas[0].wave, controller=controllers[best]).to_dict()
            f_d = client.submit(_fmu_task, str(Path(ssp).resolve()), set_name, ov, stop,
                                pure=False)
            f_u = client.submit(_fmu_task, str(Path(ssp).resolve()), set_name,
                                {**ov, "controller.mode": "off"}, stop, pure=False)
            bar = _Bar("fmu: co-simulations", 2)
            (t, roll, prec, wall), (_, roll_u, _, wall_u) = f_d.result(), f_u.result()
            bar.close()
            from gyrostab.design import metrics

            fmu = {"sea": seas[0].name, "ratio": metrics.fft_area_ratio(
                t, roll, roll_u, window, f_max=tuning.BAND_HZ),
                "roll_rms_deg": math.degrees(metrics.rms(t, roll, window)),
                "precession_max_deg": math.degrees(metrics.peak(t, prec, window)),
                "wall_time": wall, "baseline_wall_time": wall_u}
            times["fmu"] = _time.perf_counter() - started
    load["end"] = os.getloadavg()
    from cosim.studies.tune import report as tune_report

    return tune_report.write(args.out, args=args, set_name=set_name, params=params,
                             seas=seas, limits=limits, result=result, screened=screened,
                             controllers=controllers, verified=verified, best=best,
                             fmu=fmu, times=times, load=load, window=window, stop=stop,
                             base_label="thesis" if case.thesis else "base")


# =========================================================================== CLI
def main(argv: Sequence[str] | None = None, *, default_ssp: DefaultSystem | None = None
         ) -> int:
    """Entry point of ``python -m cosim tune``: 0 ok, 2 bad input or infeasible limits.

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
    print(report["markdown_table"])
    print(report["outcome"])
    print(f"wrote {args.out}/tune.md, tune.csv, tune.json, pareto.png")
    return 0


