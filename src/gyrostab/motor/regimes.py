"""The piecewise-affine regimes of the ``"dc"`` motor loop and their exact discretisation.

The speed PI's voltage is clipped to a window (:func:`voltage_at`, model in
:mod:`gyrostab.motor`); inside the window and along each of its four edges (current bound
``K_b omega +- R I_max``, supply bound ``+-V_max``) the loop is an affine system
(:func:`regime_matrices`). :func:`regime_at` classifies a state; :func:`discretised` gives the
exact zero-order-hold step of one regime (matrix exponential cached per (p, h, regime)).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import scipy.linalg

from ..block import column
from .params import MotorParams, effective_inertia

__all__ = [
    "Regime",
    "UNSATURATED",
    "tracking_gain",
    "regime_matrices",
    "closed_loop_matrices",
    "regime_at",
    "discretised",
    "affine_row",
    "voltage_at",
    "window_law",
    "voltage_over_runs",
    "window_over_runs",
]


#: Operating regimes of the ``"dc"`` loop: ``(side, bound)`` with side 0 (voltage inside its
#: window), +1 (clipped at the upper bound) or -1 (lower bound); bound "current"
#: (``K_b omega +- R I_max``) or "voltage" (``+-V_max``). Each regime is an affine system.
Regime = tuple[int, str]
UNSATURATED: Regime = (0, "")

#: (id(p), h, regime) -> (p, matrices). Keyed by identity: hashing a 19-field frozen dataclass
#: on every step would cost more than the step itself; the stored ``p`` keeps the id valid.
#: Rows of ``[Phi | Gamma]`` as plain floats.
_Rows = tuple[tuple[float, ...], ...]
_DISCRETISED: dict[tuple[int, float, Regime], tuple[MotorParams, tuple[_Rows, ...]]] = {}
#: (p, h, regime) -> matrices, by value: looked up only when the identity cache misses, so
#: an equal record made anew (a new FMU instance) reuses the matrix exponentials.
_DISCRETISED_BY_VALUE: dict[tuple[MotorParams, float, Regime], tuple[_Rows, ...]] = {}


def regime_at(speed: float, integral: float, rate_cmd: float, p: MotorParams) -> Regime | None:
    """The regime of the ``"dc"`` loop at one state (None if the window is empty)."""
    v_star, _, lo, hi = voltage_at(speed, integral, rate_cmd, p)
    if lo > hi:
        return None
    if lo <= v_star <= hi:
        return UNSATURATED
    emf = p.back_emf_constant * speed
    reserve = p.resistance * p.current_limit
    if v_star > hi:
        return (1, "current" if emf + reserve < p.voltage_limit else "voltage")
    return (-1, "current" if emf - reserve > -p.voltage_limit else "voltage")


def tracking_gain(p: MotorParams) -> float:
    """Back-calculation gain ``1 / k_p`` [rad/V] of ``z' = e + (v - v*) / k_p`` (0 if k_p = 0)."""
    return 1.0 / p.speed_kp if p.speed_kp > 0.0 else 0.0


