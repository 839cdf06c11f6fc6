"""Controller tuning across sea states: objective, constraints, search, verification metrics.

One topic (tuning the controller's gains over a set of sea states), hence the length.

Objective (thesis §1.2 / §6.3): the power ratio = area under the FFT amplitude spectrum of the
damped roll over that of the undamped roll (:func:`gyrostab.design.metrics.fft_area_ratio`, band
``0..FFT_AREA_BAND_HZ``), averaged (``"mean"``) or worst (``"worst"``) over the sea states.
Roll RMS is reported beside it. Constraints, each ``peak_factor · σ ≤ limit`` in the
frequency domain and ``max |y| ≤ limit`` over the operation window in the time domain:

* ``precession``: precession angle [rad] (default the controller's braking angle; the end
  stops lie beyond it);
* ``precession_rate``: precession rate [rad/s] (default the controller's ``rate_limit``);
* ``current``: motor current [A] (default the motor's ``current_limit``).

Screening uses :mod:`gyrostab.design.spectral` (a few hundred µs per candidate and all seas); the
search is :func:`scipy.optimize.differential_evolution` with the constraints as a
``NonlinearConstraint``. :func:`time_domain_figures` evaluates the same objective and
constraints on simulated records (saturations, end stops, the real metric); the caller runs
the simulations (``cosim.studies.tune`` does it with :func:`gyrostab.reference.simulate_batch` on
dask). A candidate that violates a limit is never returned as the best: :func:`tune` raises
:class:`InfeasibleError` naming the binding constraint instead.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import scipy.optimize

from .. import controller as controller_block
from ..errors import ParameterError
from . import metrics, spectral

__all__ = [
    "SEA_STATES",
    "MEAN_PERIOD_SPECTRA",
    "SeaState",
    "sea_state",
    "Limits",
    "limits_from_params",
    "CONSTRAINTS",
    "Family",
    "FAMILIES",
    "family",
    "Evaluation",
    "Screen",
    "InfeasibleError",
    "TuneResult",
    "tune",
    "pareto_front",
    "time_domain_figures",
    "select_verified",
    "recalibrate",
]

_NAME = "tuning"
#: Upper edge of the verdict band of the power ratio [Hz] (the metrics module's).
BAND_HZ: float = metrics.FFT_AREA_BAND_HZ

#: Thesis Table 2.1 (Liu et al. 2018): sea-state code -> (mean period T1 [s], Hs [m]).
SEA_STATES: dict[int, tuple[float, float]] = {
    1: (2.0, 0.09), 2: (4.8, 0.67), 3: (6.5, 1.40), 4: (8.1, 2.44), 5: (9.7, 3.66),
    6: (11.3, 5.49), 7: (13.6, 9.14), 8: (17.0, 15.24),
}
#: Spectra whose period parameter is the mean period T1 (the others take the peak period Tp).
MEAN_PERIOD_SPECTRA = ("ittc", "issc")
CONSTRAINTS = ("precession", "precession_rate", "current")
_UNITS = {"precession": "rad", "precession_rate": "rad/s", "current": "A"}


@dataclasses.dataclass(frozen=True)
class SeaState:
    """One sea of the tuning set: a name and the wave block's parameters."""

    name: str
    wave: Any


def sea_state(base_wave: Any, *, code: int | None = None, spectrum: str | None = None,
              hs: float | None = None, period: float | None = None,
              length_scale: float = 1.0, name: str | None = None) -> SeaState:
    """A sea from Table 2.1 (``code``) or from ``hs`` / ``period``, on top of ``base_wave``.

    ``period`` is the mean period T1 for the ``ittc``/``issc`` spectra and the peak period
    Tp for the others. ``length_scale`` λ = model/full size applies Froude scaling to a
    full-scale sea state (Hs·λ, T·√λ) for a model such as the rig.

    Raises
    ------
    ParameterError
        Unknown code, or an invalid height / period / spectrum (the wave block's check).
    """
    spectrum = spectrum or base_wave.spectrum
    if code is not None:
        if code not in SEA_STATES:
            raise ParameterError(_NAME, "sea_state", code,
                                 f"Table 2.1 codes are {min(SEA_STATES)}-{max(SEA_STATES)}")
        period, hs = SEA_STATES[code]
    hs = float(base_wave.hs if hs is None else hs) * length_scale
    key = "t1" if spectrum in MEAN_PERIOD_SPECTRA else "tp"
    period = float(getattr(base_wave, key) if period is None else period) * math.sqrt(
        length_scale)
    wave = base_wave.replace(signal="spectrum", spectrum=spectrum, hs=hs, **{key: period})
    if name is None:
        label = f"SS{code}" if code is not None else spectrum
        name = f"{label} Hs {hs:.3g} m {key.upper()} {period:.3g} s"
    return SeaState(name=name, wave=wave)


