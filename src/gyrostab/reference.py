"""Monolithic reference simulation: every block composed into one system.

This is the oracle the co-simulation is checked against and the fast path for sweeps. It
composes the six block descriptors (:mod:`gyrostab.block`) with the wiring of
docs/ARCHITECTURE.md::

    ship.tau_wave  = wave.tau_wave(t)          ship.tau_gyro = gyro.tau_roll
    gyro.roll_rate = ship.roll_rate            gyro.precession(_rate) = motor.precession(_rate)
    motor.rate_cmd = controller.rate_cmd       motor.load_torque = gyro.tau_precession
    sensor.(roll, roll_rate, roll_acc) = ship.*,   sensor.precession = motor.precession
    controller.(roll_meas, roll_rate_meas, precession_meas) = sensor.*

Two methods
-----------
``method="oracle"``
    The continuous blocks (ship, gyro, motor) form ONE state vector integrated by
    :func:`scipy.integrate.solve_ivp` (default ``Radau``, implicit: the motor's electrical
    pole near −5500 rad/s and the end-stop spring are stiff) at tight tolerance. Inside it the
    coupling ship ↔ gyro ↔ motor is instantaneous (algebraic, no delay). The discrete sensor
    and controller are exact zero-order-hold sample events: the system is integrated sample
    interval by sample interval; at each sample instant t_n = n·T the sensor samples the
    continuous outputs at t_n, then the controller samples the sensor's new outputs (same
    instant, no delay; ``discrete_chain="delayed"`` makes the controller use the sensor value
    of the previous sample instead), and ``rate_cmd`` is held until the next sample.
    Random numbers come from ONE ``numpy.random.default_rng(params.sensor.seed)`` owned by the
    sensor (three normals per sample when ``sensor.noise``), exactly as the Sensor FMU draws
    them, so noise sequences agree.
``method="fast"``
    Fixed step h = controller sample period. The continuous part is advanced with an exact
    discretisation of its linear dynamics in which the only state-dependent coefficient, the
    gyroscopic coupling κ = L·cos α (it multiplies both τ_roll = −n κ α' and the gimbal torque
    κ φ'), is frozen over the step at its predicted mid-step value and the matrix exponential
    is interpolated from a table over κ. The wave torque is treated as linear over the step
    (first-order hold, exact for a ramp). Steps on which a nonlinearity is active (motor
    voltage/current limit, precession end stop) are integrated with fine RK4 sub-steps of the
    full nonlinear right-hand side instead. Sensor and controller are the blocks' own
    ``update`` functions (single run) or an array replica of them (:func:`simulate_batch`).
    Supported: linear ship model, both motor models, every controller mode and sensor
    option. See :func:`simulate` for the measured agreement with the oracle.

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

import csv
import dataclasses
import importlib
import math
import os
import time as _time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import scipy.integrate
import scipy.linalg

from .errors import ModelError, ParameterError

__all__ = [
    "Result",
    "BatchResult",
    "simulate",
    "simulate_batch",
    "signal_names",
    "CONTINUOUS_BLOCKS",
    "DISCRETE_BLOCKS",
]

_NAME = "reference"
CONTINUOUS_BLOCKS: tuple[str, ...] = ("ship", "gyro", "motor")
DISCRETE_BLOCKS: tuple[str, ...] = ("sensor", "controller")
_ALL_BLOCKS = ("wave", "ship", "gyro", "motor", "sensor", "controller")
#: Integer time resolution [s] used to place sample and record instants exactly.
TICK = 1e-9


def _block(name: str) -> Any:
    return importlib.import_module(f"gyrostab.{name}").BLOCK


def signal_names() -> tuple[str, ...]:
    """All recorded signal names, ``"<block>.<output>"`` in signal-flow order."""
    names = []
    for name in _ALL_BLOCKS:
        names.extend(f"{name}.{out}" for out in _block(name).output_names)
    return tuple(names)


# --------------------------------------------------------------------------- results
@dataclasses.dataclass
class Result:
    """Time series of one simulation.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Recording instants [s].
    signals : dict of str to ndarray
        ``"<block>.<output>"`` → values at ``time`` (SI units).
    method : str
        ``"oracle"`` or ``"fast"``.
    stats : dict
        ``wall_time`` [s], ``n_intervals``, ``n_rhs`` (oracle) / ``n_fallback_steps`` (fast).
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    method: str = "oracle"
    stats: dict[str, float] = dataclasses.field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(
                f"{name!r} is not a recorded signal; known: {', '.join(self.signals)}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name == "time" or name in self.signals

    def __iter__(self) -> Iterator[str]:
        return iter(self.signals)

    def names(self) -> tuple[str, ...]:
        """Recorded signal names (without ``time``)."""
        return tuple(self.signals)

    def to_structured(self) -> np.ndarray:
        """The result as a numpy structured array (``time`` first), fmpy's result layout."""
        dtype = [("time", float)] + [(name, float) for name in self.signals]
        out = np.empty(self.time.size, dtype=dtype)
        out["time"] = self.time
        for name, values in self.signals.items():
            out[name] = values
        return out

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write a CSV in fmpy's layout: header ``time,<instance>.<variable>,...``."""
        names = list(self.signals)
        columns = [self.time] + [self.signals[n] for n in names]
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["time", *names])
            for row in zip(*columns, strict=True):
                writer.writerow([repr(float(v)) for v in row])


