"""Ship roll block: one-degree-of-freedom roll dynamics of the ship (the rig's body 1).

Equations
---------
Three models share one state vector ``x = [roll, roll_rate]`` (φ = θ1 [rad], φ' [rad/s]) and
one input vector ``u = [tau_wave, tau_gyro, added_inertia]`` (moments [N.m] and the roll
inertia δ [kg.m2] the gyros add at their precession, ``gyro.added_roll_inertia``: 0 for the
thesis's equations, ``n ΔI sin²α`` for the rigid-body gyro, :mod:`gyrostab.gyro`); the
outputs are ``[roll, roll_rate, roll_acc]``. Roll is positive starboard down
(docs/ARCHITECTURE.md). Every model below reads ``I44 + δ`` for ``I44``; with δ = 0 it is the
thesis's equation exactly.

``model = "linear"`` (thesis eq 2.16, physics.md §1.1)::

    I44 φ'' + B44 φ' + C44 φ = τ_wave + τ_gyro

``inertia`` is the *total* roll inertia (I44 + A44 of eq 2.16; the rig has no added mass).

``model = "nonlinear"`` (thesis eqs 2.10-2.15)::

    I44 φ'' + B_L φ' + B_N φ'^3 + C44 · GZ(φ)/GM = τ_wave + τ_gyro
    GZ(φ) = GM φ + C3 φ^3 + C5 φ^5,
    C3 = 4/θv^4 (3 A - GM θv^2),  C5 = -3/θv^6 (4 A - GM θv^2)

The thesis writes the restoring term ``g m GZ(φ)``; we scale it by ``C44/GM`` instead so that
the small-angle stiffness equals ``stiffness`` exactly (for a free-floating ship
C44 = m g GM and both readings coincide). The quintic vanishes at φ = θv and encloses the area
A = ``gz_area`` between 0 and θv, as eqs 2.14/2.15 are built to do.

``model = "rig"`` (thesis eq 4.9, the test rig's full equation about the metacentre axis)::

    I_rig φ'' + B44 φ' + C_rig sin φ = τ_wave + τ_gyro

With the rig's geometry (Table 3.2: r21 = g33, r12 = g23) the cos φ and cos θ2 gravity terms
and the φ'^2 term of eq 4.9 vanish identically, leaving the pendulum restoring moment
``g[(m2 + m3) r11 + m1 g11] sin φ`` = ``stiffness · sin φ``. The gyroscopic term
θ2'θ3'(...) cos θ2 of eq 4.9 is *not* included here: it enters through ``tau_gyro`` (the gyro
block), so it is never counted twice. Eq 4.9's inertia variation sin²θ2 (J333 + J233 − J311
− J211) (−6 % of eq 4.11's I44 at θ2 = 90°) is the input ``added_inertia`` and its Coriolis
term 2 φ' θ2' sin θ2 cos θ2 (...) is part of ``tau_gyro``, both from the gyro block's
rigid-body model (0 with the thesis's equations).

Discretisation
--------------
:func:`step` is exact for the linear model (zero-order-hold discretisation through
:func:`scipy.linalg.expm`, cached per ``(params, h)``; with δ ≠ 0 the closed form of the
damped oscillator's exponential, :func:`_zoh_closed_form`) and classical RK4 with sub-steps no
longer than ``max_substep`` for the two nonlinear models. Both hold ``u`` constant over the
step, as an FMU ``do_step`` does.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.linalg import expm

from ..block import Advance, ContinuousBlock, column, last_made
from ..errors import InputError, ModelError, ParameterError
from ..integrate import substeps
from ..schema import BlockParams, param
from .estimates import (
    estimate_from_size,
    hydrostatic_stiffness,
    rig_inertia,
    rig_stiffness,
    roll_damping,
)

__all__ = [
    "BLOCK",
    "ShipParams",
    "derivatives",
    "outputs",
    "step",
    "stepper",
    "initial_state",
    "roll_acceleration",
    "restoring_moment",
    "acceleration_law",
    "restoring_law",
    "acceleration_over_runs",
    "restoring_over_runs",
    "linear_matrices",
    "gz_coefficients",
    "rig_inertia",
    "rig_stiffness",
    "estimate_from_size",
    "hydrostatic_stiffness",
    "roll_damping",
    "natural_frequency",
    "damping_ratio",
]

MODELS = ("linear", "nonlinear", "rig")


@dataclasses.dataclass(frozen=True)
class ShipParams(BlockParams):
    """Parameters of the ship roll block (SI units, radians).

    Attributes
    ----------
    model : {"linear", "nonlinear", "rig"}
        Roll equation: eq 2.16, eqs 2.10-2.15 or eq 4.9 (see the module docstring).
    inertia : float
        Total roll inertia I44 + A44 [kg·m²] (identified rig 1.82; eq 4.11: 0.8618).
    damping : float
        Linear roll damping B44 = B_L [N·m·s/rad] (identified 1.41; eq 4.12: 0).
    stiffness : float
        Small-angle restoring coefficient C44 [N·m/rad] (identified 48.85; eq 4.13: 30.95).
    damping_cubic : float
        Cubic damping B_N [N·m·s³/rad³] (nonlinear model).
    gm, vanishing_angle, gz_area : float
        GM [m], θv [rad] and the area A under GZ from 0 to θv [m·rad] of the quintic
        righting-arm curve (nonlinear model; eqs 2.13-2.15).
    initial_roll, initial_roll_rate : float
        φ(0) [rad] and φ'(0) [rad/s].
    max_substep : float
        Largest RK4 sub-step [s] of the nonlinear models.

    Cross-field rule: the quintic GZ curve (eqs 2.12-2.15) built from ``gm``,
    ``vanishing_angle`` and ``gz_area`` must be positive on (0, θv), i.e. describe a stable
    ship up to its angle of vanishing stability.
    """

    block = "ship"

    model: str = param(
        "",
        "Roll model: linear (eq 2.16), nonlinear (eqs 2.10-2.15), rig (eq 4.9)",
        kind="string",
        choices=MODELS,
    )
    inertia: float = param(
        "kg.m2", "Total roll inertia I44 + A44 (eq 2.16; eq 4.11 for the rig)",
        minimum=0.0, exclusive_minimum=True,
    )
    damping: float = param(
        "N.m.s/rad", "Linear roll damping B44 = B_L (eqs 2.11, 2.16)", minimum=0.0
    )
    stiffness: float = param(
        "N.m/rad", "Small-angle restoring coefficient C44 (eqs 2.16, 2.20, 4.13)",
        minimum=0.0, exclusive_minimum=True,
    )
    damping_cubic: float = param(
        "N.m.s3/rad3", "Cubic roll damping B_N (eq 2.11, nonlinear model only)", minimum=0.0
    )
    gm: float = param(
        "m", "Metacentric height GM = C1 of the GZ curve (eq 2.13, nonlinear model only)",
        minimum=0.0, exclusive_minimum=True,
    )
    vanishing_angle: float = param(
        "rad", "Angle of vanishing stability θv (eqs 2.14-2.15, nonlinear model only)",
        minimum=0.0, exclusive_minimum=True, maximum=math.pi,
    )
    gz_area: float = param(
        "m.rad", "Area A under the GZ curve from 0 to θv (eqs 2.14-2.15, nonlinear only)",
        minimum=0.0, exclusive_minimum=True,
    )
    initial_roll: float = param(
        "rad", "Initial roll angle φ(0), positive starboard down", minimum=-math.pi,
        maximum=math.pi,
    )
    initial_roll_rate: float = param("rad/s", "Initial roll rate φ'(0)")
    max_substep: float = param(
        "s", "Largest RK4 sub-step inside one communication step (nonlinear models)",
        minimum=0.0, exclusive_minimum=True,
    )

    def _check(self) -> None:
        c3, c5 = gz_coefficients(self.gm, self.vanishing_angle, self.gz_area)
        theta = np.linspace(0.0, self.vanishing_angle, 401)[1:-1]
        gz = self.gm * theta + c3 * theta**3 + c5 * theta**5
        if np.any(gz <= 0.0):
            raise self._fail(
                "gz_area",
                self.gz_area,
                f"the quintic GZ curve (gm = {self.gm:g} m, vanishing_angle = "
                f"{self.vanishing_angle:g} rad) is not positive on (0, vanishing_angle); "
                f"use an area between about gm*θv²/4 and gm*θv²/2",
            )


# ---------------------------------------------------------------------------- equations
def gz_coefficients(gm: float, vanishing_angle: float, gz_area: float) -> tuple[float, float]:
    """Cubic and quintic coefficients of the righting-arm curve (thesis eqs 2.14, 2.15).

    Parameters
    ----------
    gm : float
        Metacentric height GM = C1 [m].
    vanishing_angle : float
        Angle of vanishing stability θv [rad].
    gz_area : float
        Area under GZ(φ) from 0 to θv [m·rad].

    Returns
    -------
    c3 : float
        C3 = 4/θv⁴ (3A − GM θv²) [m/rad³].
    c5 : float
        C5 = −3/θv⁶ (4A − GM θv²) [m/rad⁵].
    """
    tv2 = vanishing_angle * vanishing_angle
    c3 = 4.0 / (tv2 * tv2) * (3.0 * gz_area - gm * tv2)
    c5 = -3.0 / (tv2 * tv2 * tv2) * (4.0 * gz_area - gm * tv2)
    return c3, c5


@functools.lru_cache(maxsize=64)
def _normalised_gz(p: ShipParams) -> tuple[float, float]:
    """C3/GM and C5/GM, so that C44·GZ(φ)/GM = C44 (φ + c3n φ³ + c5n φ⁵)."""
    c3, c5 = gz_coefficients(p.gm, p.vanishing_angle, p.gz_area)
    return c3 / p.gm, c5 / p.gm


def restoring_law(p: ShipParams) -> Callable[[float], float]:
    """``M(roll)``: the restoring moment of ``p.model`` [N·m] on floats.

    ``linear``: C44 φ (eq 2.16). ``nonlinear``: C44 GZ(φ)/GM (eqs 2.10, 2.12).
    ``rig``: C44 sin φ (eq 4.9 with the Table 3.2 geometry). It acts against the roll, so it
    appears with a minus sign in :func:`acceleration_law`. :func:`_restoring` of ``p``'s
    constants (the one implementation, shared with :func:`restoring_over_runs`).
    """
    c3n, c5n = _normalised_gz(p) if p.model == "nonlinear" else (0.0, 0.0)
    return _restoring(p.model, p.stiffness, c3n, c5n, math.sin)


def _restoring(model: str, stiffness: Any, c3n: Any, c5n: Any, sin: Any) -> Callable:
    """The restoring moment of ``model`` with constants that are floats or arrays (runs,).

    ``sin`` is :func:`math.sin` for floats, :func:`numpy.sin` for arrays: the same
    arithmetic in the same order either way (the scalar and the array law agree bit for bit).
    """
    if model == "linear":
        return lambda roll: stiffness * roll
    if model == "rig":
        return lambda roll: stiffness * sin(roll)

    def quintic(roll: Any) -> Any:
        r2 = roll * roll
        return stiffness * roll * (1.0 + r2 * (c3n + c5n * r2))

    return quintic


def acceleration_law(p: ShipParams) -> Callable[..., float]:
    """``φ''(roll, roll_rate, torque, added_inertia=0.0)`` [rad/s²] of ``p.model`` on floats.

    ``φ'' = (τ − B_L φ' − B_N φ'³ − M_restoring(φ)) / (I44 + δ)`` (eqs 2.10/2.16/4.9) for the
    total external moment τ [N·m] and the added roll inertia δ [kg·m²] (the input
    ``added_inertia``); ``B_N`` is used by the nonlinear model only. :func:`_acceleration`
    of ``p``'s constants: the one implementation, shared with :func:`acceleration_over_runs`.
    """
    c3n, c5n = _normalised_gz(p) if p.model == "nonlinear" else (0.0, 0.0)
    return _acceleration(p.model, p.inertia, p.damping, p.stiffness, p.damping_cubic,
                         c3n, c5n, math.sin)


def _acceleration(model: str, inertia: Any, damping: Any, stiffness: Any, cubic: Any,
                  c3n: Any, c5n: Any, sin: Any) -> Callable:
    """φ'' of ``model`` with constants that are floats or arrays (runs,) (see
    :func:`_restoring`). The linear model's restoring moment C44 φ is written inline, to spare
    a call per step; it is the same product as :func:`_restoring`'s. ``I44 + 0.0`` is ``I44``
    exactly, so without an added inertia the bits are those of the thesis's equation.
    """
    if model == "linear":

        def linear(roll: Any, roll_rate: Any, torque: Any, added_inertia: Any = 0.0) -> Any:
            return (torque - damping * roll_rate - stiffness * roll) / (inertia + added_inertia)

        return linear
    restoring = _restoring(model, stiffness, c3n, c5n, sin)
    if model == "rig":

        def rig(roll: Any, roll_rate: Any, torque: Any, added_inertia: Any = 0.0) -> Any:
            return (torque - damping * roll_rate - restoring(roll)) / (inertia + added_inertia)

        return rig

    def nonlinear(roll: Any, roll_rate: Any, torque: Any, added_inertia: Any = 0.0) -> Any:
        return (torque - (damping * roll_rate + cubic * roll_rate * roll_rate * roll_rate)
                - restoring(roll)) / (inertia + added_inertia)

    return nonlinear


def _runs_model(runs: Sequence[ShipParams]) -> tuple[str, Any, Any, Any]:
    """``(model, C44, C3/GM, C5/GM)`` of a batch of runs (a batch shares one ship model)."""
    models = {p.model for p in runs}
    if len(models) != 1:
        raise ParameterError("ship", "model", sorted(models),
                             "every run of a batch needs the same ship model")
    model = models.pop()
    gz = [_normalised_gz(p) if model == "nonlinear" else (0.0, 0.0) for p in runs]
    return (model, column([p.stiffness for p in runs]), column([g[0] for g in gz]),
            column([g[1] for g in gz]))


def restoring_over_runs(runs: Sequence[ShipParams]) -> Callable[[np.ndarray], np.ndarray]:
    """:func:`restoring_law` over a batch of runs: ``M(roll)`` on arrays of shape (runs,).

    Equal bit for bit to :func:`restoring_law` of each run (the same :func:`_restoring`).

    Raises
    ------
    ParameterError
        If the runs do not share one ship model.
    """
    model, stiffness, c3n, c5n = _runs_model(runs)
    return _restoring(model, stiffness, c3n, c5n, np.sin)


def acceleration_over_runs(runs: Sequence[ShipParams]) -> Callable[..., np.ndarray]:
    """:func:`acceleration_law` over a batch: ``φ''(roll, roll_rate, torque,
    added_inertia=0.0)`` on arrays (runs,).

    Equal bit for bit to :func:`acceleration_law` of each run (the same
    :func:`_acceleration`; tests/unit/test_over_runs.py replays both).

    Raises
    ------
    ParameterError
        If the runs do not share one ship model.
    """
    model, stiffness, c3n, c5n = _runs_model(runs)
    return _acceleration(model, column([p.inertia for p in runs]),
                         column([p.damping for p in runs]), stiffness,
                         column([p.damping_cubic for p in runs]), c3n, c5n, np.sin)


def linear_matrices(p: ShipParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A (2, 2), B (2, 1))`` of the linear model ``x' = A x + B τ``, ``x = [φ, φ']``.

    ``A = [[0, 1], [−C44/I44, −B44/I44]]``, ``B = [0, 1/I44]ᵀ`` (eq 2.16); used by the exact
    ZOH step (:func:`stepper`) and the fast reference's coupled step.
    """
    a = np.zeros((2, 2))
    a[0, 1] = 1.0
    a[1, 0] = -p.stiffness / p.inertia
    a[1, 1] = -p.damping / p.inertia
    b = np.zeros((2, 1))
    b[1, 0] = 1.0 / p.inertia
    return a, b


