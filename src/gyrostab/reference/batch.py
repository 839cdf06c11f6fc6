"""The fast method vectorised over a batch of parameter sets (numpy arrays of shape (runs, ...)).

See :func:`gyrostab.reference.simulate_batch` (``engine="vectorised"``).
"""

from __future__ import annotations

import importlib
import time as _time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ModelError, ParameterError
from .coupled_plant import TICK, _grid
from .fast import _DRAW_CHUNK, _clipped_step, _fallback_substeps, _FastRun, _wave_on_grid
from .result import _NAME, BatchResult, signal_names


def _spin_trajectory(p_gyro: Any, h: float, n_steps: int) -> list[float]:
    """Flywheel speed Ω(k h) [rad/s] of the spin-up ramp until it equals the target exactly.

    The ramp does not depend on the other states, so a batch computes it once per distinct
    gyro parameter set before the time loop. Returns Ω at k = 0, 1, … up to (excluding) the
    first step at which Ω == ``target_spin_speed`` (from then on Ω stays at the target: the
    exponential approach of :func:`gyrostab.gyro.step` underflows to exactly 0 within ~750
    steps of 1 ms). Each step is :func:`gyrostab.gyro.spin_after`.
    """
    gyro_mod = importlib.import_module("gyrostab.gyro")
    target = p_gyro.target_spin_speed
    speed = float(gyro_mod.initial_state(p_gyro)[0])
    out: list[float] = []
    for _ in range(n_steps + 1):
        if speed == target:
            break
        out.append(speed)
        speed = gyro_mod.spin_after(speed, h, p_gyro)
    return out