@dataclasses.dataclass
class BatchResult:
    """Time series of a batch of simulations on a common time grid.

    Attributes
    ----------
    time : ndarray, shape (n_samples,)
    signals : dict of str to ndarray, shape (n_runs, n_samples)
    stats : dict
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    stats: dict[str, float] = dataclasses.field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(
                f"{name!r} is not a recorded signal; known: {', '.join(self.signals)}"
            ) from None

    def __len__(self) -> int:
        return next(iter(self.signals.values())).shape[0] if self.signals else 0

    def run(self, index: int) -> Result:
        """Run ``index`` as a :class:`Result`."""
        return Result(
            time=self.time,
            signals={k: v[index] for k, v in self.signals.items()},
            method="fast",
            stats=dict(self.stats),
        )


# --------------------------------------------------------------------------- time grid
def _ticks(value: float, name: str, block: str = _NAME) -> int:
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(block, name, value, "must be finite and > 0")
    n = int(round(value / TICK))
    if n <= 0 or abs(n * TICK - value) > 1e-6 * value:
        raise ParameterError(block, name, value, f"must be a multiple of {TICK:g} s")
    return n


@dataclasses.dataclass(frozen=True)
class _Grid:
    """Integer-tick time grid of one simulation."""

    stop: int
    sensor: int
    controller: int
    record: int

    @property
    def step(self) -> int:
        return math.gcd(self.sensor, self.controller, self.record)


def _grid(params: Any, stop_time: float, record_step: float | None) -> _Grid:
    sensor_period = _block("sensor").sample_period(params.sensor)
    controller_period = _block("controller").sample_period(params.controller)
    stop = _ticks(stop_time, "stop_time")
    ts = _ticks(sensor_period, "sample_period", "sensor")
    tc = _ticks(controller_period, "sample_period", "controller")
    tr = _ticks(record_step if record_step is not None else controller_period, "record_step")
    return _Grid(stop=stop, sensor=ts, controller=tc, record=tr)


# --------------------------------------------------------------------------- composition
class _Plant:
    """The continuous part (ship + gyro + motor) as one ODE with held ``rate_cmd``."""

    def __init__(self, params: Any) -> None:
        self.params = params
        self.wave = _block("wave")
        self.ship = _block("ship")
        self.gyro = _block("gyro")
        self.motor = _block("motor")
        self.p_wave = params.wave
        self.p_ship = params.ship
        self.p_gyro = params.gyro
        self.p_motor = params.motor
        ns = len(self.ship.state_names)
        ng = len(self.gyro.state_names)
        nm = len(self.motor.state_names)
        self.sl_ship = slice(0, ns)
        self.sl_gyro = slice(ns, ns + ng)
        self.sl_motor = slice(ns + ng, ns + ng + nm)
        self.n_states = ns + ng + nm
        self.n_rhs = 0
        self.rhs_budget = math.inf
        self._check_no_feedthrough()

    def initial_state(self) -> np.ndarray:
        return np.concatenate(
            [
                np.asarray(self.ship.initial_state(self.p_ship), dtype=float),
                np.asarray(self.gyro.initial_state(self.p_gyro), dtype=float),
                np.asarray(self.motor.initial_state(self.p_motor), dtype=float),
            ]
        )

    def _check_no_feedthrough(self) -> None:
        """The evaluation order below needs ship.roll_rate and motor.precession(_rate) to
        depend on states only; verify it (else the wiring has an algebraic loop)."""
        x = self.initial_state() + 0.01
        xs, xm = x[self.sl_ship], x[self.sl_motor]
        a = self.ship.outputs(0.0, xs, np.array([0.0, 0.0]), self.p_ship)
        b = self.ship.outputs(0.0, xs, np.array([1.0, -2.0]), self.p_ship)
        c = self.motor.outputs(0.0, xm, np.array([0.0, 0.0]), self.p_motor)
        d = self.motor.outputs(0.0, xm, np.array([0.3, 0.7]), self.p_motor)
        if a[0] != b[0] or a[1] != b[1] or c[0] != d[0] or c[1] != d[1]:
            raise ModelError(
                "reference: ship.roll/roll_rate or motor.precession/precession_rate depend on "
                "their inputs; the ship-gyro-motor coupling would be an algebraic loop"
            )

    def tau_wave(self, t: float) -> float:
        return float(self.wave.outputs(t, self.p_wave)[0])

    def evaluate(self, t: float, x: np.ndarray, rate_cmd: float
                 ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All continuous outputs and inputs at (t, x): instantaneous coupling.

        Returns ``(tau_wave, ship_y, gyro_y, motor_y, ship_u, gyro_u, motor_u)``.
        """
        xs, xg, xm = x[self.sl_ship], x[self.sl_gyro], x[self.sl_motor]
        tau_w = self.tau_wave(t)
        # 1) state-only outputs: motor angle/rate and ship roll rate (no feedthrough).
        motor_y0 = self.motor.outputs(t, xm, np.array([rate_cmd, 0.0]), self.p_motor)
        ship_y0 = self.ship.outputs(t, xs, np.array([tau_w, 0.0]), self.p_ship)
        # 2) gyro torques from them.
        gyro_u = np.array([ship_y0[1], motor_y0[0], motor_y0[1]])
        gyro_y = self.gyro.outputs(t, xg, gyro_u, self.p_gyro)
        # 3) inputs of ship and motor, then their complete outputs.
        ship_u = np.array([tau_w, gyro_y[0]])
        motor_u = np.array([rate_cmd, gyro_y[1]])
        ship_y = self.ship.outputs(t, xs, ship_u, self.p_ship)
        motor_y = self.motor.outputs(t, xm, motor_u, self.p_motor)
        return tau_w, ship_y, gyro_y, motor_y, ship_u, gyro_u, motor_u

    def rhs(self, t: float, x: np.ndarray, rate_cmd: float) -> np.ndarray:
        """dx/dt of the coupled continuous system with ``rate_cmd`` held.

        Only the outputs the coupling needs are evaluated: ship.roll_rate and
        motor.precession/precession_rate (state-only, checked at construction) feed the gyro,
        whose torques are the ship's ``tau_gyro`` and the motor's ``load_torque``.
        """
        self.n_rhs += 1
        if self.n_rhs > self.rhs_budget:
            raise _BudgetExceededError
        xs, xg, xm = x[self.sl_ship], x[self.sl_gyro], x[self.sl_motor]
        tau_w = self.tau_wave(t)
        roll_rate = self.ship.outputs(t, xs, np.array([tau_w, 0.0]), self.p_ship)[1]
        motor_y0 = self.motor.outputs(t, xm, np.array([rate_cmd, 0.0]), self.p_motor)
        gyro_u = np.array([roll_rate, motor_y0[0], motor_y0[1]])
        gyro_y = self.gyro.outputs(t, xg, gyro_u, self.p_gyro)
        out = np.empty(self.n_states)
        out[self.sl_ship] = self.ship.derivatives(
            t, xs, np.array([tau_w, gyro_y[0]]), self.p_ship
        )
        out[self.sl_gyro] = self.gyro.derivatives(t, xg, gyro_u, self.p_gyro)
        out[self.sl_motor] = self.motor.derivatives(
            t, xm, np.array([rate_cmd, gyro_y[1]]), self.p_motor
        )
        return out

    def rk4(self, t0: float, t1: float, x: np.ndarray, rate_cmd: float, n: int) -> np.ndarray:
        """Fixed-step classical RK4 from t0 to t1 with n sub-steps (fallback integrator)."""
        h = (t1 - t0) / n
        for i in range(n):
            t = t0 + i * h
            k1 = self.rhs(t, x, rate_cmd)
            k2 = self.rhs(t + 0.5 * h, x + 0.5 * h * k1, rate_cmd)
            k3 = self.rhs(t + 0.5 * h, x + 0.5 * h * k2, rate_cmd)
            k4 = self.rhs(t + h, x + h * k3, rate_cmd)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x