_law = last_made(acceleration_law)


def restoring_moment(roll: float, p: ShipParams) -> float:
    """Hydrostatic (or pendulum) restoring moment of the selected model [N·m].

    :func:`restoring_law` of ``p`` at ``roll`` [rad].
    """
    return restoring_law(p)(roll)


def roll_acceleration(roll: float, roll_rate: float, torque: float, p: ShipParams,
                      added_inertia: float = 0.0) -> float:
    """Roll acceleration φ'' [rad/s²] for the total external moment ``torque`` [N·m] and the
    added roll inertia ``added_inertia`` [kg·m²].

    :func:`acceleration_law` of ``p``.
    """
    return _law(p)(roll, roll_rate, torque, added_inertia)


def _check_inputs(t: float, tau_wave: float, tau_gyro: float, added_inertia: float,
                  p: ShipParams) -> None:
    """Raise :class:`InputError` for the first non-finite input, or a total roll inertia
    ``I44 + added_inertia`` that is not positive."""
    if not math.isfinite(tau_wave):
        raise InputError("ship", "tau_wave", tau_wave, t)
    if not math.isfinite(tau_gyro):
        raise InputError("ship", "tau_gyro", tau_gyro, t)
    if not math.isfinite(added_inertia):
        raise InputError("ship", "added_inertia", added_inertia, t)
    if not p.inertia + added_inertia > 0.0:
        raise InputError("ship", "added_inertia", added_inertia, t,
                         f"inertia + added_inertia must be > 0 (inertia = {p.inertia:g})")


