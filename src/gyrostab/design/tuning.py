"""Controller tuning across sea states: objective, constraints, search, verification metrics.

One topic (tuning the controller's gains over a set of sea states), hence the length.

Objective (thesis §1.2 / §6.3): the power ratio = area under the FFT amplitude spectrum of the
damped roll over that of the undamped roll (:func:`gyrostab.design.metrics.fft_area_ratio`, band
``0..FFT_AREA_BAND_HZ``), averaged (``"mean"``) or worst (``"worst"``) over the sea states.
Roll RMS is reported beside it. Peak constraints (:data:`CONSTRAINTS`), each
``peak_factor · σ ≤ limit`` in the frequency domain and ``max |y| ≤ limit`` over the whole
run (starter ramp included) in the time domain:

* ``precession``: precession angle [rad] (default the controller's braking angle; the end
  stops lie beyond it);
* ``precession_rate``: precession rate [rad/s] (default the controller's ``rate_limit``);
* ``current``: motor current [A] (default 99 % of the motor's ``current_limit``: the drive
  clips the current by its voltage window and approaches the clip exponentially, with the
  electrical time constant L/R, so a run whose peak reaches 99 % has been at the limit).

Rig constraints of the linear loop (:data:`ROBUSTNESS`, screen only; the time domain reports
the same quantities but cannot test them):

* ``noise_rate_cmd`` / ``noise_current``: σ of the rate command and of the current driven by
  the sensor's noise alone (:func:`gyrostab.design.spectral.noise_rms`) ≤ ``noise_gain`` × the
  base (thesis) controller's;
* ``gain_margin`` / ``phase_margin``: the smallest gain margin [dB] and phase margin [deg] of
  the loop broken at the rate command (:mod:`gyrostab.design.margins`) over the nominal ship
  and the ship with ``I44 + A44``, ``B44``, ``C44`` at ``1 ± ship_spread`` (one at a time and
  all corners), every one of these closed loops stable.

Screening uses :mod:`gyrostab.design.spectral` (milliseconds per candidate and all seas and
ships); the search is :func:`scipy.optimize.differential_evolution` with the constraints as
a ``NonlinearConstraint``. :func:`time_domain_figures` evaluates the objective and the peak
constraints on simulated records (saturations, end stops, the real metric); the caller runs
the simulations (``cosim.studies.tune`` does it with :func:`gyrostab.reference.simulate_batch`
on dask, on every sea and seed). A candidate that violates a limit is never returned as the
best: :func:`tune` raises :class:`InfeasibleError` naming the binding constraint instead.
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
from . import margins as margins_module
from . import metrics, spectral

__all__ = [
    "SEA_STATES",
    "MEAN_PERIOD_SPECTRA",
    "SeaState",
    "sea_state",
    "Limits",
    "limits_from_params",
    "CONSTRAINTS",
    "ROBUSTNESS",
    "CURRENT_LIMIT_FRACTION",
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
#: Constraints of the linear loop (screen only; module docstring).
ROBUSTNESS = ("noise_rate_cmd", "noise_current", "gain_margin", "phase_margin")
_UNITS = {"precession": "rad", "precession_rate": "rad/s", "current": "A",
          "noise_rate_cmd": "x base", "noise_current": "x base", "gain_margin": "dB",
          "phase_margin": "deg"}
#: Default current limit of the tuning as a fraction of the drive's (module docstring).
CURRENT_LIMIT_FRACTION = 0.99


@dataclasses.dataclass(frozen=True)
class SeaState:
    """One sea of the tuning set: a name, the wave block's parameters and the seed of its
    realisation (``None``: the base set's wave and sensor seeds; else both are ``seed``)."""

    name: str
    wave: Any
    seed: int | None = None

    def with_seed(self, seed: int) -> SeaState:
        """The same sea with ``wave.seed`` and the sensor's seed set to ``seed``."""
        base = self.name.split(", seed ")[0]
        return SeaState(name=f"{base}, seed {seed}", wave=self.wave.replace(seed=int(seed)),
                        seed=int(seed))

    def apply(self, params: Any) -> Any:
        """``params`` with this sea (and its sensor seed)."""
        out = params.replace(wave=self.wave)
        return out if self.seed is None else out.replace("sensor", seed=self.seed)


def sea_state(base_wave: Any, *, code: int | None = None, spectrum: str | None = None,
              hs: float | None = None, period: float | None = None,
              length_scale: float = 1.0, name: str | None = None,
              gain: float | None = None) -> SeaState:
    """A sea from Table 2.1 (``code``) or from ``hs`` / ``period``, on top of ``base_wave``.

    ``period`` is the mean period T1 for the ``ittc``/``issc`` spectra and the peak period
    Tp for the others. ``length_scale`` λ = model/full size applies Froude scaling to a
    full-scale sea state (Hs·λ, T·√λ) for a model such as the rig. ``gain`` replaces the
    disturbance gain T_M.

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
    changes: dict[str, Any] = {"signal": "spectrum", "spectrum": spectrum, "hs": hs,
                               key: period}
    if gain is not None:
        changes["gain"] = float(gain)
    wave = base_wave.replace(**changes)
    if name is None:
        label = f"SS{code}" if code is not None else spectrum
        name = f"{label} Hs {hs:.3g} m {key.upper()} {period:.3g} s"
        if gain is not None:
            name += f" T_M {gain:g}"
    return SeaState(name=name, wave=wave)


@dataclasses.dataclass(frozen=True)
class Limits:
    """Limits of the constraints (SI) and the peak factor of the frequency-domain screen.

    ``peak_factor`` k: the screen's peak is k σ. The largest of N Gaussian peaks exceeds
    x σ with probability ≈ 1 − exp(−N exp(−x²/2)) (Rice); the rig's precession crosses zero
    upwards about 1.3 times a second, N ≈ 180 over the 140 s the controller acts, and the
    default 4.5 leaves ≈ 0.7 % per run and sea (4 σ: 6 %; the thesis's LQR on the Tp-reading
    sea, seed 2024, peaks at 3.97 σ of precession). The time-domain verification then
    replaces k by what each sea showed (:func:`recalibrate`).

    ``noise_gain``: largest σ of the noise-driven rate command and current as a multiple of
    the base controller's (``inf``: no bound). ``gain_margin_db`` [dB] / ``phase_margin_deg``
    [deg]: smallest margins over the ships of ``ship_spread`` (0 disables the bound).
    """

    precession: float
    precession_rate: float
    current: float
    peak_factor: float = 4.5
    noise_gain: float = 2.0
    gain_margin_db: float = 6.0
    phase_margin_deg: float = 45.0
    ship_spread: float = 0.2

    def __post_init__(self) -> None:
        for name in (*CONSTRAINTS, "peak_factor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(_NAME, f"limit.{name}", value, "must be finite and > 0")
        if not (self.noise_gain > 0 and not math.isnan(self.noise_gain)):
            raise ParameterError(_NAME, "limit.noise_gain", self.noise_gain,
                                 "must be > 0 (inf: no bound)")
        for name in ("gain_margin_db", "phase_margin_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(_NAME, f"limit.{name}", value, "must be finite and >= 0")
        if not (math.isfinite(self.ship_spread) and 0.0 <= self.ship_spread < 1.0):
            raise ParameterError(_NAME, "limit.ship_spread", self.ship_spread,
                                 "must be in [0, 1)")

    def bound(self, name: str) -> float:
        """The limit of constraint ``name`` in its unit (:data:`_UNITS`)."""
        robust = {"noise_rate_cmd": self.noise_gain, "noise_current": self.noise_gain,
                  "gain_margin": self.gain_margin_db, "phase_margin": self.phase_margin_deg}
        return robust[name] if name in robust else float(getattr(self, name))


def limits_from_params(params: Any, **changes: float | None) -> Limits:
    """The default :class:`Limits` of a system (braking angle, rate limit,
    :data:`CURRENT_LIMIT_FRACTION` of the current limit, the robustness defaults);
    ``changes`` (``precession=...``, ``noise_gain=...`` etc., SI) replace them, ``None``
    keeps the default."""
    base: dict[str, float] = dict(
        precession=float(params.controller.precession_limit),
        precession_rate=float(params.controller.rate_limit),
        current=CURRENT_LIMIT_FRACTION * float(params.motor.current_limit))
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
    """Frequency-domain figures of one controller over the seas and ships.

    ``ratio`` / ``roll_rms`` / ``usage`` are per sea (usage: peak-factor × σ of each
    constrained signal, wave and sensor noise together, SI). ``noise`` holds the σ of the
    noise-driven ``rate_cmd`` [rad/s] and ``current`` [A] and ``noise_gain`` their ratios to
    the base controller's; ``margins`` is the nominal ship's
    :class:`~gyrostab.design.margins.Margins` and ``worst_margins`` the smallest over the
    ships (:func:`gyrostab.design.margins.worst`). ``violation[c]`` for every constraint of
    :data:`CONSTRAINTS` and :data:`ROBUSTNESS` (≤ 0 when met): usage / limit − 1 (max over
    seas), noise gain / bound − 1, 1 − margin / bound (10 if a ship's loop is unstable).
    """

    controller: Any
    ratio: tuple[float, ...]
    roll_rms: tuple[float, ...]
    usage: tuple[dict[str, float], ...]
    violation: dict[str, float]
    stable: bool
    noise: dict[str, float] = dataclasses.field(default_factory=dict)
    noise_gain: dict[str, float] = dataclasses.field(default_factory=dict)
    margins: Any = None
    worst_margins: dict[str, float] = dataclasses.field(default_factory=dict)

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
    def robust(self) -> bool:
        """Stable and every :data:`ROBUSTNESS` constraint met (the peaks may not be)."""
        return self.stable and all(self.violation.get(c, 0.0) <= 0.0 for c in ROBUSTNESS)

    @property
    def binding(self) -> str:
        """The constraint closest to (or furthest beyond) its limit."""
        return max(self.violation, key=lambda k: self.violation[k])


class Screen:
    """Frequency-domain evaluator of controllers on one plant over a set of seas.

    Parameters
    ----------
    params : SystemParams
        The plant (ship, gyro, motor) and the base controller (the reference of the noise
        gains).
    seas : sequence of SeaState
        Their seeds do not matter here (the screen is an expectation over realisations).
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
        self.ships = margins_module.MarginScreen(params, limits.ship_spread)
        base = spectral.closed_loop(self.plant, params.controller)
        noise = spectral.noise_rms(base, params.sensor) if base.stable else {}
        self.base_noise = {c: float(noise.get(c, math.nan)) for c in ("rate_cmd", "current")}
        self.n_evaluations = 0
        self.eval_time = 0.0

    def _noise_gain(self, noise: Mapping[str, float]) -> dict[str, float]:
        out = {}
        for c in ("rate_cmd", "current"):
            ref = self.base_noise[c]
            out[c] = noise[c] / ref if ref > 0 and math.isfinite(ref) else (
                0.0 if noise[c] == 0.0 else math.inf)
        return out

    def evaluate(self, controller: Any) -> Evaluation:
        """:class:`Evaluation` of one controller record."""
        started = _time.perf_counter()
        real = spectral.controller_realisation(controller)
        loop = spectral.closed_loop(self.plant, controller, realisation=real)
        figs = [spectral.figures(loop, g) for g in self.grids]
        noise = (spectral.noise_rms(loop, self.params.sensor) if loop.stable
                 else dict.fromkeys(spectral.OUTPUTS, math.inf))
        k = self.limits.peak_factor
        usage = tuple({c: k * math.hypot(f.rms[c], noise[c]) for c in CONSTRAINTS}
                      for f in figs)
        violation = {c: max(u[c] for u in usage) / getattr(self.limits, c) - 1.0
                     for c in CONSTRAINTS}
        ratio = tuple(f.fft_area["roll"] / u.fft_area["roll"]
                      for f, u in zip(figs, self.undamped, strict=True))
        lim = self.limits
        gains = self._noise_gain(noise)
        violation["noise_rate_cmd"] = gains["rate_cmd"] / lim.noise_gain - 1.0
        violation["noise_current"] = gains["current"] / lim.noise_gain - 1.0
        nominal, worst = None, {}
        if loop.stable:
            ships = self.ships.evaluate(controller, real, loop)
            nominal, worst = ships[0], margins_module.worst(ships)
            if worst["stable"]:
                violation["gain_margin"] = (1.0 - worst["gain_margin_db"] / lim.gain_margin_db
                                            if lim.gain_margin_db > 0 else -1.0)
                violation["phase_margin"] = (
                    1.0 - worst["phase_margin_deg"] / lim.phase_margin_deg
                    if lim.phase_margin_deg > 0 else -1.0)
            else:  # a ship of the spread the controller does not stabilise
                violation["gain_margin"] = violation["phase_margin"] = 10.0
        else:
            violation["gain_margin"] = violation["phase_margin"] = math.inf
        self.n_evaluations += 1
        self.eval_time += _time.perf_counter() - started
        return Evaluation(controller=controller, ratio=ratio,
                          roll_rms=tuple(f.rms["roll"] for f in figs), usage=usage,
                          violation=violation, stable=loop.stable,
                          noise={c: noise[c] for c in ("rate_cmd", "current")},
                          noise_gain=gains, margins=nominal, worst_margins=worst)


class InfeasibleError(ParameterError):
    """No candidate meets every limit; ``constraint`` is the binding one."""

    def __init__(self, constraint: str, value: float, limit: float, detail: str) -> None:
        self.constraint = constraint
        self._args = (constraint, value, limit, detail)
        super().__init__(_NAME, f"limit.{constraint}", limit,
                         f"infeasible: the best compromise has {value:.4g} "
                         f"{_UNITS.get(constraint, '')} ({detail})")

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (type(self), self._args)  # pickles across dask workers


@dataclasses.dataclass
class TuneResult:
    """Outcome of :func:`tune`: the best feasible evaluation, the thesis's, all evaluated
    points ``(mean ratio, worst ratio, precession use / limit, feasible)`` for the Pareto
    plot (``cloud``), every stable evaluation (``evaluations``, for :func:`recalibrate`),
    screening statistics and the seas screened."""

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
    seas: tuple[SeaState, ...] = ()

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
        values = [min(ev.violation[c], 1e3) for c in (*CONSTRAINTS, *ROBUSTNESS)]
        if target is not None:
            values.append(_score(ev, objective) / target - 1.0)
        return np.array(values)

    n_con = len(CONSTRAINTS) + len(ROBUSTNESS) + (target is not None)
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
                      wall_time=_time.perf_counter() - started, seas=screen.seas)


_INVALID = Evaluation(controller=None, ratio=(math.inf,), roll_rms=(math.inf,),
                      usage=({c: math.inf for c in CONSTRAINTS},),
                      violation={c: math.inf for c in (*CONSTRAINTS, *ROBUSTNESS)},
                      stable=False)


def _by_margin(feasible: list[tuple[np.ndarray, Evaluation]], objective: str,
               margins: Sequence[float]) -> list[tuple[np.ndarray, Evaluation]]:
    """Best point within ``m`` × every peak limit (and every :data:`ROBUSTNESS` constraint
    met), for each margin ``m`` (distinct, best first)."""
    ranked = sorted(feasible, key=lambda item: _score(item[1], objective))
    out: list[tuple[np.ndarray, Evaluation]] = []
    for m in margins:
        if not 0.0 < m <= 1.0:
            raise ParameterError(_NAME, "margins", m, "must be in (0, 1]")
        for x, ev in ranked:
            if ev.robust and all(ev.violation[c] + 1.0 <= m for c in CONSTRAINTS):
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
    if name in CONSTRAINTS:
        value = max(u[name] for u in best.usage)
        return InfeasibleError(name, value, getattr(limits, name),
                               f"{limits.peak_factor:g} sigma of {name} over the seas, limit "
                               f"{getattr(limits, name):.4g} {_UNITS[name]}")
    return InfeasibleError(name, _robust_value(best, name), limits.bound(name),
                           _robust_detail(name, limits))


def _robust_value(ev: Evaluation, name: str) -> float:
    """The figure of a :data:`ROBUSTNESS` constraint of ``ev`` in its unit."""
    if name.startswith("noise_"):
        return ev.noise_gain.get(name.removeprefix("noise_"), math.inf)
    key = "gain_margin_db" if name == "gain_margin" else "phase_margin_deg"
    return ev.worst_margins.get(key, -math.inf)


def _robust_detail(name: str, limits: Limits) -> str:
    if name.startswith("noise_"):
        return (f"sigma of the noise-driven {name.removeprefix('noise_')} over the base "
                f"controller's, bound {limits.noise_gain:g} x")
    what = "gain" if name == "gain_margin" else "phase"
    return (f"smallest {what} margin over the ship and +-{100 * limits.ship_spread:g} % of its "
            f"inertia, damping and stiffness, bound {limits.bound(name):g} {_UNITS[name]}")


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
                        limits: Limits, f_max: float = BAND_HZ,
                        limit_window: tuple[float, float] | None = None,
                        drive_current_limit: float | None = None) -> dict[str, Any]:
    """Objective and constraints of one simulated run (the verification of a candidate).

    ``signals`` holds ``precession`` [rad], ``precession_rate`` [rad/s] and ``current`` [A]
    on ``t``, optionally ``rate_cmd`` [rad/s]. Returns ``ratio``
    (:func:`gyrostab.design.metrics.fft_area_ratio` in ``window`` and the band), ``roll_rms``
    [rad] in ``window``, the maxima ``max_<constraint>`` over ``limit_window`` (default the
    whole record, the starter ramp included), ``violation`` per constraint (max/limit − 1),
    ``feasible``, ``time_at_current_limit`` [s] (time with ``|current| ≥``
    :data:`CURRENT_LIMIT_FRACTION` × ``drive_current_limit``, default ``limits.current /
    CURRENT_LIMIT_FRACTION``) and, with ``rate_cmd``, ``command_step_rms`` [rad/s] (r.m.s. of
    its sample-to-sample change in ``window``: the sensor noise the drive receives).
    """
    ratio = metrics.fft_area_ratio(t, roll, undamped_roll, window, f_max=f_max)
    out: dict[str, Any] = {"ratio": float(ratio), "roll_rms": metrics.rms(t, roll, window),
                           "undamped_roll_rms": metrics.rms(t, undamped_roll, window)}
    span = (float(t[0]), float(t[-1])) if limit_window is None else limit_window
    violation = {}
    for name in CONSTRAINTS:
        peak = metrics.peak(t, signals[name], span)
        out[f"max_{name}"] = peak
        violation[name] = peak / getattr(limits, name) - 1.0
    out["violation"] = violation
    out["feasible"] = all(v < 0.0 for v in violation.values())
    drive = (limits.current / CURRENT_LIMIT_FRACTION if drive_current_limit is None
             else float(drive_current_limit))
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    at_limit = np.abs(np.asarray(signals["current"])) >= CURRENT_LIMIT_FRACTION * drive
    out["time_at_current_limit"] = float(np.count_nonzero(at_limit) * dt)
    if "rate_cmd" in signals:
        inside = (t >= window[0]) & (t <= window[1])
        steps = np.diff(np.asarray(signals["rate_cmd"])[inside])
        out["command_step_rms"] = float(np.sqrt(np.mean(steps**2))) if steps.size else 0.0
    return out


