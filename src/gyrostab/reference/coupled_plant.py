"""The composed continuous plant (ship + gyro + motor) and the integer time grid.

:class:`_Plant` couples the continuous blocks by :data:`gyrostab.wiring.CONNECTIONS` into one
ODE with the controller command held; the oracle integrates it and the fast engine uses its
right-hand side for the RK4 fallback. Times are integer multiples of :data:`TICK`.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .. import block_descriptor, wiring
from ..errors import ModelError, ParameterError
from .result import _NAME, TICK, Result, signal_names


def _block(name: str) -> Any:
    """The descriptor of block ``name`` (the registry's; typed loosely for mixed use)."""
    return block_descriptor(name)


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
#: Which block feeds each input of each block (in input order): the coupling the plant and the
#: sample events below integrate; checked against :data:`gyrostab.wiring.CONNECTIONS`.
_COUPLING: dict[str, tuple[str, ...]] = {
    "ship": ("wave", "gyro", "gyro"),
    "gyro": ("ship", "motor", "motor", "ship"),
    "motor": ("controller", "gyro"),
    "sensor": ("ship", "ship", "ship", "motor"),
    "controller": ("sensor", "sensor", "sensor"),
}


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
        #: per block, ``(source block, index in its outputs)`` of each input, in input order,
        #: from the one wiring table :data:`gyrostab.wiring.CONNECTIONS`
        self.plan = {
            name: tuple(
                (src, _block(src).output_names.index(out))
                for src, out in (wiring.source(name, inp) for inp in _block(name).input_names)
            )
            for name in ("ship", "gyro", "motor", "sensor", "controller")
        }
        # output indices of the continuous coupling, read from the plan (hot path of rhs)
        (_, self.i_roll_rate), (_, self.i_prec), (_, self.i_prec_rate), (_, self.i_roll_acc) = \
            self.plan["gyro"]
        self.i_tau_roll = self.plan["ship"][1][1]
        self.i_added_inertia = self.plan["ship"][2][1]
        self.i_tau_prec = self.plan["motor"][1][1]
        self._check_no_feedthrough()

    def initial_state(self) -> np.ndarray:
        return np.concatenate(
            [
                np.asarray(self.ship.initial_state(self.p_ship), dtype=float),
                np.asarray(self.gyro.initial_state(self.p_gyro), dtype=float),
                np.asarray(self.motor.initial_state(self.p_motor), dtype=float),
            ]
        )

    def inputs(self, block: str, outputs: Mapping[str, Any]) -> np.ndarray:
        """The input vector of ``block`` gathered from ``{source block: its outputs}``."""
        return np.array([outputs[src][i] for src, i in self.plan[block]], dtype=float)

    def _check_no_feedthrough(self) -> None:
        """Verify that the wiring table has the shape integrated here (:data:`_COUPLING`),
        that the ship and motor outputs feeding the gyro's ``roll_rate``, ``precession`` and
        ``precession_rate`` depend on states only, and that the gyro outputs feeding the ship
        and the motor do not depend on its ``roll_acc`` (which enters ``spin_torque`` only):
        the evaluation order below; else the coupling would be an algebraic loop."""
        shape = {name: tuple(src for src, _ in plan) for name, plan in self.plan.items()}
        if shape != _COUPLING:
            raise ModelError(
                f"reference: the wiring feeds the blocks from {shape}; this simulation "
                f"integrates the coupling {_COUPLING}"
            )
        x = self.initial_state() + 0.01
        xs, xg, xm = x[self.sl_ship], x[self.sl_gyro], x[self.sl_motor]
        a = self.ship.outputs(0.0, xs, np.array([0.0, 0.0, 0.0]), self.p_ship)
        b = self.ship.outputs(0.0, xs, np.array([1.0, -2.0, 0.01]), self.p_ship)
        c = self.motor.outputs(0.0, xm, np.array([0.0, 0.0]), self.p_motor)
        d = self.motor.outputs(0.0, xm, np.array([0.3, 0.7]), self.p_motor)
        outs = {"ship": (a, b), "motor": (c, d)}
        if any(outs[src][0][i] != outs[src][1][i] for src, i in self.plan["gyro"][:3]):
            raise ModelError(
                "reference: ship/motor outputs that feed the gyro depend on their inputs; the "
                "ship-gyro-motor coupling would be an algebraic loop"
            )
        u = np.array([0.3, 0.4, -0.7, 0.0])
        e = self.gyro.outputs(0.0, xg + 100.0, u, self.p_gyro)
        f = self.gyro.outputs(0.0, xg + 100.0, u + np.array([0.0, 0.0, 0.0, 5.0]), self.p_gyro)
        if any(e[i] != f[i] for i in (self.i_tau_roll, self.i_added_inertia, self.i_tau_prec)):
            raise ModelError(
                "reference: gyro torques depend on the roll acceleration; the ship-gyro "
                "coupling would be an algebraic loop"
            )

    def tau_wave(self, t: float) -> float:
        return float(self.wave.outputs(t, self.p_wave)[0])

    def evaluate(self, t: float, x: np.ndarray, rate_cmd: float
                 ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray]:
        """All continuous outputs and inputs at (t, x): instantaneous coupling.

        Returns ``(tau_wave, ship_y, gyro_y, motor_y, ship_u, gyro_u, motor_u)``.
        """
        xs, xg, xm = x[self.sl_ship], x[self.sl_gyro], x[self.sl_motor]
        tau_w = self.tau_wave(t)
        # 1) state-only outputs: motor angle/rate and ship roll rate (no feedthrough).
        motor_y0 = self.motor.outputs(t, xm, np.array([rate_cmd, 0.0]), self.p_motor)
        ship_y0 = self.ship.outputs(t, xs, np.array([tau_w, 0.0, 0.0]), self.p_ship)
        # 2) gyro torques from them (independent of roll_acc, checked at construction).
        gyro_u = np.array([ship_y0[self.i_roll_rate], motor_y0[self.i_prec],
                           motor_y0[self.i_prec_rate], 0.0])
        gyro_y = self.gyro.outputs(t, xg, gyro_u, self.p_gyro)
        # 3) inputs of ship and motor, then their complete outputs.
        ship_u = np.array([tau_w, gyro_y[self.i_tau_roll], gyro_y[self.i_added_inertia]])
        motor_u = np.array([rate_cmd, gyro_y[self.i_tau_prec]])
        ship_y = self.ship.outputs(t, xs, ship_u, self.p_ship)
        motor_y = self.motor.outputs(t, xm, motor_u, self.p_motor)
        # 4) the gyro's outputs with the roll acceleration (spin_torque)
        gyro_u[3] = ship_y[self.i_roll_acc]
        gyro_y = self.gyro.outputs(t, xg, gyro_u, self.p_gyro)
        return tau_w, ship_y, gyro_y, motor_y, ship_u, gyro_u, motor_u

    def rhs(self, t: float, x: np.ndarray, rate_cmd: float,
            tau_w: float | None = None) -> np.ndarray:
        """dx/dt of the coupled continuous system with ``rate_cmd`` held.

        Only the outputs the coupling needs are evaluated: ship.roll_rate and
        motor.precession/precession_rate (state-only, checked at construction) feed the gyro,
        whose torques are the ship's ``tau_gyro`` and the motor's ``load_torque`` and whose
        added roll inertia is the ship's ``added_inertia`` (``roll_acc`` does not enter them).
        ``tau_w`` [N·m], when given, replaces the wave block's torque at ``t``.
        """
        self.n_rhs += 1
        if self.n_rhs > self.rhs_budget:
            raise _BudgetExceededError
        xs, xg, xm = x[self.sl_ship], x[self.sl_gyro], x[self.sl_motor]
        if tau_w is None:
            tau_w = self.tau_wave(t)
        roll_rate = self.ship.outputs(t, xs, np.array([tau_w, 0.0, 0.0]),
                                      self.p_ship)[self.i_roll_rate]
        motor_y0 = self.motor.outputs(t, xm, np.array([rate_cmd, 0.0]), self.p_motor)
        gyro_u = np.array([roll_rate, motor_y0[self.i_prec], motor_y0[self.i_prec_rate], 0.0])
        gyro_y = self.gyro.outputs(t, xg, gyro_u, self.p_gyro)
        out = np.empty(self.n_states)
        out[self.sl_ship] = self.ship.derivatives(
            t, xs, np.array([tau_w, gyro_y[self.i_tau_roll], gyro_y[self.i_added_inertia]]),
            self.p_ship
        )
        out[self.sl_gyro] = self.gyro.derivatives(t, xg, gyro_u, self.p_gyro)
        out[self.sl_motor] = self.motor.derivatives(
            t, xm, np.array([rate_cmd, gyro_y[self.i_tau_prec]]), self.p_motor
        )
        return out

    def rk4(self, t0: float, t1: float, x: np.ndarray, rate_cmd: float, n: int,
            wave_foh: tuple[float, float] | None = None) -> np.ndarray:
        """Fixed-step classical RK4 from t0 to t1 with n sub-steps (fallback integrator).

        ``wave_foh = (tau_0, tau_1)`` [N·m] replaces the wave torque by the first-order hold
        between its values at t0 and t1 (what the fast engine's exact steps assume); default
        the wave block's own torque at every stage.
        """
        h = (t1 - t0) / n
        tau_0, slope = (0.0, 0.0) if wave_foh is None else (
            wave_foh[0], (wave_foh[1] - wave_foh[0]) / (t1 - t0))

        def wave(t: float) -> float | None:
            return None if wave_foh is None else tau_0 + slope * (t - t0)

        for i in range(n):
            t = t0 + i * h
            w_mid = wave(t + 0.5 * h)
            k1 = self.rhs(t, x, rate_cmd, wave(t))
            k2 = self.rhs(t + 0.5 * h, x + 0.5 * h * k1, rate_cmd, w_mid)
            k3 = self.rhs(t + 0.5 * h, x + 0.5 * h * k2, rate_cmd, w_mid)
            k4 = self.rhs(t + h, x + h * k3, rate_cmd, wave(t + h))
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x


    def rk4_floats(self, t0: float, t1: float, x: list[float], rate_cmd: float, n: int,
                   wave_foh: tuple[float, float]) -> list[float]:
        """:meth:`rk4` with ``wave_foh`` on Python floats: the same sums in the same order.

        The right-hand side is composed of the blocks' scalar laws
        (:func:`gyrostab.ship.acceleration_law`, :func:`gyrostab.gyro.output_law`,
        :func:`gyrostab.gyro.spin_rate`, :func:`gyrostab.motor.rates`; the motor's
        precession rate output ``omega / N``) in the coupling :meth:`rhs` evaluates, so the
        result equals :meth:`rk4`'s bit for bit (tests/unit/test_reference.py) at a tenth of
        its cost; the fast method's fallback.
        """
        ship = importlib.import_module("gyrostab.ship")
        gyro = importlib.import_module("gyrostab.gyro")
        motor = importlib.import_module("gyrostab.motor")
        acceleration = ship.acceleration_law(self.p_ship)
        torques = gyro.output_law(self.p_gyro)
        spin_rate, p_gyro = gyro.spin_rate, self.p_gyro
        rates, p_motor = motor.rates, self.p_motor
        gear = p_motor.gear_ratio

        def rhs(state: list[float], tau_w: float) -> list[float]:
            roll, roll_rate, spin, precession, speed, current, integral = state
            # the torques and the added roll inertia do not depend on roll_acc
            tau_roll, tau_prec, _, _, added, _ = torques(spin, roll_rate, precession,
                                                         speed / gear, 0.0)
            return [roll_rate, acceleration(roll, roll_rate, tau_w + tau_roll, added),
                    spin_rate(spin, p_gyro),
                    *rates(precession, speed, current, integral, rate_cmd, tau_prec, p_motor)]

        h = (t1 - t0) / n
        half, sixth = 0.5 * h, h / 6.0
        tau_0 = wave_foh[0]
        slope = (wave_foh[1] - wave_foh[0]) / (t1 - t0)
        for i in range(n):
            t = t0 + i * h
            w_mid = tau_0 + slope * ((t + 0.5 * h) - t0)
            k1 = rhs(x, tau_0 + slope * (t - t0))
            k2 = rhs([a + half * b for a, b in zip(x, k1, strict=True)], w_mid)
            k3 = rhs([a + half * b for a, b in zip(x, k2, strict=True)], w_mid)
            k4 = rhs([a + h * b for a, b in zip(x, k3, strict=True)],
                     tau_0 + slope * ((t + h) - t0))
            x = [a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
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

    def result(self, engine: str, stats: dict[str, float]) -> Result:
        return Result(
            time=self.time[: self.k].copy(),
            signals={n: self.data[i, : self.k].copy() for i, n in enumerate(self.names)},
            engine=engine,
            stats=stats,
        )


def _check_finite(x: np.ndarray, t: float) -> None:
    if not np.all(np.isfinite(x)):
        raise ModelError(f"reference: non-finite continuous state at t = {t:.6g} s")