def _inputs(t: float, u: np.ndarray, p: ShipParams) -> tuple[float, float]:
    """``(total moment, added inertia)`` of the input vector (``added_inertia`` may be
    omitted: 0), checked."""
    tau_wave = float(u[0])
    tau_gyro = float(u[1])
    added = float(u[2]) if len(u) > 2 else 0.0
    torque = tau_wave + tau_gyro
    if torque - torque != 0.0 or added != 0.0:  # NaN or inf, or an inertia to check
        _check_inputs(t, tau_wave, tau_gyro, added, p)
    return torque, added


def initial_state(p: ShipParams) -> np.ndarray:
    """``[initial_roll, initial_roll_rate]``."""
    return np.array([p.initial_roll, p.initial_roll_rate], dtype=float)


def derivatives(t: float, x: np.ndarray, u: np.ndarray, p: ShipParams) -> np.ndarray:
    """``dx/dt = [φ', φ'']`` for ``x = [φ, φ']`` and ``u = [τ_wave, τ_gyro, δ]``.

    ``u = [tau_wave, tau_gyro, added_inertia]`` (``added_inertia`` may be omitted: 0).

    Raises
    ------
    InputError
        If an input is NaN or infinite, or ``inertia + added_inertia`` is not positive.
    """
    torque, added = _inputs(t, u, p)
    roll = float(x[0])
    roll_rate = float(x[1])
    return np.array([roll_rate, _law(p)(roll, roll_rate, torque, added)])


