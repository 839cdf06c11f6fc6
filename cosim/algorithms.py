"""Fixed-step co-simulation algorithms (libcosim's ``algorithm`` role).

Every algorithm advances one base step ``n`` from ``t_n = t0 + n·h`` on an
:class:`~cosim.exchange.Exchange` with a :class:`~cosim.schedule.Schedule` (multi-rate
decimation and output visibility are described in :mod:`cosim.schedule`).

* :class:`JacobiAlgorithm` — every due slave steps from ``t_n`` with the inputs of ``t_n``,
  then all outputs are exchanged. Each connection adds one step of delay (the value a slave
  sees over ``[t_n, t_n+1]`` is its source's output at ``t_n``).
* :class:`GaussSeidelAlgorithm` — slaves step one after the other in a fixed order and each
  slave's outputs are passed on immediately, so a slave downstream in the order sees the
  upstream output at ``t_n+1`` (no delay on forward links, one step on backward links).
  The order is :func:`~cosim.schedule.gauss_seidel_order`, or given explicitly.
* :class:`IterativeJacobiAlgorithm` — strong coupling: each macro step is a Jacobi step
  repeated from saved FMU states (``fmi2GetFMUstate`` / ``fmi2SetFMUstate``) with the inputs
  replaced by the outputs of the previous attempt, until the coupled inputs change by less
  than the tolerance (or the iteration cap is hit, which is counted and warned about). The
  converged result is the implicit coupling: the inputs held over ``[t_n, t_n+1]`` equal the
  connected outputs at ``t_n+1``.

:func:`initialize_coupled` is the fixed point of the exchange in initialisation mode.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from .exchange import Exchange
from .schedule import Schedule, gauss_seidel_order
from .ssp.system import Component

__all__ = [
    "ConvergenceWarning",
    "initialize_coupled",
    "Algorithm",
    "JacobiAlgorithm",
    "GaussSeidelAlgorithm",
    "IterativeJacobiAlgorithm",
    "make_algorithm",
    "ALGORITHMS",
]


class ConvergenceWarning(RuntimeWarning):
    """A fixed-point iteration (initialisation or strong coupling) hit its iteration cap."""


# =========================================================================== init
def initialize_coupled(
    exchange: Exchange, tolerance: float = 1e-10, max_iterations: int = 50
) -> tuple[float, int, bool]:
    """Fixed-point exchange in initialisation mode (all slaves between Enter/Exit).

    Repeats ``write all inputs → read all outputs → deliver connections`` until the largest
    change of a coupled input over one pass is ``<= tolerance · max(1, |u|)`` (mixed
    absolute/relative test on every input), or ``max_iterations`` passes; the last inputs are
    then written once more so every slave holds them when initialisation ends. The first pass
    starts from the inputs' start values.

    Returns
    -------
    residual : float
        Largest scaled input change of the last pass (0 when there is nothing to exchange).
    iterations : int
        Passes made.
    converged : bool
    """
    residual = 0.0
    converged = False
    passes = 0
    for _ in range(max_iterations):
        passes += 1
        before = exchange.snapshot_u()
        for s in exchange.slaves:
            s.set_inputs()
        exchange.read(range(len(exchange.slaves)))
        exchange.copy_all()
        residual = _scaled_change(exchange.U, before)
        if residual <= tolerance:
            converged = True
            break
    for s in exchange.slaves:
        s.set_inputs()
    return residual, passes, converged


def _scaled_change(now: Mapping[str, np.ndarray], before: Mapping[str, np.ndarray]) -> float:
    worst = 0.0
    for base_type, arr in now.items():
        if arr.size == 0:
            continue
        if base_type == "Real":
            prev = before[base_type]
            with np.errstate(invalid="ignore"):
                diff = np.abs(arr - prev) / np.maximum(1.0, np.abs(arr))
            if not np.all(np.isfinite(diff)):
                return math.inf
            worst = max(worst, float(diff.max()))
        elif np.any(arr != before[base_type]):
            worst = max(worst, 1.0)
    return worst


# =========================================================================== algorithms
class Algorithm:
    """Base class: binds slaves, exchange and schedule; :meth:`step` advances one base step.

    Parameters
    ----------
    visibility : {"end", "start"}
        Output visibility of decimated slaves (``"end"`` = libcosim, ``"start"`` = ecos).
    """

    name = "base"

    def __init__(self, *, visibility: str = "end") -> None:
        self.visibility = visibility
        self.stats: dict[str, float] = {}

    def bind(self, exchange: Exchange, factors: Sequence[int], base_step: float) -> None:
        """Attach to an exchange; ``factors`` are the slaves' decimation factors."""
        self.exchange = exchange
        self.slaves = exchange.slaves
        self.schedule = Schedule(factors, self.visibility)
        self.step_sizes = [k * base_step for k in factors]
        self.base_step = base_step

    def step(self, n: int, t: float) -> None:
        """Advance base step ``n`` from ``t = t0 + n·h``."""
        raise NotImplementedError

    # the set + step of every algorithm (one implementation; the get is Exchange.read)
    def _advance(self, stepping: Iterable[int], t: float) -> None:
        """Set the inputs of each slave of ``stepping`` and step it from ``t`` by its size."""
        slaves, hs = self.slaves, self.step_sizes
        for i in stepping:
            s = slaves[i]
            s.set_inputs()
            s.do_step(t, hs[i])