class _BudgetExceededError(Exception):
    """The adaptive solver used more right-hand-side calls than allowed on one interval."""


class _Recorder:
    def __init__(self, n: int) -> None:
        self.names = signal_names()
        self.data = np.empty((len(self.names), n))
        self.time = np.empty(n)
        self.k = 0

    def record(self, t: float, tau_w: float, ship_y, gyro_y, motor_y, sensor_y, ctrl_y) -> None:
        row = np.concatenate([[tau_w], ship_y, gyro_y, motor_y, sensor_y, ctrl_y])
        self.data[:, self.k] = row
        self.time[self.k] = t
        self.k += 1

    def result(self, method: str, stats: dict[str, float]) -> Result:
        return Result(
            time=self.time[: self.k].copy(),
            signals={n: self.data[i, : self.k].copy() for i, n in enumerate(self.names)},
            method=method,
            stats=stats,
        )


def _check_finite(x: np.ndarray, t: float) -> None:
    if not np.all(np.isfinite(x)):
        raise ModelError(f"reference: non-finite continuous state at t = {t:.6g} s")


# --------------------------------------------------------------------------- simulate
def simulate(
    params: Any,
    stop_time: float,
    *,
    method: str = "oracle",
    rtol: float = 1e-10,
    atol: float = 1e-12,
    record_step: float | None = None,
    solver: str = "Radau",
    discrete_chain: str = "same_instant",
) -> Result:
    """Simulate the complete system monolithically.

    Parameters
    ----------
    params : gyrostab.parameters.SystemParams
        All six blocks' parameters.
    stop_time : float
        End time [s] (a multiple of 1 ns).
    method : {"oracle", "fast"}
        See the module docstring.
    rtol, atol : float
        ``solve_ivp`` tolerances (oracle only). The defaults (1e-10 / 1e-12; states are
        O(0.01–100) in SI) make the integration error negligible against every comparison
        made with it (tested convergence ratio, see tests/unit/test_reference.py).
    record_step : float, optional
        Recording interval [s]; default the controller's sample period. Every recording
        instant is an exact integration end point (no interpolation).
    solver : str
        ``solve_ivp`` method for the oracle (``"Radau"``, ``"BDF"``, ``"LSODA"``, ``"DOP853"``).
    discrete_chain : {"same_instant", "delayed"}
        ``"same_instant"``: at a common sample instant the controller uses the sensor output
        updated at that instant (ideal sampled-data loop). ``"delayed"``: it uses the sensor
        output held from the previous sample (what a Jacobi co-simulation step produces).

    Returns
    -------
    Result

    Raises
    ------
    ParameterError
        For a bad ``stop_time``, ``record_step``, ``method`` or sample periods.
    ModelError
        If the state becomes non-finite or the solver fails.
    """
    if method not in ("oracle", "fast"):
        raise ParameterError(_NAME, "method", method, "must be 'oracle' or 'fast'")
    if discrete_chain not in ("same_instant", "delayed"):
        raise ParameterError(
            _NAME, "discrete_chain", discrete_chain, "must be 'same_instant' or 'delayed'"
        )
    if method == "fast":
        from . import _fast

        return _fast.simulate_fast(params, stop_time, record_step=record_step,
                                   discrete_chain=discrete_chain)
    grid = _grid(params, stop_time, record_step)
    return _simulate_oracle(params, grid, rtol, atol, solver, discrete_chain)


