"""The fast method, one run: exact linear steps with the gyroscopic coupling frozen per step.

See :mod:`gyrostab.reference` (``engine="fast"``) for the model and its contract.
"""

from __future__ import annotations

import importlib
import math
import time as _time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..block import column
from ..errors import ModelError, ParameterError
from ..wave.ahead import WaveAhead
from .coupled_plant import TICK, _block, _grid, _Plant
from .result import _NAME, Result, signal_names

# --------------------------------------------------------------------------- fast method
_KAPPA_POINTS = 129


class _FastRun:
    """Per-run constants and κ-tables of the exact step of the linear continuous part.

    Continuous state z = [φ, φ', α, ω, i, z_int] (ship, motor; ω motor-shaft speed, i
    current, z_int speed-error integral). With κ = L cos α frozen and inputs
    u = [rate_cmd (ZOH), τ_wave(t_n), (τ_wave(t_n+1) − τ_wave(t_n))/h (FOH slope),
    τ_held (ZOH: −C_g sin α)], ``z(t_n + h) = F(κ) @ [z, u]`` exactly, F from the matrix
    exponential of the augmented system; F is tabulated on a uniform κ grid and interpolated
    linearly. The ``"dc"`` motor's rows are its own regime matrices
    (:func:`gyrostab.motor.regime_matrices`) with the gimbal load ``κ φ' − b_g α' + τ_held``;
    :meth:`clipped_table` gives F of a clipped regime, with a last column for the constant
    input 1 (the clipped voltage's offset).
    """

    def __init__(self, p: Any, h: float) -> None:
        ship, gyro, motor = p.ship, p.gyro, p.motor
        if ship.model != "linear":
            raise ParameterError(
                _NAME, "ship.model", ship.model, "the fast method supports the linear ship only"
            )
        self.p = p
        self.h = h
        self.n = gyro.n_gyros
        self.inertia, self.damping, self.stiffness = ship.inertia, ship.damping, ship.stiffness
        self.dc = motor.model == "dc"
        self.motor_module = importlib.import_module("gyrostab.motor")
        self.j_eff = self.motor_module.effective_inertia(motor)
        self.kappa_max = max(gyro.spin_inertia * gyro.target_spin_speed, 1e-12) * 1.0000001
        # κ = s L cos α: the table spans [0, κ_max] for s = +1, [−κ_max, 0] for s = −1
        signed_max = gyro.spin_direction * self.kappa_max
        self.kappa_lo = min(0.0, signed_max)
        self._grid = np.linspace(self.kappa_lo, max(0.0, signed_max), _KAPPA_POINTS)
        self.dkappa = self._grid[1] - self._grid[0]
        self.table = np.array([self._f_matrix(k)[:, :10] for k in self._grid])  # (K, 6, 10)
        #: whether the step holds a gimbal torque (τ_held: the pendulum's, the rigid-body
        #: gyro's); without one its column of F multiplies 0 and is left out of the product
        self.holds = gyro.pendulum_stiffness != 0.0 or gyro.model == "rigid_body"
        #: the columns of u the step's product takes, in the order of :attr:`pair`:
        #: [φ, φ', ω, i, z_int, rate_cmd, τ_wave, slope] (+ τ_held). α's column of F is e_2
        #: exactly (α enters no derivative: column 2 of A is 0, so of every Taylor term and
        #: square of :func:`_expm_small`), so the step adds α to row 2 on its own
        self.columns = [0, 1, 3, 4, 5, 6, 7, 8] + ([9] if self.holds else [])
        #: rows 0-5 F(κ_i), rows 6-11 F(κ_{i+1}) − F(κ_i) of those columns (K − 1, 12, 8|9):
        #: z(t + h) = r[:6] + w r[6:] with r = pair[i] @ u[columns], plus α in row 2
        table = self.table[:, :, self.columns]
        self.pair = np.ascontiguousarray(np.concatenate([table[:-1], np.diff(table, axis=0)],
                                                        axis=1))
        self._clipped: dict[Any, np.ndarray] = {}

    def a_matrix(self, kappa: float, regime: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """``(A (6, 6), B (6, 5))`` of ``z' = A z + B [u, 1]`` in a motor regime (default the
        unsaturated one)."""
        m, g = self.p.motor, self.p.gyro
        nr = m.gear_ratio
        a = np.zeros((6, 6))
        b = np.zeros((6, 5))
        i44 = self.inertia
        a[0, 1] = 1.0
        a[1, 0] = -self.stiffness / i44
        a[1, 1] = -self.damping / i44
        a[1, 3] = -self.n * kappa / (nr * i44)  # τ_roll = −n κ α', α' = ω/N
        b[1, 1] = 1.0 / i44
        b[1, 2] = 0.0
        if self.dc:
            # motor x_m = [α, ω, i, z_int], u_m = [rate_cmd, load, 1]; load = κ φ' − b_g ω/N
            # + τ_held
            a_m, b_m = self.motor_module.regime_matrices(
                m, self.motor_module.UNSATURATED if regime is None else regime)
            a[2:, 2:] = a_m
            a[2:, 3] += b_m[:, 1] * (-g.precession_damping / nr)
            a[2:, 1] = b_m[:, 1] * kappa  # gimbal torque κ φ'
            b[2:, 0] = b_m[:, 0]
            b[2:, 3] = b_m[:, 1]
            b[2:, 4] = b_m[:, 2]
        else:
            a[2, 3] = 1.0 / nr
            a[3, 3] = -1.0 / m.time_constant
            b[3, 0] = nr * m.dc_gain / m.time_constant
        return a, b

    def _f_matrix(self, kappa: float, regime: Any = None) -> np.ndarray:
        a, b = self.a_matrix(kappa, regime)
        m = np.zeros((11, 11))
        m[:6, :6] = a
        m[:6, 6:] = b
        m[7, 8] = 1.0  # τ_wave' = slope (first-order hold)
        e = _expm_small(m * self.h)
        return np.ascontiguousarray(e[:6, :])

    def clipped_table(self, regime: Any) -> np.ndarray:
        """``[F(κ_i) | F(κ_{i+1}) − F(κ_i)]`` rows (K − 1, 12, 11) of a clipped ``"dc"``
        regime (built on first use), for ``[z, u, 1]``."""
        pair = self._clipped.get(regime)
        if pair is None:
            table = np.array([self._f_matrix(k, regime) for k in self._grid])
            pair = np.ascontiguousarray(np.concatenate([table[:-1], np.diff(table, axis=0)],
                                                       axis=1))
            self._clipped[regime] = pair
        return pair


def _expm_small(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small dense matrix by scaling and squaring with Taylor terms.

    Cheaper than ``scipy.linalg.expm`` for this size (call overhead). Scaling makes
    ‖M/2^s‖₁ ≤ 1/2, where 18 Taylor terms leave a truncation error below 0.5^19/19! ≈ 2e-23
    (relative), far under double rounding.
    """
    norm = float(np.linalg.norm(m, 1))
    s = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    a = m / (2.0**s)
    term = np.eye(m.shape[0])
    out = term.copy()
    for k in range(1, 19):
        term = term @ a / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


#: Sensor samples drawn from the generator at once (same stream as one draw per sample).
_DRAW_CHUNK = 4096
#: Fewest RK4 sub-steps of a fast-method step that falls back to the nonlinear RHS.
_FALLBACK_SUBSTEPS = 20
#: Largest |λ| h_sub of the motor's electrical pole λ = −R/L on a fallback sub-step (RK4 is
#: stable to 2.78; at 0.3 its one-step error on that mode is ~2e-5 relative).
_FALLBACK_STIFF_STEP = 0.3


def _fallback_substeps(motors: Sequence[Any], h: float) -> int:
    """RK4 sub-steps per fallback step of length ``h`` [s] for these motor parameter sets.

    At least ``_FALLBACK_SUBSTEPS``; more when a DC motor's electrical pole R/L or its end
    stop's natural frequency would make |λ| h_sub exceed ``_FALLBACK_STIFF_STEP`` (why 20:
    docs/reference-model.md).
    """
    n = _FALLBACK_SUBSTEPS
    for pm in motors:
        if pm.model == "dc" and pm.inductance > 0.0:
            n = max(n, math.ceil(h * pm.resistance / pm.inductance / _FALLBACK_STIFF_STEP))
        if pm.model == "dc" and pm.end_stops:
            n = max(n, math.ceil(h * pm.stop_frequency / _FALLBACK_STIFF_STEP))
    return n
def _clipped_step(run: _FastRun, u: list[float], i0: int, w: float, mom_mid: float,
                  inv_dkappa: float, c_g: float, limit: float,
                  held_gimbal: float = 0.0) -> list[float] | None:
    """``z(t + h)`` of a step the ``"dc"`` motor spends in one clipped regime, else None.

    ``mom_mid`` is the mid-step momentum along the gimbal's z axis, s L (``spin_direction``
    s); ``held_gimbal`` [N.m] a gimbal torque held over the step besides the pendulum's (the
    rigid-body gyro's, :func:`gyrostab.gyro.rigid_body_law`).

    ``u = [z, rate_cmd, τ_wave, slope, τ_held]`` and the κ-table position ``(i0, w)`` of the
    unsaturated step at the predicted mid-step angle. The regime at the start
    (:func:`gyrostab.motor.regime_at`, the block's own test) must be clipped and the end in the
    same regime and out of the end stops (``|α| <= limit``). The drive accelerates the gimbal
    hard here, so κ and the held pendulum torque are taken at the mean of the start and the
    predicted end angle (second order in h).
    """
    motor = run.motor_module
    pm = run.p.motor
    rate_cmd = u[6]
    regime = motor.regime_at(u[3], u[5], rate_cmd, pm)
    if regime is None or regime == motor.UNSATURATED:
        return None
    pair = run.clipped_table(regime)
    u_clipped = np.array([*u, 1.0])
    r = pair[i0].dot(u_clipped).tolist()
    alpha_mid = 0.5 * (u[2] + r[2] + w * r[8])
    q = (mom_mid * math.cos(alpha_mid) - run.kappa_lo) * inv_dkappa
    i_max = pair.shape[0] - 1
    i0 = int(q)
    i0 = 0 if i0 < 0 else (i_max if i0 > i_max else i0)
    w = q - i0
    u_clipped[9] = -c_g * math.sin(alpha_mid)
    if held_gimbal != 0.0:
        u_clipped[9] += held_gimbal
    r = pair[i0].dot(u_clipped).tolist()
    new = [r[k] + w * r[k + 6] for k in range(6)]
    if abs(new[2]) > limit or motor.regime_at(new[3], new[5], rate_cmd, pm) != regime:
        return None
    return new


def _held_law(p: Any) -> Any:
    """``held(phi, phi', alpha, omega, Omega, tau_wave) -> (roll, gimbal)`` [N.m] on floats:
    the rigid-body gyro's terms as the torques the exact step holds (roll: its roll torque
    and the added inertia as −δ φ'', since (I44 + δ) φ'' = τ ⇔ I44 φ'' = τ − δ φ''; gimbal:
    its gimbal torque), from the blocks' laws (:func:`gyrostab.gyro.rigid_body_law`) at the
    state ``(phi, phi', alpha, omega = N alpha')``.
    """
    gyro = importlib.import_module("gyrostab.gyro")
    outputs = gyro.output_law(p.gyro)
    terms = gyro.rigid_body_law(p.gyro)
    acceleration = importlib.import_module("gyrostab.ship").acceleration_law(p.ship)
    gear = p.motor.gear_ratio

    def held(phi: float, rate: float, alpha: float, omega: float, spin: float,
             tau_wave: float) -> tuple[float, float]:
        arate = omega / gear
        y = outputs(spin, rate, alpha, arate, 0.0)
        acc = acceleration(phi, rate, tau_wave + y[0], y[4])
        extra = terms(spin, rate, alpha, arate, 0.0)
        return extra[0] - y[4] * acc, extra[1]

    return held


def _rigid_clipped_step(run: _FastRun, u: list[float], i0: int, w: float, mom_mid: float,
                        inv_dkappa: float, c_g: float, limit: float,
                        start: tuple[float, float], held: Any, spin_next: float,
                        tw_next: float) -> list[float] | None:
    """:func:`_clipped_step` with the rigid-body held torques: ``start`` = (roll, gimbal) at
    the start of the step, then the mean of those and the ``held`` (:func:`_held_law`) values
    at the clipped step's end (the trapezoid of the unsaturated step). ``u[7]`` holds
    ``τ_wave`` on entry, plus the held roll torque on return."""
    tw = u[7]
    u[7] = tw + start[0]
    clipped = _clipped_step(run, u, i0, w, mom_mid, inv_dkappa, c_g, limit, start[1])
    if clipped is None:
        return None
    end_roll, end_gimbal = held(clipped[0], clipped[1], clipped[2], clipped[3], spin_next,
                                tw_next)
    u[7] = tw + 0.5 * (start[0] + end_roll)
    return _clipped_step(run, u, i0, w, mom_mid, inv_dkappa, c_g, limit,
                         0.5 * (start[1] + end_gimbal))


def _fallback_step(plant: _Plant, t: float, h: float, x: list[float], rate_cmd: float,
                   n_sub: int, tw: float, tw_next: float) -> list[float]:
    """``[phi, phi', Omega, alpha, omega, i, z]`` at ``t + h`` by RK4 on the blocks' equations.

    ``n_sub`` classical RK4 sub-steps of the composed right-hand side (:class:`_Plant`) from
    ``x`` (the same order), the command held and the wave torque held to first order between
    ``tw`` and ``tw_next`` [N·m], as the exact steps assume. ``i`` and ``z`` are 0 for the
    ``"first_order"`` motor. The one fallback of the single run and of the batch.
    """
    new = plant.rk4_floats(t, t + h, x, rate_cmd, n_sub, (tw, tw_next))
    if plant.p_motor.model != "dc":
        new[5] = new[6] = 0.0
    return new


def _simulate_fast_single(params: Any, stop_time: float, record_step: float | None,
                          discrete_chain: str) -> Result:
    """Fast method for one run: a loop over plain Python floats.

    Continuous part as in :class:`_FastRun` (exact step with κ = L cos α frozen at mid-step,
    FOH wave torque). A step that starts and ends in the same clipped regime of the
    ``"dc"`` motor (:func:`gyrostab.motor.regime_at`: held at its current or voltage limit) and
    out of the end stops is the exact step of that regime (:meth:`_FastRun.clipped_table`),
    with κ and the held pendulum torque at the mean of the start and the predicted end angle
    (the drive accelerates the gimbal hard there); stats ``n_clipped_exact_steps`` counts
    them. Any other step on which the motor's voltage window is left or the gimbal is in an
    end stop is redone with RK4 sub-steps (:func:`_fallback_substeps`) of the composed block
    right-hand side (:class:`_Plant`), i.e. the exact block equations, with the wave torque
    held to first order over the step as in the exact steps.

    The discrete blocks and the spin ramp are the blocks' own float kernels
    (:func:`gyrostab.sensor.measurement`, :func:`gyrostab.controller.command_law`,
    :func:`gyrostab.gyro.spin_after`); the wave torque is made ahead for the whole run
    (:class:`gyrostab.wave.ahead.WaveAhead`) and the sensor noise drawn in chunks of
    ``_DRAW_CHUNK`` samples (the same stream as three draws per sample); the only numpy call
    per step is one 12×8 matrix-vector product (12×9 with a held gimbal torque: the κ-table
    rows of the columns the step takes and their difference, :attr:`_FastRun.columns`). The
    continuous blocks' laws are the scalar ones (:func:`gyrostab.gyro.output_law`,
    :func:`gyrostab.ship.acceleration_law`, :func:`gyrostab.motor.window_law`,
    :func:`gyrostab.motor.regimes.voltage_at`); the batch (:mod:`.batch`) makes the same steps
    with their laws over runs.
    """
    wall0 = _time.perf_counter()
    grid = _grid(params, stop_time, record_step)
    if grid.sensor != grid.controller or grid.record % grid.controller:
        raise ParameterError(
            _NAME, "record_step", grid.record * TICK,
            "the fast method needs sensor period = controller period and a record step that "
            "is a multiple of it",
        )
    p = params
    run = _FastRun(p, grid.controller * TICK)
    plant = _Plant(p)
    controller = _block("controller")
    gyro_mod = importlib.import_module("gyrostab.gyro")
    sens_mod = importlib.import_module("gyrostab.sensor")
    spin_after = gyro_mod.spin_after
    motor = plant.motor
    h = run.h
    n_fallback_sub = _fallback_substeps([p.motor], h)
    n_steps = grid.stop // grid.controller
    every = grid.record // grid.controller
    table_pair = run.pair  # F(κ_i) and F(κ_{i+1}) − F(κ_i) of the columns the step takes
    holds = run.holds
    i_max = table_pair.shape[0] - 1
    inv_dkappa = 1.0 / run.dkappa
    ps, pg, pm, pse, pc = p.ship, p.gyro, p.motor, p.sensor, p.controller
    j_spin, c_g = pg.spin_inertia, pg.pendulum_stiffness
    limit = run.motor_module.stop_coefficients(pm)[0]  # inf without end stops
    spin_target = pg.target_spin_speed
    gear = pm.gear_ratio
    dc = run.dc
    noise = bool(pse.noise)
    sample: list[float] | None = None
    measure = sens_mod.measurement(pse)
    law = importlib.import_module("gyrostab.controller").command_law(pc)
    gyro_out = gyro_mod.output_law(pg)
    rigid = pg.model == "rigid_body"
    held_at = _held_law(p)
    direction = float(pg.spin_direction)
    kappa_lo = run.kappa_lo
    applied_voltage = run.motor_module.voltage_at
    inside_window = run.motor_module.window_law(pm)
    roll_acc_of = importlib.import_module("gyrostab.ship").acceleration_law(ps)
    sin, cos = math.sin, math.cos
    isfinite = math.isfinite
    # --- whole-run inputs
    tau_all = WaveAhead(p.wave, h, n_steps + 1).block(0, n_steps + 1).tolist()
    rng = np.random.default_rng(pse.seed)
    draws: list[list[float]] = []
    # --- states as floats
    x_ship = [float(v) for v in plant.ship.initial_state(ps)]
    x_motor = [float(v) for v in motor.initial_state(pm)]
    phi, rate = x_ship[0], x_ship[1]
    alpha, omega = x_motor[0], x_motor[1]
    current, speed_int = (x_motor[2], x_motor[3]) if dc else (0.0, 0.0)
    spin = float(plant.gyro.initial_state(pg)[0])
    xs = [float(v) for v in sens_mod.initial_state(pse)]
    s_roll, s_rate, s_prec = xs[:3]
    s_init = xs[3] > 0.5
    xc = np.asarray(controller.initial_state(pc), dtype=float)
    c_eint, c_pint, c_vrate = float(xc[1]), float(xc[2]), float(xc[3])
    rate_cmd = 0.0
    names = signal_names()
    n_rec = n_steps // every + 1
    rows: list[tuple[float, ...]] = []
    same_instant = discrete_chain == "same_instant"
    prev = (s_roll, s_rate, s_prec)
    n_fallback = 0
    n_clipped = 0
    u = np.empty(len(run.columns))  # [φ, φ', ω, i, z_int, rate_cmd, τ_wave, slope(, τ_held)]
    for k in range(n_steps + 1):
        t = k * h
        tw = tau_all[k]
        arate = omega / gear
        # the gyro block's outputs (eqs 2.37/2.38; its torques do not depend on roll_acc)
        y_gyro = gyro_out(spin, rate, alpha, arate, 0.0)
        tau_roll, mom, added = y_gyro[0], y_gyro[3], y_gyro[4]
        roll_acc = roll_acc_of(phi, rate, tw + tau_roll, added)  # the ship block's phi''
        if rigid and k % every == 0:  # spin_torque takes phi''
            y_gyro = gyro_out(spin, rate, alpha, arate, roll_acc)
        # ---- sensor sample at t (the block's own sample function)
        if not same_instant:
            prev = (s_roll, s_rate, s_prec)
        if noise:
            j = k % _DRAW_CHUNK
            if j == 0:
                draws = rng.standard_normal((min(_DRAW_CHUNK, n_steps + 1 - k), 3)).tolist()
            sample = draws[j]
        s_roll, s_rate, s_prec = measure(s_roll, s_init, phi, rate, roll_acc, alpha, sample)
        s_init = True
        if same_instant:
            m_roll, m_rate, m_prec = s_roll, s_rate, s_prec
        else:
            m_roll, m_rate, m_prec = prev
        # ---- controller sample at t (the block's own control law)
        rate_cmd, c_eint, c_pint, c_vrate = law(t, m_roll, m_rate, m_prec, c_eint, c_pint, c_vrate)
        if k % every == 0:
            tau_prec = y_gyro[1]
            if dc:  # motor.outputs: the PI voltage clipped to the window (the block's own)
                m_current = current
                m_voltage = applied_voltage(omega, speed_int, rate_cmd, pm)[1]
            else:
                my = motor.outputs(t, np.array([alpha, omega, 0.0, 0.0]),
                                   np.array([rate_cmd, tau_prec]), pm)
                m_current, m_voltage = float(my[2]), float(my[3])
            rows.append((tw, phi, rate, roll_acc, tau_roll, tau_prec, spin, mom, added,
                         y_gyro[5], alpha, arate,
                         m_current, m_voltage, s_roll, s_rate, s_prec, rate_cmd))
        if k == n_steps:
            break
        # ---- spin ramp t -> t + h (gyro.step's closed form; at the target it stays there)
        spin_next = spin if spin == spin_target else spin_after(spin, h, pg)
        # ---- exact linear step with κ frozen at mid-step
        alpha_mid = alpha + 0.5 * h * arate
        mom_mid = direction * (0.5 * j_spin * (spin + spin_next))
        q = (mom_mid * cos(alpha_mid) - kappa_lo) * inv_dkappa
        i0 = int(q)
        i0 = 0 if i0 < 0 else (i_max if i0 > i_max else i0)
        w = q - i0
        tw_next = tau_all[k + 1]
        slope = (tw_next - tw) / h
        held = -c_g * sin(alpha_mid)
        u[0] = phi
        u[1] = rate
        u[2] = omega
        u[3] = current
        u[4] = speed_int
        u[5] = rate_cmd
        u[6] = tw
        u[7] = slope
        if rigid:  # the rigid-body terms as held torques (_held_law), first at the start
            start_roll, start_gimbal = held_at(phi, rate, alpha, omega, spin, tw)
            u[6] = tw + start_roll
            held += start_gimbal
        if holds:
            u[8] = held
        r = table_pair[i0].dot(u).tolist()
        n_phi = r[0] + w * r[6]
        n_rate = r[1] + w * r[7]
        n_alpha = alpha + (r[2] + w * r[8])  # α's own column of F is e_2 (_FastRun.columns)
        n_omega = r[3] + w * r[9]
        n_current = r[4] + w * r[10]
        n_int = r[5] + w * r[11]
        if rigid:  # ... then the mean of their start and predicted end values (trapezoid)
            end_roll, end_gimbal = held_at(n_phi, n_rate, n_alpha, n_omega, spin_next,
                                           tw_next)
            u[6] = tw + 0.5 * (start_roll + end_roll)
            u[8] = held = -c_g * sin(alpha_mid) + 0.5 * (start_gimbal + end_gimbal)
            r = table_pair[i0].dot(u).tolist()
            n_phi = r[0] + w * r[6]
            n_rate = r[1] + w * r[7]
            n_alpha = alpha + (r[2] + w * r[8])
            n_omega = r[3] + w * r[9]
            n_current = r[4] + w * r[10]
            n_int = r[5] + w * r[11]
        bad = abs(alpha) > limit or abs(n_alpha) > limit
        if dc and not bad:  # the motor's voltage window at both ends of the step
            bad = not (inside_window(omega, speed_int, rate_cmd)
                       and inside_window(n_omega, n_int, rate_cmd))
        if bad and dc and abs(alpha) <= limit:
            # the motor clipped at the start: that regime's exact step if the end is in it too
            # u of the clipped regime's step: [z, rate_cmd, τ_wave, slope, τ_held]
            u_list = [phi, rate, alpha, omega, current, speed_int, rate_cmd, tw, slope, held]
            if rigid:  # the held torques at the start, then the trapezoid with its own end
                clipped = _rigid_clipped_step(
                    run, u_list, i0, w, mom_mid, inv_dkappa, c_g, limit,
                    (start_roll, start_gimbal), held_at, spin_next, tw_next)
            else:
                clipped = _clipped_step(run, u_list, i0, w, mom_mid, inv_dkappa, c_g, limit)
            if clipped is not None:
                bad = False
                n_clipped += 1
                n_phi, n_rate, n_alpha, n_omega, n_current, n_int = clipped
        if bad:
            n_fallback += 1
            n_phi, n_rate, spin_next, n_alpha, n_omega, n_current, n_int = _fallback_step(
                plant, t, h, [phi, rate, spin, alpha, omega, current, speed_int], rate_cmd,
                n_fallback_sub, tw, tw_next)
        phi, rate, alpha, omega, current, speed_int = n_phi, n_rate, n_alpha, n_omega, \
            n_current, n_int
        spin = spin_next
        if not isfinite(phi + rate + alpha + omega):
            raise ModelError(f"reference: non-finite state in the fast method at t = {t:.6g} s")
    stats = {
        "wall_time": _time.perf_counter() - wall0,
        "n_intervals": float(n_steps),
        "n_fallback_steps": float(n_fallback),
        "n_clipped_exact_steps": float(n_clipped),
    }
    data = np.array(rows, dtype=float).reshape(n_rec, len(names))
    time_axis = np.arange(n_rec) * every * h
    return Result(time=time_axis, signals={n: data[:, i].copy() for i, n in enumerate(names)},
                  engine="fast", stats=stats)


class _ProductGroup:
    """The runs of a batch whose κ-table products take the same columns (with or without
    τ_held, :attr:`_FastRun.columns`): their table rows, gathered again only when a run's
    table position changes (most steps keep it), and their ``u`` rows (contiguous, so that
    numpy's ``matmul`` of the stack gives each run the bits of the single run's ``dot``)."""

    def __init__(self, index: np.ndarray | None, runs: list[_FastRun]) -> None:
        self.index = index  # the group's runs in the batch (None: all of them)
        firsts: dict[int, _FastRun] = {}
        for run in runs:
            firsts.setdefault(id(run), run)
        slot = {key: n for n, key in enumerate(firsts)}
        pairs = [run.pair for run in firsts.values()]
        n_pair = pairs[0].shape[0]
        self.pair = np.ascontiguousarray(np.concatenate(pairs, axis=0))
        self.offset = None if len(pairs) == 1 else np.array(
            [slot[id(run)] * n_pair for run in runs], dtype=np.intp)
        self.holds = runs[0].holds
        count, n_columns = len(runs), len(runs[0].columns)
        self.u = np.zeros((count, n_columns))
        self.stack = np.zeros((n_columns, count))
        self.position = np.full(count, -1, dtype=np.intp)
        self.rows = np.empty((count, 12, n_columns))
        self.product = np.empty((count, 12, 1))

    def product_of(self, state: np.ndarray, rate_cmd: np.ndarray, tw: np.ndarray,
                   slope: np.ndarray, held: np.ndarray | None, i0: np.ndarray) -> np.ndarray:
        """``pair[i0] @ u`` (group's runs, 12) of the step from ``state`` (6, runs).

        ``u = [φ, φ', ω, i, z_int, rate_cmd, τ, slope(, τ_held)]``; ``tw`` the held roll
        torque τ (the wave's, plus the rigid-body gyro's), ``held`` τ_held (runs,).
        """
        sel = self.index
        stack = self.stack  # u as rows, written contiguously, then transposed once
        if sel is None:
            stack[0:2] = state[0:2]
            stack[2:5] = state[3:6]
            stack[5] = rate_cmd
            stack[6] = tw
            stack[7] = slope
            if self.holds and held is not None:
                stack[8] = held
        else:
            stack[0:2] = state[0:2, sel]
            stack[2:5] = state[3:6, sel]
            stack[5] = rate_cmd[sel]
            stack[6] = tw[sel]
            stack[7] = slope[sel]
            if self.holds and held is not None:
                stack[8] = held[sel]
            i0 = i0[sel]
        u = self.u
        u[:] = stack.T
        rows = i0 if self.offset is None else self.offset + i0
        moved = (rows != self.position).nonzero()[0]
        if moved.size:
            self.rows[moved] = self.pair[rows[moved]]
            self.position[moved] = rows[moved]
        np.matmul(self.rows, u[:, :, None], out=self.product)
        return self.product[:, :, 0]


class _StepOverRuns:
    """The exact step of :func:`_simulate_fast_single` over a batch of runs (arrays (runs,)).

    The same arithmetic as the single run, run by run: the predicted mid-step angle, κ's
    position in its run's table, one batched matrix product of the κ-table rows per group of
    runs taking the same columns (:class:`_ProductGroup`; numpy's ``matmul`` of a stack gives
    each run the bits of the single run's ``dot``), α added to row 2 on its own, the test for
    a step the exact discretisation does not cover (end-stop contact at either end, the
    ``"dc"`` motor's voltage window left at either end: :func:`gyrostab.motor.window_over_runs`)
    and, run by run, the clipped regime's exact step (:func:`_clipped_step`) and the RK4
    fallback (:func:`_fallback_step`). Runs with the rigid-body gyro hold its terms as the
    single run does (:meth:`held`, the trapezoid of two :meth:`advance` calls,
    :func:`_rigid_clipped_step`).

    Parameters
    ----------
    params : list of SystemParams
        The runs.
    runs : list of _FastRun
        Their κ-tables (runs sharing one object share its table).
    h : float
        Step [s].
    """

    def __init__(self, params: list[Any], runs: list[_FastRun], h: float) -> None:
        motor = importlib.import_module("gyrostab.motor")
        self.params = params
        self.runs = runs
        self.h = h
        count = len(runs)
        holds = np.array([run.holds for run in runs])
        if holds.all() or not holds.any():
            self.groups = [_ProductGroup(None, runs)]
        else:
            self.groups = [_ProductGroup(index, [runs[k] for k in index.tolist()])
                           for index in (np.flatnonzero(holds), np.flatnonzero(~holds))]
        self.any_holds = bool(holds.any())
        self.i_max = runs[0].pair.shape[0] - 1
        self.inv_dkappa = column([1.0 / run.dkappa for run in runs])
        self.gear = column([p.motor.gear_ratio for p in params])
        self.pendulum = column([-p.gyro.pendulum_stiffness for p in params])
        self.stop_angle = [motor.stop_coefficients(p.motor)[0] for p in params]
        self.limit = column(self.stop_angle)
        self.dc = np.array([run.dc for run in runs])
        self.any_dc, self.all_dc = bool(self.dc.any()), bool(self.dc.all())
        self.inside_window = motor.window_over_runs([p.motor for p in params])
        self.n_sub = [_fallback_substeps([p.motor], h) for p in params]
        self._plants: dict[int, _Plant] = {}
        self.kappa_lo = column([run.kappa_lo for run in runs])
        self.rigid = np.array([p.gyro.model == "rigid_body" for p in params])
        self.any_rigid = bool(self.rigid.any())
        if self.any_rigid:
            gyro = importlib.import_module("gyrostab.gyro")
            ship = importlib.import_module("gyrostab.ship")
            self._outputs = gyro.outputs_over_runs([p.gyro for p in params])
            self._terms = gyro.rigid_body_over_runs([p.gyro for p in params])
            self._acceleration = ship.acceleration_over_runs([p.ship for p in params])
        self._held_laws: dict[int, Any] = {}
        self._r = np.empty((count, 12))
        self.alpha_mid = np.zeros(count)  # of the last advance
        self.held_now = np.zeros(count)  # τ_held of the last advance

    def advance(self, state: np.ndarray, rate_cmd: np.ndarray, tw: np.ndarray,
                slope: np.ndarray, mom_mid: Any, out: np.ndarray,
                held_gimbal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The exact step from ``state`` (6, runs) into ``out`` (6, runs); returns ``(i0, w)``.

        ``tw``, ``slope`` (runs,): the roll torque held over the step (the wave's at its
        start, plus the rigid-body gyro's held roll torque) and the wave's first-order slope
        [N.m, N.m/s]; ``mom_mid`` s L at mid-step (``spin_direction`` s); ``held_gimbal`` a
        gimbal torque held besides the pendulum's (the rigid-body gyro's). τ_held of the step
        is kept in :attr:`held_now`, the mid-step angle in :attr:`alpha_mid`.
        """
        self.alpha_mid = alpha_mid = state[2] + (0.5 * self.h) * (state[3] / self.gear)
        q = (mom_mid * np.cos(alpha_mid) - self.kappa_lo) * self.inv_dkappa
        i0 = q.astype(np.intp)
        np.minimum(np.maximum(i0, 0, out=i0), self.i_max, out=i0)
        w = q - i0
        held = None
        if self.any_holds:
            held = self.pendulum * np.sin(alpha_mid)
            if held_gimbal is not None:
                held = held + held_gimbal
            self.held_now = held
        if len(self.groups) == 1:
            r = self.groups[0].product_of(state, rate_cmd, tw, slope, held, i0)
        else:
            r = self._r
            for group in self.groups:
                r[group.index] = group.product_of(state, rate_cmd, tw, slope, held, i0)
        np.multiply(r[:, 6:].T, w, out=out)
        out += r[:, :6].T  # r[:6] + w r[6:], written as rows (6, runs)
        out[2] += state[2]  # α + (r[2] + w r[8]): α's own column of F is e_2
        return i0, w

    def contact(self, alpha: np.ndarray) -> np.ndarray:
        """Runs whose gimbal is in an end stop (``|α| > motor.stop_angle``; none without
        end stops)."""
        return np.abs(alpha) > self.limit

    def uncovered(self, states: np.ndarray, rate_cmd: np.ndarray, contact_now: np.ndarray,
                  contact_next: np.ndarray) -> np.ndarray:
        """Runs whose step the exact linear discretisation does not cover (see the class).

        ``states`` (2, 6, runs) holds the states at both ends of the step (either order).
        """
        bad = contact_now | contact_next
        if self.any_dc:
            inside = self.inside_window(states[:, 3], states[:, 5], rate_cmd)
            outside = ~(inside[0] & inside[1])
            bad |= outside if self.all_dc else self.dc & outside
        return bad

    def held(self, phi: np.ndarray, rate: np.ndarray, alpha: np.ndarray, omega: np.ndarray,
             spin: Any, tau_wave: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`_held_law` over the runs: (roll, gimbal) held torques, 0 for the runs with
        the thesis's gyro model."""
        arate = omega / self.gear
        y = self._outputs(spin, rate, alpha, arate, 0.0)
        acc = self._acceleration(phi, rate, tau_wave + y[0], y[4])
        extra = self._terms(spin, rate, alpha, arate, 0.0)
        return (np.where(self.rigid, extra[0] - y[4] * acc, 0.0),
                np.where(self.rigid, extra[1], 0.0))

    def clipped(self, k: int, state: np.ndarray, rate_cmd: float, tw: float, slope: float,
                i0: np.ndarray, w: np.ndarray, mom_mid: Any, alpha_free: bool,
                rigid: tuple[float, float, float, float] | None = None) -> list[float] | None:
        """:func:`_clipped_step` of run ``k`` from ``state`` (6, runs) after :meth:`advance`
        (None if it is not one clipped regime); ``tw`` the wave torque at the step's start.
        A rigid-body run's :func:`_rigid_clipped_step` with ``rigid`` = (held roll and gimbal
        torques at the start, Ω and τ_wave at the end)."""
        if not (self.dc[k] and alpha_free):
            return None
        p = self.params[k]
        held = float(self.held_now[k]) if self.any_holds else 0.0
        args = (self.runs[k], [*state[:, k].tolist(), rate_cmd, tw, slope, held], int(i0[k]),
                float(w[k]), float(mom_mid if np.ndim(mom_mid) == 0 else mom_mid[k]),
                float(self.inv_dkappa if np.ndim(self.inv_dkappa) == 0 else self.inv_dkappa[k]),
                p.gyro.pendulum_stiffness, self.stop_angle[k])
        if rigid is None or not self.rigid[k]:
            return _clipped_step(*args)
        start_roll, start_gimbal, spin_next, tw_next = rigid
        held_law = self._held_laws.get(k)
        if held_law is None:
            held_law = self._held_laws[k] = _held_law(p)
        return _rigid_clipped_step(*args, (start_roll, start_gimbal), held_law, spin_next,
                                   tw_next)

    def fallback(self, k: int, t: float, x: list[float], rate_cmd: float, tw: float,
                 tw_next: float) -> list[float]:
        """:func:`_fallback_step` of run ``k`` (its own sub-step count and plant)."""
        plant = self._plants.get(k)
        if plant is None:
            plant = self._plants[k] = _Plant(self.params[k])
        return _fallback_step(plant, t, self.h, x, rate_cmd, self.n_sub[k], tw, tw_next)