class JacobiAlgorithm(Algorithm):
    """Fixed-step Jacobi: all due slaves step in parallel semantics, then exchange."""

    name = "jacobi"

    def bind(self, exchange: Exchange, factors: Sequence[int], base_step: float) -> None:
        super().bind(exchange, factors, base_step)
        self._uniform = self.schedule.uniform
        self._every = range(len(self.slaves))

    def step(self, n: int, t: float) -> None:
        stepping: Sequence[int]
        reading: Sequence[int]
        if self._uniform:  # every slave steps and is read every base step
            stepping = reading = self._every
        else:
            stepping, reading = self.schedule.at(n)
        self._advance(stepping, t)
        self.exchange.read(reading)
        self.exchange.copy_all()


class GaussSeidelAlgorithm(Algorithm):
    """Fixed-step Gauss-Seidel in a given or computed order (see :func:`gauss_seidel_order`).

    Parameters
    ----------
    order : sequence of str, optional
        Instance names in stepping order (all instances, each once).
    """

    name = "gauss-seidel"

    def __init__(self, order: Sequence[str] | None = None, *, visibility: str = "end") -> None:
        super().__init__(visibility=visibility)
        self.order_names = list(order) if order is not None else None

    def bind(self, exchange: Exchange, factors: Sequence[int], base_step: float,
             components: Sequence[Component] | None = None) -> None:
        super().bind(exchange, factors, base_step)
        names = [s.name for s in self.slaves]
        if self.order_names is None:
            if components is None:
                self.order_names = names
            else:
                self.order_names = gauss_seidel_order(components, exchange.connections)
        if sorted(self.order_names) != sorted(names):
            raise ValueError(f"Gauss-Seidel order {self.order_names} must list every instance "
                             f"{names} exactly once")
        self.order = [exchange.index[n] for n in self.order_names]
        self._plans: dict[int, list[tuple]] = {}

    def _plan(self, n: int) -> list[tuple]:
        """Per schedule phase: ``(slave, index, steps?, reads?, step size)`` in order."""
        phase = n % self.schedule.period
        plan = self._plans.get(phase)
        if plan is None:
            stepping, reading = self.schedule.at(n)
            plan = [(self.slaves[i], i, i in stepping, i in reading, self.step_sizes[i])
                    for i in self.order if i in stepping or i in reading]
            if self.schedule.period <= Schedule._MAX_TABLE:
                self._plans[phase] = plan
        return plan

    def step(self, n: int, t: float) -> None:
        ex = self.exchange
        for _s, i, steps, reads, _h in self._plan(n):
            if steps:
                self._advance((i,), t)
            if reads:
                ex.read((i,))
                ex.copy_from(i)