def select_verified(verified: Sequence[Sequence[Mapping[str, Any]]], limits: Limits,
                    objective: str = "mean", first: int = 1,
                    eligible: Sequence[bool] | None = None) -> int:
    """Index of the best controller that meets every limit on every sea in the time domain.

    ``verified[s][j]`` are the :func:`time_domain_figures` of controller j on run s (a sea
    and a seed); only ``j >= first`` compete (index 0 is the thesis's reference by
    convention), and of those only the ``eligible`` ones (e.g. the screen's
    :attr:`Evaluation.robust`; default all).

    Raises
    ------
    InfeasibleError
        No competing controller is feasible on every sea; names the constraint of the one
        closest to feasibility.
    """
    n = len(verified[0])
    agg = np.mean if objective == "mean" else np.max
    allowed = [j for j in range(first, n) if eligible is None or eligible[j]]
    if not allowed:
        raise InfeasibleError("robustness", math.inf, 0.0,
                              "no verified controller meets the noise and margin bounds")
    feasible = [j for j in allowed if all(v[j]["feasible"] for v in verified)]
    if feasible:
        return min(feasible, key=lambda j: float(agg([v[j]["ratio"] for v in verified])))

    def worst(j: int) -> tuple[float, str]:
        return max((v[j]["violation"][c], c) for v in verified for c in CONSTRAINTS)

    j = min(allowed, key=lambda k: worst(k)[0])
    excess, name = worst(j)
    limit = getattr(limits, name)
    raise InfeasibleError(name, limit * (1.0 + excess), limit,
                          "time-domain maximum over the run on some sea and seed: every "
                          "verified candidate exceeds a limit")