def outputs(t: float, x: np.ndarray, u: np.ndarray, p: ShipParams) -> np.ndarray:
    """``[roll, roll_rate, roll_acc]``; ``roll_acc`` has direct feedthrough of the inputs."""
    torque, added = _inputs(t, u, p)
    roll = float(x[0])
    roll_rate = float(x[1])
    return np.array([roll, roll_rate, _law(p)(roll, roll_rate, torque, added)])


@functools.lru_cache(maxsize=64)
def _zoh_coefficients(p: ShipParams, h: float) -> tuple[float, ...]:
    """Exact ZOH discretisation of the linear model: ``x+ = Ad x + Bd τ``.

    Uses the augmented-matrix identity ``expm([[A, B], [0, 0]] h) = [[Ad, Bd], [0, 1]]``.
    Returns ``(a11, a12, a21, a22, b1, b2)`` as Python floats for scalar stepping.
    """
    a, b = linear_matrices(p)
    aug = np.zeros((3, 3))
    aug[:2, :2] = a
    aug[:2, 2:] = b
    phi = expm(aug * h)
    return (
        float(phi[0, 0]), float(phi[0, 1]), float(phi[1, 0]), float(phi[1, 1]),
        float(phi[0, 2]), float(phi[1, 2]),
    )


def _zoh_closed_form(inertia: float, damping: float, stiffness: float,
                     h: float) -> tuple[float, ...]:
    """ZOH step ``x+ = Ad x + Bd τ`` of ``inertia φ'' + damping φ' + stiffness φ = τ`` in
    closed form (the linear model with an added inertia, which changes every step).

    With ``a = C/I``, ``b = B/I``, ``μ = −b/2`` and ``d = b²/4 − a``, ``exp(A h) =
    e^{μh} [c I + s (A − μ I)]`` with ``c = cosh(√d h)``, ``s = sinh(√d h)/√d`` (``cos``,
    ``sin(√−d h)/√−d`` when d < 0; ``sinh(x)/x`` is computed as such, exact as x → 0), and
    ``Bd = A⁻¹ (exp(A h) − I) [0, 1/I]ᵀ`` (A is invertible: C > 0). Agrees with the
    :func:`scipy.linalg.expm` coefficients of :func:`_zoh_coefficients` to ~1e-12 relative
    (tests/unit/test_ship.py). Returns ``(a11, a12, a21, a22, b1, b2)``.
    """
    a = stiffness / inertia
    b = damping / inertia
    mu = -0.5 * b
    d = 0.25 * b * b - a
    if d > 0.0:
        x = math.sqrt(d) * h
        c, sinc = math.cosh(x), (math.sinh(x) / x if x != 0.0 else 1.0)
    elif d < 0.0:
        x = math.sqrt(-d) * h
        c, sinc = math.cos(x), (math.sin(x) / x if x != 0.0 else 1.0)
    else:
        c, sinc = 1.0, 1.0
    decay = math.exp(mu * h)
    sh = decay * sinc * h
    ch = decay * c
    # exp(A h) = ch I + sh (A - mu I), A = [[0, 1], [-a, -b]]
    a11 = ch - mu * sh
    a12 = sh
    a21 = -a * sh
    a22 = ch + (-b - mu) * sh
    # Bd = A^-1 (Phi - I) [0, 1/I], A^-1 = (1/a) [[-b, -1], [a, 0]]
    b1 = (-b * a12 - (a22 - 1.0)) / (a * inertia)
    b2 = a12 / inertia
    return a11, a12, a21, a22, b1, b2