class IterativeJacobiAlgorithm(Algorithm):
    """Jacobi with per-step fixed-point iteration and state rollback (strong coupling).

    Parameters
    ----------
    tolerance : float
        Convergence test on the coupled inputs: largest ``|Δu| / max(1, |u|)`` between two
        attempts of the same step.
    max_iterations : int
        Attempts per step; when reached the last attempt is kept, the step is counted in
        ``stats["unconverged_steps"]`` and a :class:`ConvergenceWarning` is issued (once).

    Attributes
    ----------
    stats : dict
        ``iterations`` (total attempts), ``max_iterations_per_step``, ``unconverged_steps``,
        ``max_residual`` (largest final residual of a step).
    """

    name = "iterative"

    def __init__(self, tolerance: float = 1e-10, max_iterations: int = 20, *,
                 visibility: str = "end") -> None:
        super().__init__(visibility=visibility)
        if max_iterations < 1:
            raise ValueError("max_iterations must be >= 1")
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self.stats = {"iterations": 0, "max_iterations_per_step": 0, "unconverged_steps": 0,
                      "max_residual": 0.0}
        self._warned = False
        self._states: list[object] = []

    def bind(self, exchange: Exchange, factors: Sequence[int], base_step: float) -> None:
        super().bind(exchange, factors, base_step)
        cannot = [s.name for s in self.slaves if not s.can_get_and_set_state]
        if cannot:
            raise ValueError("the iterative algorithm needs fmi2Get/SetFMUstate; these "
                             f"instances cannot save their state: {', '.join(cannot)}")
        self._states = [None] * len(self.slaves)
        self._before = {k: np.empty_like(v) for k, v in exchange.U.items()}

    def step(self, n: int, t: float) -> None:
        slaves, ex = self.slaves, self.exchange
        stepping, reading = self.schedule.at(n)
        states = self._states
        for i in stepping:
            # free + get: pythonfmu 0.7.0 allocates a new snapshot even when handed an old
            # one to overwrite (FMI allows reuse), so reuse leaked ~200 B per step and slave
            if states[i] is not None:
                slaves[i].free_state(states[i])
            states[i] = slaves[i].get_state(None)
        residual = math.inf
        it = 0
        for it in range(1, self.max_iterations + 1):
            if it > 1:
                for i in stepping:
                    slaves[i].set_state(states[i])
            self._advance(stepping, t)
            ex.read(reading)
            for k, arr in ex.U.items():
                np.copyto(self._before[k], arr)
            ex.copy_all()
            residual = _scaled_change(ex.U, self._before)
            if residual <= self.tolerance:
                break
        st = self.stats
        st["iterations"] += it
        st["max_iterations_per_step"] = max(st["max_iterations_per_step"], it)
        if residual > self.tolerance:
            st["unconverged_steps"] += 1
            st["max_residual"] = max(st["max_residual"], residual)
            if not self._warned:
                self._warned = True
                warnings.warn(
                    f"iterative coupling did not converge at t = {t:.9g} s after {it} "
                    f"iterations (residual {residual:.3g} > {self.tolerance:g}); "
                    "further occurrences are only counted",
                    ConvergenceWarning, stacklevel=3)
        else:
            st["max_residual"] = max(st["max_residual"], residual)

    def release(self) -> None:
        """Free the saved FMU states."""
        for i, state in enumerate(self._states):
            if state is not None:
                try:
                    self.slaves[i].free_state(state)
                except Exception:  # pragma: no cover - freeing is best effort
                    pass
                self._states[i] = None


ALGORITHMS = ("jacobi", "gauss-seidel", "iterative")


def make_algorithm(
    name: str | Algorithm,
    *,
    tolerance: float = 1e-10,
    max_iterations: int = 20,
    visibility: str = "end",
    order: Sequence[str] | None = None,
) -> Algorithm:
    """Build an algorithm by name (``"jacobi"``, ``"gauss-seidel"``, ``"iterative"``)."""
    if isinstance(name, Algorithm):
        return name
    key = name.lower().replace("_", "-")
    if key == "jacobi":
        return JacobiAlgorithm(visibility=visibility)
    if key in ("gauss-seidel", "gaussseidel", "gs"):
        return GaussSeidelAlgorithm(order, visibility=visibility)
    if key in ("iterative", "iterative-jacobi"):
        return IterativeJacobiAlgorithm(tolerance, max_iterations, visibility=visibility)
    raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