def regime_matrices(p: MotorParams, regime: Regime = UNSATURATED) -> tuple[np.ndarray, np.ndarray]:
    """Affine dynamics ``x' = A x + B [rate_cmd, load_torque, 1]`` of one ``"dc"`` regime.

    Parameters
    ----------
    p : MotorParams
    regime : (int, str)
        ``(side, bound)``, see :data:`UNSATURATED`.

    Returns
    -------
    (ndarray (4, 4), ndarray (4, 3))
    """
    side, bound = regime
    n = p.gear_ratio
    j_eff = effective_inertia(p)
    ind = p.inductance
    a = np.zeros((4, 4))
    b = np.zeros((4, 3))
    a[0, 1] = 1.0 / n
    a[1, 1] = -p.viscous_friction / j_eff
    a[1, 2] = p.torque_constant / j_eff
    b[1, 1] = 1.0 / (n * p.gear_efficiency * j_eff)
    a[2, 1] = -p.back_emf_constant / ind
    a[2, 2] = -p.resistance / ind
    if side == 0:  # v = k_p (N r - omega) + k_i z;  z' = e
        a[2, 1] -= p.speed_kp / ind
        a[2, 3] = p.speed_ki / ind
        b[2, 0] = p.speed_kp * n / ind
        a[3, 1] = -1.0
        b[3, 0] = n
        return a, b
    # clipped: v = v_omega omega + v_0;  z' = (1 - g k_p) e + g v - g k_i z  (g: tracking gain)
    if bound == "current":  # v = K_b omega +- R I_max
        v_omega, v_0 = p.back_emf_constant, side * p.resistance * p.current_limit
    else:  # v = +-V_max
        v_omega, v_0 = 0.0, side * p.voltage_limit
    a[2, 1] += v_omega / ind
    b[2, 2] = v_0 / ind
    g = tracking_gain(p)
    a[3, 1] = -(1.0 - g * p.speed_kp) + g * v_omega
    a[3, 3] = -g * p.speed_ki
    b[3, 0] = n * (1.0 - g * p.speed_kp)
    b[3, 2] = g * v_0
    return a, b


def closed_loop_matrices(p: MotorParams) -> tuple[np.ndarray, np.ndarray]:
    """State matrices of the unsaturated ``"dc"`` closed loop ``x' = A x + B u``.

    ``x = [precession, motor_speed, current, speed_integral]``,
    ``u = [rate_cmd, load_torque]``.

    Returns
    -------
    (ndarray (4, 4), ndarray (4, 2))
    """
    a, b = regime_matrices(p, UNSATURATED)
    return a, b[:, :2].copy()


def discretised(p: MotorParams, h: float, regime: Regime) -> tuple[_Rows, ...]:
    """Cached :func:`_discretise` (by parameter-record identity, step and regime).

    Returns ``(full, half)``: the rows of ``[Phi | Gamma]`` over ``h`` and over ``h / 2``.
    """
    key = (id(p), h, regime)
    entry = _DISCRETISED.get(key)
    if entry is not None and entry[0] is p:
        return entry[1]
    if len(_DISCRETISED) > 256:
        _DISCRETISED.clear()
    by_value = (p, h, regime)
    matrices = _DISCRETISED_BY_VALUE.get(by_value)
    if matrices is None:
        if len(_DISCRETISED_BY_VALUE) > 256:
            _DISCRETISED_BY_VALUE.clear()
        matrices = _DISCRETISED_BY_VALUE[by_value] = _discretise(p, h, regime)
    _DISCRETISED[key] = (p, matrices)
    return matrices


def _discretise(p: MotorParams, h: float, regime: Regime) -> tuple[_Rows, ...]:
    """Exact ZOH matrices (Phi, Gamma) over h and over h/2 of one affine regime."""
    a, b = regime_matrices(p, regime)
    out = []
    for dt in (h, 0.5 * h):
        m = np.zeros((7, 7))
        m[:4, :4] = a
        m[:4, 4:] = b
        e = scipy.linalg.expm(m * dt)
        # rows of [Phi | Gamma] as plain floats: a scalar mat-vec of this size is faster
        # than numpy's per-call overhead
        out.append(tuple(tuple(float(v) for v in row) for row in e[:4, :]))
    return tuple(out)


def affine_row(row: tuple[float, ...], x0: float, x1: float, x2: float, x3: float,
                rate_cmd: float, load: float) -> float:
    """One row of ``[Phi | Gamma] @ [x, rate_cmd, load, 1]``."""
    return (row[0] * x0 + row[1] * x1 + row[2] * x2 + row[3] * x3
            + row[4] * rate_cmd + row[5] * load + row[6])