def recalibrate(result: TuneResult, verified_evals: Sequence[Evaluation],
                verified: Sequence[Sequence[Mapping[str, Any]]], limits: Limits,
                margins: Sequence[float] = (1.0, 0.97, 0.94),
                sea_of_run: Sequence[int] | None = None,
                only_stricter: bool = False) -> list[Evaluation]:
    """Second-round candidates from peak factors measured in the time domain.

    For every run s (a sea and a seed; ``sea_of_run[s]`` is its sea's index in the screen,
    default s) and constraint c, the factor ``max_j (time-domain max / screen σ)`` over the
    verified controllers j (``verified_evals[j]`` screened, ``verified[s][j]`` simulated)
    replaces the screen's single ``peak_factor``; the screened points that meet the
    :data:`ROBUSTNESS` bounds are re-ranked with it, and for each margin m the best one within
    m × every limit (not verified yet) is returned. With ``only_stricter`` a measured factor
    below the screen's ``peak_factor`` is not used (the time domain can only tighten the
    screen: a few seeds' peaks say little about the next seed's).
    """
    k = limits.peak_factor
    runs = range(len(verified))
    sea = list(runs) if sea_of_run is None else list(sea_of_run)
    floor = k if only_stricter else 0.0
    factor = [{c: max(floor, *(verified[s][j][f"max_{c}"] / max(ev.usage[sea[s]][c] / k,
                                                                  1e-300)
                               for j, ev in enumerate(verified_evals)))
               for c in CONSTRAINTS} for s in runs]
    done = {id(ev.controller) for ev in verified_evals}

    def use(ev: Evaluation) -> float:
        return max(ev.usage[sea[s]][c] / k * factor[s][c] / getattr(limits, c)
                   for s in runs for c in CONSTRAINTS)

    ranked = sorted((ev for ev in result.evaluations
                     if ev.robust and id(ev.controller) not in done),
                    key=lambda ev: _score(ev, result.objective))
    out: list[Evaluation] = []
    for m in margins:
        for ev in ranked:
            if use(ev) <= m:
                if all(ev is not o for o in out):
                    out.append(ev)
                break
    return out