def stepper(p: ShipParams, h: float) -> Advance:
    """The scalar step of ``p`` over ``h`` [s] (the :class:`ContinuousBlock` ``stepper``).

    ``advance(t, [roll, roll_rate], [tau_wave, tau_gyro, added_inertia])`` returns
    ``([roll, roll_rate], [roll, roll_rate, roll_acc])`` at ``t + h``, inputs held: exact
    (ZOH, to rounding) for ``model = "linear"`` (the cached :func:`_zoh_coefficients` with
    ``added_inertia = 0``, :func:`_zoh_closed_form` of ``inertia + added_inertia`` otherwise);
    RK4 with ``ceil(h / max_substep)`` equal sub-steps otherwise (global error
    O(max_substep⁴)). The one implementation of :func:`step`.

    Raises
    ------
    InputError
        If an input is NaN or infinite, or ``inertia + added_inertia`` is not positive.
    ModelError
        If the state becomes non-finite (e.g. the nonlinear ship capsized past θv and
        diverged).
    """
    h = float(h)
    acc = acceleration_law(p)
    if p.model == "linear":
        a11, a12, a21, a22, b1, b2 = _zoh_coefficients(p, h)
        inertia, damping, stiffness = p.inertia, p.damping, p.stiffness

        def advance_linear(t: float, x: Sequence[float],
                           u: Sequence[float]) -> tuple[list[float], list[float]]:
            roll, roll_rate = x
            tau_wave, tau_gyro, added = u
            torque = tau_wave + tau_gyro
            if added == 0.0:
                if torque - torque != 0.0:  # NaN or inf: one test per step
                    _check_inputs(t, tau_wave, tau_gyro, added, p)
                new_roll = a11 * roll + a12 * roll_rate + b1 * torque
                new_rate = a21 * roll + a22 * roll_rate + b2 * torque
            else:
                _check_inputs(t, tau_wave, tau_gyro, added, p)
                c11, c12, c21, c22, d1, d2 = _zoh_closed_form(inertia + added, damping,
                                                              stiffness, h)
                new_roll = c11 * roll + c12 * roll_rate + d1 * torque
                new_rate = c21 * roll + c22 * roll_rate + d2 * torque
            if new_roll - new_roll != 0.0 or new_rate - new_rate != 0.0:
                raise ModelError(f"ship: state became non-finite at t = {t + h:.6g} s")
            return [new_roll, new_rate], [new_roll, new_rate,
                                          acc(new_roll, new_rate, torque, added)]

        return advance_linear
    n = substeps(h, p.max_substep)
    dt = h / n
    half = 0.5 * dt
    sixth = dt / 6.0

    def advance_rk4(t: float, x: Sequence[float],
                    u: Sequence[float]) -> tuple[list[float], list[float]]:
        roll, roll_rate = x
        tau_wave, tau_gyro, added = u
        torque = tau_wave + tau_gyro
        if torque - torque != 0.0 or added != 0.0:
            _check_inputs(t, tau_wave, tau_gyro, added, p)
        for _ in range(n):
            k1r, k1v = roll_rate, acc(roll, roll_rate, torque, added)
            k2r = roll_rate + half * k1v
            k2v = acc(roll + half * k1r, k2r, torque, added)
            k3r = roll_rate + half * k2v
            k3v = acc(roll + half * k2r, k3r, torque, added)
            k4r = roll_rate + dt * k3v
            k4v = acc(roll + dt * k3r, k4r, torque, added)
            roll += sixth * (k1r + 2.0 * k2r + 2.0 * k3r + k4r)
            roll_rate += sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        if roll - roll != 0.0 or roll_rate - roll_rate != 0.0:
            raise ModelError(f"ship: state became non-finite at t = {t + h:.6g} s")
        return [roll, roll_rate], [roll, roll_rate, acc(roll, roll_rate, torque, added)]

    return advance_rk4