@dataclasses.dataclass(frozen=True)
class Limits:
    """Limits of the constraints (SI) and the peak factor of the frequency-domain screen.

    ``peak_factor`` k: the screen's peak is k σ. A Gaussian narrow-band record of ~100
    cycles peaks near √(2 ln 100) σ ≈ 3 σ; the default 4 is what the time domain shows (the
    thesis's LQR on the Tp-reading sea peaks at 3.97 σ of precession over 70-180 s: the
    record is not narrow-band, and the starter ramp and the sensor noise add to it).
    """

    precession: float
    precession_rate: float
    current: float
    peak_factor: float = 4.0

    def __post_init__(self) -> None:
        for name in (*CONSTRAINTS, "peak_factor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(_NAME, f"limit.{name}", value, "must be finite and > 0")


def limits_from_params(params: Any, **changes: float | None) -> Limits:
    """The default :class:`Limits` of a system (braking angle, rate limit, current limit);
    ``changes`` (``precession=...`` etc., SI) replace them, ``None`` keeps the default."""
    base = dict(precession=float(params.controller.precession_limit),
                precession_rate=float(params.controller.rate_limit),
                current=float(params.motor.current_limit))
    base.update({k: float(v) for k, v in changes.items() if v is not None})
    return Limits(**base)


# =========================================================================== families
@dataclasses.dataclass(frozen=True)
class Family:
    """A controller family: search coordinates ``x`` (log10 of positive quantities).

    ``to_controller(x, base)`` returns the controller record; ``gains(record)`` the reported
    gains; ``thesis_x(base)`` the thesis's point (if it lies in the family's coordinates).
    """

    name: str
    labels: tuple[str, ...]
    bounds: Callable[[Any], list[tuple[float, float]]]
    to_controller: Callable[[np.ndarray, Any], Any]
    gains: Callable[[Any], dict[str, float]]


def _lqr_controller(x: np.ndarray, base: Any) -> Any:
    w = 10.0 ** np.asarray(x) * base.r_rate
    q = (float(w[0]), float(w[1]), float(w[2]))
    # the one LQR design on the controller's design plant (which follows the ship)
    k = controller_block.lqr_design(q, base.r_rate, controller_block.design_plant(base)).gain
    return base.replace(mode="lqr", lqr_from_design=False, q_roll=q[0], q_roll_rate=q[1],
                        q_precession=q[2], k_roll=float(k[0]), k_roll_rate=float(k[1]),
                        k_precession=float(k[2]))


def _lqr_gains(c: Any) -> dict[str, float]:
    return {"k_roll": c.k_roll, "k_roll_rate": c.k_roll_rate, "k_precession": c.k_precession,
            "q_roll": c.q_roll, "q_roll_rate": c.q_roll_rate, "q_precession": c.q_precession,
            "r_rate": c.r_rate}


_PVPI = ("kp", "kv", "kt", "ki", "ke", "kei")


def _pvpi_controller(x: np.ndarray, base: Any) -> Any:
    return base.replace(mode="pvpi", **{k: float(10.0**v) for k, v in zip(_PVPI, x, strict=True)})


def _pvpi_bounds(base: Any) -> list[tuple[float, float]]:
    out = []
    for k in _PVPI:
        centre = math.log10(abs(getattr(base, k))) if getattr(base, k) else 0.0
        out.append((centre - 1.5, centre + 1.5))
    return out


FAMILIES: dict[str, Family] = {
    # Q/R ratios of the diagonal weights over 1e-3..1e7 (the thesis's exp 5: 5e3, 50, 1.7)
    "lqr": Family("lqr", ("log10 Q11/R", "log10 Q22/R", "log10 Q33/R"),
                  lambda base: [(-3.0, 7.0)] * 3, _lqr_controller, _lqr_gains),
    # each PV-PI gain within 1.5 decades of the base set's (the thesis's Fig 6.1 set)
    "pvpi": Family("pvpi", tuple(f"log10 {k}" for k in _PVPI), _pvpi_bounds,
                   _pvpi_controller, lambda c: {k: getattr(c, k) for k in _PVPI}),
}


def family(name: str) -> Family:
    """The family called ``name`` (``"lqr"`` or ``"pvpi"``)."""
    if name not in FAMILIES:
        raise ParameterError(_NAME, "family", name, f"must be one of {', '.join(FAMILIES)}")
    return FAMILIES[name]


# =========================================================================== screening
@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Frequency-domain figures of one controller over the seas.

    ``ratio`` / ``roll_rms`` / ``usage`` are per sea (usage: peak-factor × σ of each
    constrained signal, wave and sensor noise together, SI). ``violation[c]`` = max over
    seas of usage/limit − 1 (≤ 0 when met).
    """

    controller: Any
    ratio: tuple[float, ...]
    roll_rms: tuple[float, ...]
    usage: tuple[dict[str, float], ...]
    violation: dict[str, float]
    stable: bool

    @property
    def mean(self) -> float:
        """Mean power ratio over the seas."""
        return float(np.mean(self.ratio))

    @property
    def worst(self) -> float:
        """Worst (largest) power ratio over the seas."""
        return float(np.max(self.ratio))

    @property
    def feasible(self) -> bool:
        """Stable and every constraint met."""
        return self.stable and all(v <= 0.0 for v in self.violation.values())

    @property
    def binding(self) -> str:
        """The constraint closest to (or furthest beyond) its limit."""
        return max(self.violation, key=lambda k: self.violation[k])


class Screen:
    """Frequency-domain evaluator of controllers on one plant over a set of seas.

    Parameters
    ----------
    params : SystemParams
        The plant (ship, gyro, motor) and the base controller.
    seas : sequence of SeaState
    limits : Limits
    f_max : float
        Upper edge of the verdict band [Hz] (:data:`gyrostab.design.metrics.FFT_AREA_BAND_HZ`).
    """

    def __init__(self, params: Any, seas: Sequence[SeaState], limits: Limits,
                 f_max: float = BAND_HZ) -> None:
        if not seas:
            raise ParameterError(_NAME, "seas", seas, "at least one sea state is required")
        self.params, self.seas, self.limits = params, tuple(seas), limits
        self.plant = spectral.plant_model(params)
        self.grids = [spectral.spectrum_grid(s.wave, f_max) for s in self.seas]
        off = spectral.closed_loop(self.plant, params.controller.replace(mode="off"))
        self.undamped = [spectral.figures(off, g) for g in self.grids]
        self.n_evaluations = 0
        self.eval_time = 0.0

    def evaluate(self, controller: Any) -> Evaluation:
        """:class:`Evaluation` of one controller record."""
        started = _time.perf_counter()
        loop = spectral.closed_loop(self.plant, controller)
        figs = [spectral.figures(loop, g) for g in self.grids]
        noise = (spectral.noise_rms(loop, self.params.sensor) if loop.stable
                 else dict.fromkeys(CONSTRAINTS, math.inf))
        k = self.limits.peak_factor
        usage = tuple({c: k * math.hypot(f.rms[c], noise[c]) for c in CONSTRAINTS}
                      for f in figs)
        violation = {c: max(u[c] for u in usage) / getattr(self.limits, c) - 1.0
                     for c in CONSTRAINTS}
        ratio = tuple(f.fft_area["roll"] / u.fft_area["roll"]
                      for f, u in zip(figs, self.undamped, strict=True))
        self.n_evaluations += 1
        self.eval_time += _time.perf_counter() - started
        return Evaluation(controller=controller, ratio=ratio,
                          roll_rms=tuple(f.rms["roll"] for f in figs), usage=usage,
                          violation=violation, stable=loop.stable)


class InfeasibleError(ParameterError):
    """No candidate meets every limit; ``constraint`` is the binding one."""

    def __init__(self, constraint: str, value: float, limit: float, detail: str) -> None:
        self.constraint = constraint
        self._args = (constraint, value, limit, detail)
        super().__init__(_NAME, f"limit.{constraint}", limit,
                         f"infeasible: the best compromise needs {value:.4g} "
                         f"{_UNITS.get(constraint, '')} ({detail})")

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (type(self), self._args)  # pickles across dask workers


@dataclasses.dataclass
class TuneResult:
    """Outcome of :func:`tune`: the best feasible evaluation, the thesis's, all evaluated
    points ``(mean ratio, worst ratio, precession use / limit, feasible)`` for the Pareto
    plot (``cloud``), every stable evaluation (``evaluations``, for :func:`recalibrate`),
    and screening statistics."""

    family: str
    objective: str
    best: Evaluation
    best_x: np.ndarray
    thesis: Evaluation
    candidates: list[Evaluation]
    cloud: np.ndarray
    evaluations: list[Evaluation]
    n_evaluations: int
    eval_time: float
    wall_time: float

    @property
    def microseconds_per_evaluation(self) -> float:
        """Mean screening cost of one candidate over all seas [µs]."""
        return 1e6 * self.eval_time / max(1, self.n_evaluations)


def _score(ev: Evaluation, objective: str) -> float:
    return ev.worst if objective == "worst" else ev.mean


def tune(params: Any, seas: Sequence[SeaState], limits: Limits, *, family_name: str = "lqr",
         objective: str = "mean", target: float | None = None, maxiter: int = 60,
         popsize: int = 12, seed: int = 1,
         margins: Sequence[float] = (1.0, 0.9, 0.8, 0.7, 0.55, 0.4),
         progress: Callable[[int, int], None] | None = None,
         f_max: float = BAND_HZ) -> TuneResult:
    """Search a controller family for the best feasible gains (frequency-domain screen).

    Parameters
    ----------
    params : SystemParams
        Plant and base controller (the thesis's gains are ``params.controller``).
    seas : sequence of SeaState
    limits : Limits
    family_name : {"lqr", "pvpi"}
    objective : {"mean", "worst"}
        Power ratio averaged or worst over the seas.
    target : float, optional
        Also require the objective ≤ ``target`` (e.g. the thesis's goal 0.15).
    maxiter, popsize, seed : int
        :func:`scipy.optimize.differential_evolution` settings (seeded: reproducible).
    margins : sequence of float
        For each margin m, the best evaluated point whose usage stays within m × every
        limit becomes a candidate for the time-domain verification (the screen's σ-based
        peaks miss saturation bursts, so the verification needs less aggressive
        alternatives). Duplicates are dropped; best first.
    progress : callable, optional
        ``progress(generation, maxiter)`` after each generation.

    Raises
    ------
    InfeasibleError
        No evaluated point meets every limit (the message names the binding constraint).
    """
    if objective not in ("mean", "worst"):
        raise ParameterError(_NAME, "objective", objective, "must be 'mean' or 'worst'")
    fam = family(family_name)
    started = _time.perf_counter()
    screen = Screen(params, seas, limits, f_max)
    base = params.controller
    seen: list[tuple[np.ndarray, Evaluation]] = []
    cache: dict[bytes, Evaluation] = {}

    def evaluate(x: np.ndarray) -> Evaluation:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            try:
                ev = screen.evaluate(fam.to_controller(np.asarray(x, dtype=float), base))
            except (ParameterError, ValueError, np.linalg.LinAlgError):
                return _INVALID
            cache[key] = ev
            seen.append((np.array(x, dtype=float), ev))
        return cache[key]

    def objective_fn(x: np.ndarray) -> float:
        ev = evaluate(x)
        return _score(ev, objective) if ev.stable else 1e3

    def constraint_fn(x: np.ndarray) -> np.ndarray:
        ev = evaluate(x)
        values = [min(ev.violation[c], 1e3) for c in CONSTRAINTS]
        if target is not None:
            values.append(_score(ev, objective) / target - 1.0)
        return np.array(values)

    n_con = len(CONSTRAINTS) + (target is not None)
    constraint = scipy.optimize.NonlinearConstraint(constraint_fn, -np.inf, np.zeros(n_con))
    generation = [0]

    def callback(*_args: Any, **_kwargs: Any) -> bool:
        generation[0] += 1
        if progress is not None:
            progress(generation[0], maxiter)
        return False

    scipy.optimize.differential_evolution(
        objective_fn, fam.bounds(base), constraints=(constraint,), maxiter=maxiter,
        popsize=popsize, seed=seed, polish=False, tol=1e-4, callback=callback,
        updating="immediate")
    feasible = [(x, ev) for x, ev in seen
                if ev.feasible and (target is None or _score(ev, objective) <= target)]
    if not feasible:
        raise _infeasible(seen, limits, objective, target)
    candidates = _by_margin(feasible, objective, margins)
    thesis = screen.evaluate(base)
    cloud = np.array([[ev.mean, ev.worst, max(u["precession"] for u in ev.usage)
                       / limits.precession, float(ev.feasible)]
                      for _, ev in seen if ev.stable])
    return TuneResult(family=fam.name, objective=objective, best=candidates[0][1],
                      best_x=candidates[0][0], thesis=thesis,
                      candidates=[ev for _, ev in candidates], cloud=cloud,
                      evaluations=[ev for _, ev in seen if ev.stable],
                      n_evaluations=screen.n_evaluations, eval_time=screen.eval_time,
                      wall_time=_time.perf_counter() - started)


_INVALID = Evaluation(controller=None, ratio=(math.inf,), roll_rms=(math.inf,),
                      usage=({c: math.inf for c in CONSTRAINTS},),
                      violation={c: math.inf for c in CONSTRAINTS}, stable=False)


def _by_margin(feasible: list[tuple[np.ndarray, Evaluation]], objective: str,
               margins: Sequence[float]) -> list[tuple[np.ndarray, Evaluation]]:
    """Best point within ``m`` × every limit, for each margin ``m`` (distinct, best first)."""
    ranked = sorted(feasible, key=lambda item: _score(item[1], objective))
    out: list[tuple[np.ndarray, Evaluation]] = []
    for m in margins:
        if not 0.0 < m <= 1.0:
            raise ParameterError(_NAME, "margins", m, "must be in (0, 1]")
        for x, ev in ranked:
            if all(v + 1.0 <= m for v in ev.violation.values()):
                if all(x is not y for y, _ in out):
                    out.append((x, ev))
                break
    return out


def _infeasible(seen: list[tuple[np.ndarray, Evaluation]], limits: Limits, objective: str,
                target: float | None) -> InfeasibleError:
    stable = [ev for _, ev in seen if ev.stable]
    if not stable:
        return InfeasibleError("stability", math.inf, 0.0, "no stable candidate in the bounds")

    def excess(ev: Evaluation) -> float:
        worst = max(ev.violation.values())
        if target is not None:
            worst = max(worst, _score(ev, objective) / target - 1.0)
        return worst

    best = min(stable, key=excess)
    name = best.binding
    if target is not None and _score(best, objective) / target - 1.0 >= best.violation[name]:
        return InfeasibleError("target", _score(best, objective), target,
                               f"{objective} power ratio above the target within the limits")
    value = max(u[name] for u in best.usage)
    return InfeasibleError(name, value, getattr(limits, name),
                           f"{limits.peak_factor:g} sigma of {name} over the seas, limit "
                           f"{getattr(limits, name):.4g} {_UNITS[name]}")


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``points`` (n, 2), both columns minimised."""
    pts = np.asarray(points, dtype=float)
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    front, best_y = [], math.inf
    for i in order:
        if pts[i, 1] < best_y:
            front.append(i)
            best_y = pts[i, 1]
    return np.array(front, dtype=int)


# =========================================================================== time domain
def time_domain_figures(t: np.ndarray, roll: np.ndarray, undamped_roll: np.ndarray,
                        signals: Mapping[str, np.ndarray], window: tuple[float, float],
                        limits: Limits, f_max: float = BAND_HZ
                        ) -> dict[str, Any]:
    """Objective and constraints of one simulated run (the verification of a candidate).

    ``signals`` holds ``precession`` [rad], ``precession_rate`` [rad/s] and ``current`` [A]
    on ``t``. Returns ``ratio`` (:func:`gyrostab.design.metrics.fft_area_ratio` in the window and
    band), ``roll_rms`` [rad], the window maxima ``max_<constraint>``, ``violation`` per
    constraint (max/limit − 1) and ``feasible``.
    """
    ratio = metrics.fft_area_ratio(t, roll, undamped_roll, window, f_max=f_max)
    out: dict[str, Any] = {"ratio": float(ratio), "roll_rms": metrics.rms(t, roll, window),
                           "undamped_roll_rms": metrics.rms(t, undamped_roll, window)}
    violation = {}
    for name in CONSTRAINTS:
        peak = metrics.peak(t, signals[name], window)
        out[f"max_{name}"] = peak
        violation[name] = peak / getattr(limits, name) - 1.0
    out["violation"] = violation
    out["feasible"] = all(v < 0.0 for v in violation.values())
    return out


def select_verified(verified: Sequence[Sequence[Mapping[str, Any]]], limits: Limits,
                    objective: str = "mean", first: int = 1) -> int:
    """Index of the best controller that meets every limit on every sea in the time domain.

    ``verified[s][j]`` are the :func:`time_domain_figures` of controller j on sea s; only
    ``j >= first`` compete (index 0 is the thesis's reference by convention).

    Raises
    ------
    InfeasibleError
        No competing controller is feasible on every sea; names the constraint of the one
        closest to feasibility.
    """
    n = len(verified[0])
    agg = np.mean if objective == "mean" else np.max
    feasible = [j for j in range(first, n) if all(v[j]["feasible"] for v in verified)]
    if feasible:
        return min(feasible, key=lambda j: float(agg([v[j]["ratio"] for v in verified])))

    def worst(j: int) -> tuple[float, str]:
        return max((v[j]["violation"][c], c) for v in verified for c in CONSTRAINTS)

    j = min(range(first, n), key=lambda k: worst(k)[0])
    excess, name = worst(j)
    limit = getattr(limits, name)
    raise InfeasibleError(name, limit * (1.0 + excess), limit,
                          "time-domain maximum over the window: every verified candidate "
                          "exceeds a limit")


def recalibrate(result: TuneResult, verified_evals: Sequence[Evaluation],
                verified: Sequence[Sequence[Mapping[str, Any]]], limits: Limits,
                margins: Sequence[float] = (1.0, 0.97, 0.94)) -> list[Evaluation]:
    """Second-round candidates from peak factors measured in the time domain.

    For every sea s and constraint c, the factor ``max_j (time-domain max / screen σ)`` over
    the verified controllers j (``verified_evals[j]`` screened, ``verified[s][j]`` simulated)
    replaces the screen's single ``peak_factor``; the screened points are re-ranked with it,
    and for each margin m the best one within m × every limit (not verified yet) is returned.
    """
    k = limits.peak_factor
    n_seas = len(verified)
    factor = [{c: max(verified[s][j][f"max_{c}"] / max(ev.usage[s][c] / k, 1e-300)
                      for j, ev in enumerate(verified_evals))
               for c in CONSTRAINTS} for s in range(n_seas)]
    done = {id(ev.controller) for ev in verified_evals}

    def use(ev: Evaluation) -> float:
        return max(ev.usage[s][c] / k * factor[s][c] / getattr(limits, c)
                   for s in range(n_seas) for c in CONSTRAINTS)

    ranked = sorted((ev for ev in result.evaluations if id(ev.controller) not in done),
                    key=lambda ev: _score(ev, result.objective))
    out: list[Evaluation] = []
    for m in margins:
        for ev in ranked:
            if use(ev) <= m:
                if all(ev is not o for o in out):
                    out.append(ev)
                break
    return out
