"""Monolithic reference simulation: every block composed into one system.

This is the oracle the co-simulation is checked against and the fast path for sweeps. It
composes the six block descriptors (:mod:`gyrostab.block`) with the wiring table
:data:`gyrostab.wiring.CONNECTIONS` (the SSP's connections).

Modules: :mod:`~gyrostab.reference.result` (recorded signals),
:mod:`~gyrostab.reference.coupled_plant` (the coupled continuous plant, the integer time grid),
:mod:`~gyrostab.reference.oracle`, :mod:`~gyrostab.reference.fast` (one run) and
:mod:`~gyrostab.reference.batch` (vectorised runs); this package's :func:`simulate` and
:func:`simulate_batch` choose among them (the keyword ``engine`` names the choice in both).
Engine choice, accuracy and speed as measured:
docs/reference-model.md.

Two engines of one run
----------------------
``engine="oracle"``
    The continuous blocks (ship, gyro, motor) form ONE state vector integrated by
    :func:`scipy.integrate.solve_ivp` at tight tolerance (``DOP853`` by default,
    ``solver="Radau"`` available). Inside it the coupling ship ↔ gyro ↔ motor is
    instantaneous (algebraic, no delay). The discrete sensor and controller are exact
    zero-order-hold sample events: the system is integrated sample interval by sample
    interval; at each sample instant t_n = n·T the sensor samples the continuous outputs at
    t_n, then the controller samples the sensor's new outputs (same instant, no delay;
    ``discrete_chain="delayed"`` makes the controller use the sensor value of the previous
    sample instead), and ``rate_cmd`` is held until the next sample. Random numbers come
    from ONE ``numpy.random.default_rng(params.sensor.seed)`` owned by the sensor (three
    normals per sample when ``sensor.noise``), exactly as the Sensor FMU draws them, so
    noise sequences agree.
``engine="fast"``
    Fixed step h = controller sample period. The continuous part is advanced with an exact
    discretisation of its linear dynamics in which the only state-dependent coefficient, the
    gyroscopic coupling κ = L·cos α (it multiplies both τ_roll = −n κ α' and the gimbal torque
    κ φ'), is frozen over the step at its predicted mid-step value and the matrix exponential
    is interpolated from a table over κ. The wave torque is treated as linear over the step
    (first-order hold, exact for a ramp). A motor held at its voltage or current limit over
    the whole step is stepped exactly too, in that clipped regime (κ at the mean of the start
    and the predicted end angle). Other steps on which a nonlinearity is active (motor
    voltage/current limit entered or left, precession end stop) are integrated with RK4
    sub-steps (20 for the rig's motor) of the full nonlinear right-hand side with the same
    first-order-hold wave torque instead. Sensor, controller
    and spin ramp are the blocks' own float kernels (single run) or, in a batch, the
    sensor's law over arrays and an array replica of the controller (:func:`simulate_batch`).
    The rigid-body gyro's terms (:func:`gyrostab.gyro.rigid_body_law`, the added roll inertia
    as −δ φ'') are torques held over each step at the mean of their start and predicted end
    values. Supported: linear ship model, both motor models, both gyro models and spin
    directions, every controller mode and sensor option.

Recorded signals
----------------
:class:`Result` holds ``time`` and one array per FMU output variable, named
``"<instance>.<variable>"`` (``"ship.roll"``, ``"motor.precession"``,
``"controller.rate_cmd"``, ``"wave.tau_wave"``, ``"gyro.tau_roll"``,
``"sensor.roll_meas"``, ...). Values at a recording instant t_k are the continuous outputs
at t_k and the discrete outputs *after* their update at t_k (right-continuous hold: the
value held on [t_k, t_k + T)). Note that an FMU reports after ``do_step(t, h)`` the value
it holds on [t, t+h) as its output "at t + h"; so a co-simulation's discrete signals at t_k
correspond to this record at t_{k−1}.
"""

from __future__ import annotations

import time as _time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ParameterError
from .batch import _simulate_fast
from .coupled_plant import TICK, _grid
from .fast import _simulate_fast_single
from .oracle import _simulate_oracle
from .result import (
    _NAME,
    CONTINUOUS_BLOCKS,
    DISCRETE_BLOCKS,
    BatchResult,
    Result,
    signal_names,
)

__all__ = [
    "Result",
    "BatchResult",
    "simulate",
    "simulate_batch",
    "signal_names",
    "CONTINUOUS_BLOCKS",
    "DISCRETE_BLOCKS",
    "TICK",
]