def voltage_at(speed: float, integral: float, rate_cmd: float, p: MotorParams):
    """Return (unsaturated PI voltage, applied voltage, lower bound, upper bound) [V]."""
    v_star = p.speed_kp * (p.gear_ratio * rate_cmd - speed) + p.speed_ki * integral
    emf = p.back_emf_constant * speed
    reserve = p.resistance * p.current_limit
    lo = emf - reserve
    if lo < -p.voltage_limit:
        lo = -p.voltage_limit
    hi = emf + reserve
    if hi > p.voltage_limit:
        hi = p.voltage_limit
    v = v_star
    if v < lo:
        v = lo
    if v > hi:
        v = hi
    return v_star, v, lo, hi


def window_law(p: MotorParams) -> Callable[[float, float, float], bool]:
    """``inside(speed, integral, rate_cmd)``: the PI voltage inside its window, on floats.

    True when ``lo <= v* <= hi`` of :func:`voltage_at` (the unsaturated regime of
    :func:`regime_at`), with ``p``'s coefficients unpacked once; the test the motor's
    stepper makes at the start, middle and end of a step, and the fast reference at the
    start and end of its steps. False for NaN.
    """
    kp, ki, ratio = p.speed_kp, p.speed_ki, p.gear_ratio
    kb, reserve, v_max = p.back_emf_constant, p.resistance * p.current_limit, p.voltage_limit
    neg_v_max = -v_max

    def inside(speed: float, integral: float, rate_cmd: float) -> bool:
        v_star = kp * (ratio * rate_cmd - speed) + ki * integral
        emf = kb * speed
        return emf - reserve <= v_star <= emf + reserve and neg_v_max <= v_star <= v_max

    return inside


def _window_constants(runs: Sequence[MotorParams]) -> tuple:
    return (column([p.speed_kp for p in runs]), column([p.speed_ki for p in runs]),
            column([p.gear_ratio for p in runs]), column([p.back_emf_constant for p in runs]),
            column([p.resistance * p.current_limit for p in runs]),
            column([p.voltage_limit for p in runs]))


def voltage_over_runs(runs: Sequence[MotorParams]) -> Callable[..., tuple[np.ndarray, ...]]:
    """:func:`voltage_at` over a batch: ``(speed, integral, rate_cmd) -> (v*, v, lo, hi)``.

    Arrays of shape (runs,); the same arithmetic as :func:`voltage_at` of each run (equal bit
    for bit, NaN kept as NaN).
    """
    kp, ki, ratio, kb, reserve, v_max = _window_constants(runs)
    neg_v_max = -v_max

    def voltages(speed: np.ndarray, integral: np.ndarray, rate_cmd: np.ndarray
                 ) -> tuple[np.ndarray, ...]:
        v_star = kp * (ratio * rate_cmd - speed) + ki * integral
        emf = kb * speed
        lo = np.maximum(emf - reserve, neg_v_max)
        hi = np.minimum(emf + reserve, v_max)
        return v_star, np.minimum(np.maximum(v_star, lo), hi), lo, hi

    return voltages


def window_over_runs(runs: Sequence[MotorParams]) -> Callable[..., np.ndarray]:
    """:func:`window_law` over a batch: ``inside(speed, integral, rate_cmd)`` -> bool array.

    Equal to :func:`window_law` of each run (the same products; ``lo <= v* <= hi`` with
    ``lo = max(K_b w - R I_max, -V_max)`` and ``hi = min(K_b w + R I_max, V_max)`` is the
    same test on the same floats).
    """
    kp, ki, ratio, kb, reserve, v_max = _window_constants(runs)
    neg_v_max = -v_max

    def inside(speed: np.ndarray, integral: np.ndarray, rate_cmd: np.ndarray) -> np.ndarray:
        v_star = kp * (ratio * rate_cmd - speed) + ki * integral
        emf = kb * speed
        return ((np.maximum(emf - reserve, neg_v_max) <= v_star)
                & (v_star <= np.minimum(emf + reserve, v_max)))

    return inside