def _simulate_fast(params_list: list[Any], stop_time: float, record_step: float | None,
                   signals: Sequence[str] | None, discrete_chain: str) -> BatchResult:
    wall0 = _time.perf_counter()
    if not params_list:
        raise ParameterError(_NAME, "params_list", params_list, "must not be empty")
    gyro_mod = importlib.import_module("gyrostab.gyro")
    sens_mod = importlib.import_module("gyrostab.sensor")
    ctrl_mod = importlib.import_module("gyrostab.controller")
    mot_mod = importlib.import_module("gyrostab.motor")
    grids = [_grid(p, stop_time, record_step) for p in params_list]
    g0 = grids[0]
    for gi in grids:
        if gi != g0:
            raise ParameterError(
                _NAME, "sample_period", None, "all runs of a batch need the same sample periods"
            )
    if g0.sensor != g0.controller:
        raise ParameterError(
            _NAME, "sensor.sample_period", g0.sensor * TICK,
            "the fast method needs equal sensor and controller sample periods",
        )
    if g0.record % g0.controller:
        raise ParameterError(_NAME, "record_step", g0.record * TICK,
                             "must be a multiple of the controller sample period (fast method)")
    for p in params_list:
        if p.controller.mode not in ("lqr", "pvpi", "body_state", "off"):
            raise ParameterError(
                _NAME, "controller.mode", p.controller.mode,
                "the fast method supports lqr, pvpi, body_state and off",
            )
    h = g0.controller * TICK
    n_fallback_sub = _fallback_substeps([p.motor for p in params_list], h)
    n_steps = g0.stop // g0.controller
    every = g0.record // g0.controller
    # Runs that share the continuous-part parameters share one κ-table (a sweep over
    # controller gains builds it once instead of n_runs times; 129 matrix exponentials each).
    table_cache: dict[str, _FastRun] = {}
    runs = []
    for p in params_list:
        key = repr((p.ship, p.gyro, p.motor))
        if key not in table_cache:
            table_cache[key] = _FastRun(p, h)
        runs.append(table_cache[key])
    R = len(runs)

    def col(getter: Any) -> np.ndarray:
        return np.array([float(getter(p)) for p in params_list])

    # --- per-run constants as arrays
    inertia = col(lambda p: p.ship.inertia)
    damping = col(lambda p: p.ship.damping)
    stiffness = col(lambda p: p.ship.stiffness)
    n_gyro = col(lambda p: p.gyro.n_gyros)
    j_spin = col(lambda p: p.gyro.spin_inertia)
    spin_target = col(lambda p: p.gyro.target_spin_speed)
    c_g = col(lambda p: p.gyro.pendulum_stiffness)
    b_g = col(lambda p: p.gyro.precession_damping)
    limit = col(lambda p: p.gyro.precession_limit)
    gear = col(lambda p: p.motor.gear_ratio)
    eta = col(lambda p: p.motor.gear_efficiency)
    dc = np.array([r.dc for r in runs])
    j_eff = np.array([r.j_eff for r in runs])
    kt_m = col(lambda p: p.motor.torque_constant)
    kb_m = col(lambda p: p.motor.back_emf_constant)
    res = col(lambda p: p.motor.resistance)
    ind = col(lambda p: p.motor.inductance)
    visc = col(lambda p: p.motor.viscous_friction)
    skp = col(lambda p: p.motor.speed_kp)
    ski = col(lambda p: p.motor.speed_ki)
    g_track = col(lambda p: mot_mod.tracking_gain(p.motor))  # back-calculation anti-windup
    vmax = col(lambda p: p.motor.voltage_limit)
    imax = col(lambda p: p.motor.current_limit)
    tau_m = col(lambda p: p.motor.time_constant)
    kdc = col(lambda p: p.motor.dc_gain)
    tables = np.stack([r.table for r in runs])  # (R, K, 6, 10)
    dkappa = np.array([r.dkappa for r in runs])
    n_kappa = tables.shape[1]
    ridx = np.arange(R)

    # --- wave on the whole grid (exact values at the step ends; FOH in between)
    wave_cache: dict[str, np.ndarray] = {}
    for p in params_list:
        if repr(p.wave) not in wave_cache:
            wave_cache[repr(p.wave)] = _wave_on_grid(p.wave, n_steps + 1, h)
    tau_w_all = np.ascontiguousarray(np.stack(
        [wave_cache[repr(p.wave)] for p in params_list], axis=1))  # (n_steps + 1, R)

    # --- sensor: the block's own law vectorised over the runs (sensor.measurement_over_runs)
    s_noise = np.array([bool(p.sensor.noise) for p in params_list])
    rngs = [np.random.default_rng(p.sensor.seed) for p in params_list]
    measure = sens_mod.measurement_over_runs([p.sensor for p in params_list])

    # --- controller constants
    mode = [p.controller.mode for p in params_list]
    is_lqr = np.array([m == "lqr" for m in mode])
    is_pvpi = np.array([m == "pvpi" for m in mode])
    is_off = np.array([m == "off" for m in mode])
    gains = np.array([ctrl_mod.state_feedback_gain(p.controller) if m == "lqr" else (0, 0, 0)
                      for p, m in zip(params_list, mode, strict=True)], dtype=float)
    c_en = col(lambda p: p.controller.enable_time)
    c_ramp = col(lambda p: p.controller.ramp_time)
    kp, kv, ktt, ki, ke, kei = (col(lambda p, n=n: getattr(p.controller, n))
                                for n in ("kp", "kv", "kt", "ki", "ke", "kei"))
    k_body = col(lambda p: p.controller.k_body)
    c_lim = col(lambda p: p.controller.precession_limit)
    rate_lim = col(lambda p: p.controller.rate_limit)
    int_lim = col(lambda p: p.controller.integrator_limit)
    c_dt = col(lambda p: p.controller.sample_period)

    def clamp_int(v: np.ndarray, gain: np.ndarray) -> np.ndarray:
        bound = np.where(gain != 0.0, int_lim / np.where(gain != 0, np.abs(gain), 1.0), np.inf)
        return np.clip(v, -bound, bound)

    # --- states
    z = np.zeros((R, 6))
    z[:, 0] = col(lambda p: p.ship.initial_roll)
    z[:, 1] = col(lambda p: p.ship.initial_roll_rate)
    z[:, 2] = col(lambda p: p.motor.initial_precession)
    # spin-up ramp per distinct gyro parameter set (exogenous: independent of the states)
    spin_lists: dict[str, list[float]] = {}
    for p in params_list:
        if repr(p.gyro) not in spin_lists:
            spin_lists[repr(p.gyro)] = _spin_trajectory(p.gyro, h, n_steps)
    n_ramp = max(len(v) for v in spin_lists.values())
    spin_rows: Any
    if len(spin_lists) == 1:  # plain floats broadcast cheaper than arrays
        spin_rows = next(iter(spin_lists.values()))
        spin_final: Any = float(spin_target[0])
    else:
        spin_rows = np.empty((n_ramp, R))
        for r, p in enumerate(params_list):
            traj = spin_lists[repr(p.gyro)]
            spin_rows[:len(traj), r] = traj
            spin_rows[len(traj):, r] = spin_target[r]
        spin_final = spin_target
    spin = spin_rows[0] if n_ramp > 0 else spin_final
    sens_state = np.zeros((R, 3))
    c_rate = np.zeros(R)
    c_eint = np.zeros(R)
    c_pint = np.zeros(R)

    names = list(signal_names()) if signals is None else list(signals)
    known = set(signal_names())
    for name in names:
        if name not in known:
            raise ParameterError(_NAME, "signals", name, "unknown signal name")
    n_rec = n_steps // every + 1
    rec = {name: np.empty((R, n_rec)) for name in names}
    rec_time = np.arange(n_rec) * every * h
    n_fallback = 0
    n_clipped = 0
    ramp_fade = float(gyro_mod.STOP_DAMPING_RAMP)
    stop_k = col(lambda p: p.gyro.stop_stiffness)
    stop_c = col(lambda p: p.gyro.stop_damping)

    def voltage(zz: np.ndarray, cmd: np.ndarray) -> tuple[np.ndarray, ...]:
        v_star = skp * (gear * cmd - zz[:, 3]) + ski * zz[:, 5]
        emf = kb_m * zz[:, 3]
        lo = np.maximum(emf - res * imax, -vmax)
        hi = np.minimum(emf + res * imax, vmax)
        return v_star, np.clip(v_star, lo, hi), lo, hi

    def stop_torque(alpha: np.ndarray, rate: np.ndarray) -> np.ndarray:
        pen = np.abs(alpha) - limit
        side = np.where(alpha > 0.0, 1.0, -1.0)
        fade = np.minimum(1.0, np.maximum(pen, 0.0) / ramp_fade)
        force = np.maximum(0.0, stop_k * pen + stop_c * fade * side * rate)
        return np.where(pen > 0.0, -side * force, 0.0)

    def nonlinear_rhs(zz: np.ndarray, mom: np.ndarray, cmd: np.ndarray, tw: np.ndarray
                      ) -> np.ndarray:
        alpha, omega = zz[:, 2], zz[:, 3]
        arate = omega / gear
        cosa = np.cos(alpha)
        d = np.empty_like(zz)
        d[:, 0] = zz[:, 1]
        d[:, 1] = (tw - n_gyro * mom * arate * cosa - damping * zz[:, 1]
                   - stiffness * zz[:, 0]) / inertia
        d[:, 2] = arate
        load = mom * zz[:, 1] * cosa - c_g * np.sin(alpha) - b_g * arate + stop_torque(
            alpha, arate)
        v_star, v, lo, hi = voltage(zz, cmd)
        err = gear * cmd - omega
        d_dc1 = (kt_m * zz[:, 4] - visc * omega + load / (gear * eta)) / j_eff
        d[:, 3] = np.where(dc, d_dc1, (gear * kdc * cmd - omega) / tau_m)
        d[:, 4] = np.where(dc, (v - res * zz[:, 4] - kb_m * omega) / ind, 0.0)
        d[:, 5] = np.where(dc, err + (v - v_star) * g_track, 0.0)
        return d

    state_only = {"ship.roll": 0, "ship.roll_rate": 1, "motor.precession": 2}
    direct_only = all(n in state_only for n in names)

    def record(k: int, tw: np.ndarray) -> None:
        if direct_only:  # only state columns requested: skip the derived outputs
            for name in names:
                rec[name][:, k] = z[:, state_only[name]]
            return
        mom = j_spin * spin
        alpha, arate = z[:, 2], z[:, 3] / gear
        cosa = np.cos(alpha)
        tau_roll = -n_gyro * mom * arate * cosa
        tau_prec = (mom * z[:, 1] * cosa - c_g * np.sin(alpha) - b_g * arate
                    + stop_torque(alpha, arate))
        roll_acc = (tw + tau_roll - damping * z[:, 1] - stiffness * z[:, 0]) / inertia
        current: np.ndarray | None
        volt: np.ndarray | None
        if any(n.startswith("motor.") for n in names):
            _, v, _, _ = voltage(z, c_rate)
            accel_fo = (gear * kdc * c_rate - z[:, 3]) / tau_m
            cur_fo = (j_eff * accel_fo + visc * z[:, 3] - tau_prec / (gear * eta)) / kt_m
            current = np.where(dc, z[:, 4], cur_fo)
            volt = np.where(dc, v, res * cur_fo + kb_m * z[:, 3])
        else:
            current = volt = None
        values = {
            "wave.tau_wave": tw, "ship.roll": z[:, 0], "ship.roll_rate": z[:, 1],
            "ship.roll_acc": roll_acc, "gyro.tau_roll": tau_roll,
            "gyro.tau_precession": tau_prec, "gyro.spin_speed": spin,
            "gyro.angular_momentum": mom, "motor.precession": alpha,
            "motor.precession_rate": arate, "motor.current": current, "motor.voltage": volt,
            "sensor.roll_meas": sens_state[:, 0], "sensor.roll_rate_meas": sens_state[:, 1],
            "sensor.precession_meas": sens_state[:, 2], "controller.rate_cmd": c_rate,
        }
        for name in names:
            rec[name][:, k] = values[name]

    # Per-step work is a fixed list of ufunc calls on length-R arrays (no loop over runs):
    # the wave is precomputed (tau_w_all, shape (n_steps + 1, R)), the noise is drawn in
    # chunks into an array of shape (chunk, 3, R), the κ-table pair (F_i, F_{i+1} − F_i) of
    # every run is gathered with one flat index and applied with one batched matmul.
    chunk = _DRAW_CHUNK
    any_noise = bool(np.any(s_noise))
    draws = np.zeros((0, 3, R))
    same_instant = discrete_chain == "same_instant"
    any_pvpi, any_lqr = bool(np.any(is_pvpi)), bool(np.any(is_lqr))
    any_off_mode = bool(np.any(is_off))
    all_off = bool(np.all(is_off))
    all_lqr = bool(np.all(is_lqr))
    all_on = any_off_mode  # some run never becomes active: keep the mask to the end
    c_en_min, c_en_max = float(np.min(c_en)), float(np.max(c_en))
    ramp_end = float(np.max(c_en + c_ramp))
    zeros = np.zeros(R)
    any_ramp = bool(np.any(c_ramp > 0.0))
    c_ramp_safe = np.where(c_ramp > 0.0, c_ramp, 1.0)
    eint_bound = np.where(ki != 0.0, int_lim / np.where(ki != 0, np.abs(ki), 1.0), np.inf)
    pint_bound = np.where(kei != 0.0, int_lim / np.where(kei != 0, np.abs(kei), 1.0), np.inf)
    k_cmd_body = np.where(is_lqr | is_pvpi, 0.0, k_body)
    g1, g2, g3 = gains[:, 0].copy(), gains[:, 1].copy(), gains[:, 2].copy()
    any_dc = bool(np.any(dc))
    all_dc = bool(np.all(dc))
    reserve = res * imax
    inv_dkappa = 1.0 / dkappa
    pair = np.concatenate([tables[:, :-1], np.diff(tables, axis=1)], axis=2)
    pair = np.ascontiguousarray(pair.reshape(R * (n_kappa - 1), 12, 10))
    row0 = ridx * (n_kappa - 1)
    q_hi = n_kappa - 1 - 1e-9
    u_all = np.zeros((R, 10))
    any_pendulum = bool(np.any(c_g != 0.0))
    half_h = 0.5 * h
    contact_now = np.abs(z[:, 2]) > limit
    for step_k in range(n_steps + 1):
        t = step_k * h
        tw = tau_w_all[step_k]
        if step_k <= n_ramp:  # spin-dependent factors; constant once the ramp has settled
            spin = spin_rows[step_k] if step_k < n_ramp else spin_final
            spin_next = spin_rows[step_k + 1] if step_k + 1 < n_ramp else spin_final
            mom = j_spin * spin
            n_mom = n_gyro * mom
            mom_mid = 0.5 * j_spin * (spin + spin_next)
            kappa_scale = mom_mid * inv_dkappa
        # ---- sensor sample at t (continuous outputs at t; the block's eq 4.2 and encoder)
        alpha, rate = z[:, 2], z[:, 1]
        arate = z[:, 3] / gear
        cosa = np.cos(alpha)
        roll_acc = (tw - n_mom * arate * cosa - damping * rate
                    - stiffness * z[:, 0]) / inertia
        sample = None
        if any_noise:
            j = step_k % chunk
            if j == 0:
                m = min(chunk, n_steps + 1 - step_k)
                draws = np.zeros((m, 3, R))
                for r in range(R):  # once per chunk: each run's own generator stream
                    if s_noise[r]:
                        draws[:, :, r] = rngs[r].standard_normal((m, 3))
            sample = draws[j]
        if not same_instant:
            prev_sens = sens_state.copy()
        sens_state[:, 0], sens_state[:, 1], sens_state[:, 2] = measure(
            sens_state[:, 0], step_k > 0, z[:, 0], rate, roll_acc, alpha, sample)
        seen = sens_state if same_instant else prev_sens
        m_roll, m_rate, m_prec = seen[:, 0], seen[:, 1], seen[:, 2]
        # ---- controller sample at t (controller.update)
        if t < c_en_min or all_off:  # every run still off: rate_cmd = 0, integrators kept
            c_rate = zeros
        else:
            if all_on or t < c_en_max:
                active = t >= c_en
                if any_off_mode:
                    active &= ~is_off
            else:
                active = None  # every run active from here on
            if all_lqr:
                cmd = -(g1 * m_roll + g2 * m_rate + g3 * m_prec)
            else:
                cmd = k_cmd_body * m_rate
                if any_lqr:
                    cmd = np.where(is_lqr, -(g1 * m_roll + g2 * m_rate + g3 * m_prec), cmd)
            if any_pvpi:
                err = kp * m_roll + kv * m_rate
                cmd_pv = ktt * err + ki * c_eint - ke * m_prec - kei * c_pint
                upd = is_pvpi if active is None else active & is_pvpi
                c_eint = np.where(upd, np.minimum(np.maximum(c_eint + c_dt * err, -eint_bound),
                                                  eint_bound), c_eint)
                c_pint = np.where(upd, np.minimum(np.maximum(c_pint + c_dt * m_prec,
                                                             -pint_bound), pint_bound), c_pint)
                cmd = np.where(is_pvpi, cmd_pv, cmd)
            if any_ramp and t < ramp_end:
                cmd = cmd * np.where(c_ramp > 0.0,
                                     np.minimum(np.maximum((t - c_en) / c_ramp_safe, 0.0), 1.0),
                                     1.0)
            cut = ((m_prec >= c_lim) & (cmd > 0.0)) | ((m_prec <= -c_lim) & (cmd < 0.0))
            cmd = np.minimum(np.maximum(np.where(cut, 0.0, cmd), -rate_lim), rate_lim)
            c_rate = cmd if active is None else np.where(active, cmd, 0.0)
        if step_k % every == 0:
            record(step_k // every, tw)
        if step_k == n_steps:
            break
        # ---- continuous step t -> t + h
        alpha_mid = alpha + half_h * arate
        q = np.minimum(np.maximum(kappa_scale * np.cos(alpha_mid), 0.0), q_hi)
        i0 = q.astype(np.intp)
        w = q - i0
        tw_next = tau_w_all[step_k + 1]
        u_all[:, :6] = z
        u_all[:, 6] = c_rate
        u_all[:, 7] = tw
        u_all[:, 8] = (tw_next - tw) / h
        if any_pendulum:  # held pendulum torque −C_g sin α (a zero column otherwise)
            u_all[:, 9] = -c_g * np.sin(alpha_mid)
        r_pair = np.matmul(pair[row0 + i0], u_all[:, :, None])[:, :, 0]
        z_new = r_pair[:, :6] + w[:, None] * r_pair[:, 6:]
        # ---- nonlinear events on this step: redo with fine RK4 on the full RHS
        contact_next = np.abs(z_new[:, 2]) > limit
        bad = contact_next if contact_now is None else contact_now | contact_next
        if any_dc:  # motor.voltage_at's window |v* − K_b ω| ≤ R i_max, |v*| ≤ v_max, both ends
            target = gear * c_rate
            for zz in (z, z_new):
                omega_z = zz[:, 3]
                emf = kb_m * omega_z
                v_star = skp * (target - omega_z) + ski * zz[:, 5]
                out = (np.abs(v_star - emf) > reserve) | (np.abs(v_star) > vmax)
                bad = bad | (out if all_dc else dc & out)
        needs_fallback = bool(bad.any())
        if needs_fallback and any_dc:  # a motor held in one clipped regime: its exact step
            for run_k in np.flatnonzero(bad & dc).tolist():
                if abs(z[run_k, 2]) > limit[run_k]:
                    continue
                clipped = _clipped_step(
                    runs[run_k], u_all[run_k].tolist(), int(i0[run_k]), float(w[run_k]),
                    float(mom_mid[run_k]), float(inv_dkappa[run_k]), float(c_g[run_k]),
                    float(limit[run_k]))
                if clipped is not None:
                    z_new[run_k] = clipped
                    bad[run_k] = contact_next[run_k] = False
                    n_clipped += 1
            needs_fallback = bool(bad.any())
        if needs_fallback:
            n_fallback += 1
            n_sub = n_fallback_sub
            hs = h / n_sub
            zz = z.copy()
            for i in range(n_sub):
                frac0, frac1 = i / n_sub, (i + 0.5) / n_sub
                tw0 = tw + (tw_next - tw) * frac0
                twm = tw + (tw_next - tw) * frac1
                tw1 = tw + (tw_next - tw) * (i + 1) / n_sub
                k1 = nonlinear_rhs(zz, mom_mid, c_rate, tw0)
                k2 = nonlinear_rhs(zz + 0.5 * hs * k1, mom_mid, c_rate, twm)
                k3 = nonlinear_rhs(zz + 0.5 * hs * k2, mom_mid, c_rate, twm)
                k4 = nonlinear_rhs(zz + hs * k3, mom_mid, c_rate, tw1)
                zz = zz + (hs / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            z_new = np.where(bad[:, None], zz, z_new)
            contact_next = None  # the end state changed: test it afresh on the next step
        z = z_new
        contact_now = contact_next
        if step_k % 64 == 0 and not np.isfinite(z).all():  # NaN/inf persist: found within 64
            raise ModelError(f"reference: non-finite state in the fast method by t = {t:.6g} s")
    if not np.isfinite(z).all():
        raise ModelError("reference: non-finite state in the fast method at the stop time")
    stats = {
        "wall_time": _time.perf_counter() - wall0,
        "n_intervals": float(n_steps),
        "n_fallback_steps": float(n_fallback),
        "n_clipped_exact_steps": float(n_clipped),
    }
    return BatchResult(time=rec_time, signals=rec, stats=stats)