def simulate(
    params: Any,
    stop_time: float,
    *,
    engine: str = "oracle",
    rtol: float = 1e-10,
    atol: float = 1e-12,
    record_step: float | None = None,
    solver: str = "DOP853",
    discrete_chain: str = "same_instant",
    method: str | None = None,
) -> Result:
    """Simulate the complete system monolithically.

    Parameters
    ----------
    params : gyrostab.parameters.SystemParams
        All six blocks' parameters.
    stop_time : float
        End time [s] (a multiple of 1 ns).
    engine : {"oracle", "fast"}
        See the module docstring.
    rtol, atol : float
        ``solve_ivp`` tolerances (oracle only). The defaults (1e-10 / 1e-12; states are
        O(0.01–100) in SI) make the integration error negligible against every comparison
        made with it (tested convergence ratio, see tests/unit/test_reference.py).
    record_step : float, optional
        Recording interval [s]; default the controller's sample period. Every recording
        instant is an exact integration end point (no interpolation).
    solver : str
        ``solve_ivp`` method for the oracle (``"DOP853"`` default, ``"Radau"``, ``"BDF"``,
        ``"LSODA"``; docs/reference-model.md for the measured choice). An interval on which
        the adaptive solver needs more than 1500 RHS calls (a sliding mode on a switching
        surface of the right-hand side, e.g. an end-stop contact) is redone
        with 5 µs fixed RK4 sub-steps (counted in ``stats["n_fallback_intervals"]``).
    discrete_chain : {"same_instant", "delayed"}
        ``"same_instant"``: at a common sample instant the controller uses the sensor output
        updated at that instant (ideal sampled-data loop). ``"delayed"``: it uses the sensor
        output held from the previous sample (what a Jacobi co-simulation step produces).
    method : {"oracle", "fast"}, optional
        Deprecated name of ``engine`` (kept for one release; a ``DeprecationWarning``).

    Returns
    -------
    Result

    Raises
    ------
    ParameterError
        For a bad ``stop_time``, ``record_step``, ``engine`` or sample periods.
    ModelError
        If the state becomes non-finite or the solver fails.
    """
    if method is not None:
        warnings.warn("reference.simulate(method=...) is deprecated; use engine=...",
                      DeprecationWarning, stacklevel=2)
        engine = method
    if engine not in ("oracle", "fast"):
        raise ParameterError(_NAME, "engine", engine, "must be 'oracle' or 'fast'")
    if discrete_chain not in ("same_instant", "delayed"):
        raise ParameterError(
            _NAME, "discrete_chain", discrete_chain, "must be 'same_instant' or 'delayed'"
        )
    if engine == "fast":
        return _simulate_fast_single(params, stop_time, record_step, discrete_chain)
    grid = _grid(params, stop_time, record_step)
    return _simulate_oracle(params, grid, rtol, atol, solver, discrete_chain)


def simulate_batch(
    params_list: Sequence[Any],
    stop_time: float,
    *,
    record_step: float | None = None,
    signals: Sequence[str] | None = None,
    engine: str = "loop",
    processes: int | None = None,
) -> BatchResult:
    """The fast engine over a batch of parameter sets (sweeps, tuning).

    Parameters
    ----------
    params_list : sequence of SystemParams
        The runs. They must share the sample periods (common time grid).
    stop_time : float
        End time [s].
    record_step : float, optional
        Recording interval [s] (default: the controller sample period).
    signals : sequence of str, optional
        Signals to keep (default all of :func:`signal_names`).
    engine : {"loop", "vectorised"}
        ``"loop"``: the single-run fast engine per run, optionally in ``processes`` worker
        processes. ``"vectorised"`` (:mod:`~gyrostab.reference.batch`): one time loop over
        numpy arrays of shape (n_runs, ...) with the blocks' laws over runs; each run is its
        single fast run bit for bit (every controller mode, both motor models, clipped
        regimes, end stops; tests/unit/test_batch.py). A step that needs a clipped regime's
        exact step or the RK4 fallback is taken run by run, for the runs that need it
        (docs/reference-model.md gives the measured costs).
    processes : int, optional
        Processes stepping the runs. ``engine="loop"``: worker processes (default 1).
        ``engine="vectorised"``: at most this many (default the machine's cores, at most 2),
        this one and forked workers, each stepping its chunks of at least 64 runs, or of one
        kind of run (thesis or rigid-body gyro) each; a batch of fewer than 10**6 run-steps
        (runs x steps) stays in this process, as it does where forking is not safe (other
        threads running here, or no ``os.fork``). Each run's bits do not depend on it.

    Returns
    -------
    BatchResult
        Arrays of shape (n_runs, n_samples).
    """
    params_list = list(params_list)
    if not params_list:
        raise ParameterError(_NAME, "params_list", params_list, "must not be empty")
    if engine == "vectorised":
        return _simulate_fast(params_list, stop_time, record_step, signals, "same_instant",
                              processes)
    if engine != "loop":
        raise ParameterError(_NAME, "engine", engine, "must be 'loop' or 'vectorised'")
    wall0 = _time.perf_counter()
    names = list(signal_names()) if signals is None else list(signals)
    for name in names:
        if name not in signal_names():
            raise ParameterError(_NAME, "signals", name, "unknown signal name")
    jobs = [(p, stop_time, record_step, tuple(names)) for p in params_list]
    if processes is not None and processes > 1:
        import concurrent.futures

        with concurrent.futures.ProcessPoolExecutor(max_workers=processes) as pool:
            parts = list(pool.map(_batch_job, jobs))
    else:
        parts = [_batch_job(job) for job in jobs]
    time_axis = parts[0][0]
    for part in parts[1:]:
        if part[0].shape != time_axis.shape:
            raise ParameterError(_NAME, "sample_period", None,
                                 "all runs of a batch need the same time grid")
    signals_out = {n: np.stack([part[1][n] for part in parts]) for n in names}
    return BatchResult(time=time_axis, signals=signals_out,
                       stats={"wall_time": _time.perf_counter() - wall0,
                              "n_runs": float(len(parts))})


def _batch_job(job: tuple[Any, float, float | None, tuple[str, ...]]
               ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    p, stop_time, record_step, names = job
    res = _simulate_fast_single(p, stop_time, record_step, "same_instant")
    return res.time, {n: res.signals[n] for n in names}
