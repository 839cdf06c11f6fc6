"""The oracle: solve_ivp on the coupled continuous plant, exact zero-order-hold samples.

See :mod:`gyrostab.reference` (``engine="oracle"``) for the model and its contract.
"""

from __future__ import annotations

import math
import time as _time
from typing import Any

import numpy as np
import scipy.integrate
import scipy.linalg

from .coupled_plant import (
    TICK,
    _block,
    _BudgetExceededError,
    _check_finite,
    _Grid,
    _Plant,
    _Recorder,
)
from .result import Result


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
            u = plant.inputs("sensor", {"ship": ship_y, "motor": motor_y})
            xs = sensor.update(t, xs, u, p_sensor, rng)
            sensor_y = np.asarray(sensor.outputs(t, xs, p_sensor), dtype=float)
        if tick % grid.controller == 0:
            seen = sensor_y if discrete_chain == "same_instant" else sensor_prev
            xc = controller.update(t, xc, plant.inputs("controller", {"sensor": seen}), p_ctrl,
                                   None)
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
        if first_step is not None:
            # solve_ivp requires first_step <= t_next - t, which rounds to either side of
            # step * TICK (0.00099999999999999920 for 1 ms at t = 7 ms): clamp to this
            # interval's own length, else a step that covered the previous interval whole
            # exceeds the bound
            first_step = min(first_step, t_next - t)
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
                first_step = float(sol.t[-1] - sol.t[-2])
        else:
            # A sliding mode on a switching surface of the right-hand side stalls every
            # adaptive solver; integrate this interval with fine fixed RK4 sub-steps instead.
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