def step(t: float, x: np.ndarray, u: np.ndarray, p: ShipParams, h: float) -> np.ndarray:
    """Advance the roll state from ``t`` to ``t + h`` with ``u`` held constant.

    ``u = [tau_wave, tau_gyro, added_inertia]`` (``added_inertia`` may be omitted: 0). The
    array form of :func:`stepper` (same arithmetic, same errors).

    Raises
    ------
    InputError
        If an input is NaN or infinite, or ``inertia + added_inertia`` is not positive.
    ModelError
        If the state becomes non-finite.
    """
    added = float(u[2]) if len(u) > 2 else 0.0
    x_next, _ = _stepper(p, h)(t, [float(x[0]), float(x[1])], [float(u[0]), float(u[1]), added])
    return np.array(x_next)


_stepper = last_made(stepper)


# ---------------------------------------------------------------------------- helpers
def natural_frequency(p: ShipParams) -> float:
    """Undamped small-angle natural roll frequency ω44 = √(C44/I44) [rad/s] (eq 2.19)."""
    return math.sqrt(p.stiffness / p.inertia)


def damping_ratio(p: ShipParams) -> float:
    """Linear damping ratio β_d = B44 / (2√(C44 I44)) (eq 2.21 solved for β_d)."""
    return p.damping / (2.0 * math.sqrt(p.stiffness * p.inertia))


BLOCK = ContinuousBlock(
    name="ship",
    params=ShipParams,
    state_names=("roll", "roll_rate"),
    input_names=("tau_wave", "tau_gyro", "added_inertia"),
    output_names=("roll", "roll_rate", "roll_acc"),
    initial_state=initial_state,
    derivatives=derivatives,
    outputs=outputs,
    step=step,
    stepper=stepper,
)