def _simulate_oracle(params: Any, grid: _Grid, rtol: float, atol: float, solver: str,
                     discrete_chain: str, max_rhs_per_interval: int = 1500,
                     fallback_substep: float = 5e-6) -> Result:
    wall0 = _time.perf_counter()
    plant = _Plant(params)
    sensor = _block("sensor")
    controller = _block("controller")
    p_sensor, p_ctrl = params.sensor, params.controller
    rng = np.random.default_rng(p_sensor.seed)
    x = plant.initial_state()
    xs = np.asarray(sensor.initial_state(p_sensor), dtype=float)
    xc = np.asarray(controller.initial_state(p_ctrl), dtype=float)
    sensor_y = np.asarray(sensor.outputs(0.0, xs, p_sensor), dtype=float)
    rate_cmd = float(controller.outputs(0.0, xc, p_ctrl)[0])

    step = grid.step
    n_steps = grid.stop // step
    recorder = _Recorder(grid.stop // grid.record + 1)
    first_step = None
    n_intervals = 0
    n_fallback = 0
    for k in range(n_steps + 1):
        tick = k * step
        t = tick * TICK
        tau_w, ship_y, gyro_y, motor_y, *_ = plant.evaluate(t, x, rate_cmd)
        sensor_prev = sensor_y
        if tick % grid.sensor == 0:
            u = np.array([ship_y[0], ship_y[1], ship_y[2], motor_y[0]])
            xs = sensor.update(t, xs, u, p_sensor, rng)
            sensor_y = np.asarray(sensor.outputs(t, xs, p_sensor), dtype=float)
        if tick % grid.controller == 0:
            seen = sensor_y if discrete_chain == "same_instant" else sensor_prev
            xc = controller.update(t, xc, seen, p_ctrl, None)
            new_cmd = float(controller.outputs(t, xc, p_ctrl)[0])
            if new_cmd != rate_cmd:
                rate_cmd = new_cmd
                # voltage/current outputs may depend on the new command
                tau_w, ship_y, gyro_y, motor_y, *_ = plant.evaluate(t, x, rate_cmd)
        if tick % grid.record == 0:
            recorder.record(t, tau_w, ship_y, gyro_y, motor_y, sensor_y, [rate_cmd])
        if k == n_steps:
            break
        t_next = (tick + step) * TICK
        plant.rhs_budget = plant.n_rhs + max_rhs_per_interval
        try:
            sol = scipy.integrate.solve_ivp(
                plant.rhs,
                (t, t_next),
                x,
                method=solver,
                args=(rate_cmd,),
                rtol=rtol,
                atol=atol,
                first_step=first_step,
            )
            ok = sol.success
        except _BudgetExceededError:
            ok = False
        if ok:
            x = sol.y[:, -1]
            if sol.t.size >= 2:
                first_step = min(float(sol.t[-1] - sol.t[-2]), step * TICK)
        else:
            # A sliding mode on a switching surface of the right-hand side (e.g. the motor's
            # conditional anti-windup at the current limit) stalls every adaptive solver;
            # integrate this interval with fine fixed RK4 sub-steps instead.
            plant.rhs_budget = math.inf
            n_sub = max(1, int(math.ceil(step * TICK / fallback_substep - 1e-9)))
            x = plant.rk4(t, t_next, x, rate_cmd, n_sub)
            first_step = None
            n_fallback += 1
        _check_finite(x, t_next)
        n_intervals += 1
    stats = {
        "wall_time": _time.perf_counter() - wall0,
        "n_intervals": float(n_intervals),
        "n_rhs": float(plant.n_rhs),
        "n_fallback_intervals": float(n_fallback),
    }
    return recorder.result("oracle", stats)


def simulate_batch(
    params_list: Sequence[Any],
    stop_time: float,
    *,
    record_step: float | None = None,
    signals: Sequence[str] | None = None,
) -> BatchResult:
    """Fast method vectorised over a batch of parameter sets (sweeps, tuning).

    Parameters
    ----------
    params_list : sequence of SystemParams
        The runs. They must share the sensor and controller sample periods.
    stop_time : float
        End time [s].
    record_step : float, optional
        Recording interval [s] (default: the controller sample period).
    signals : sequence of str, optional
        Signals to record (default all of :func:`signal_names`).

    Returns
    -------
    BatchResult
        Arrays of shape (n_runs, n_samples).
    """
    from . import _fast

    return _fast.simulate_batch(params_list, stop_time, record_step=record_step,
                                signals=signals)

