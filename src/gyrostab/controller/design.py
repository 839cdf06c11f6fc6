"""Linear design of the controller: the one LQR design and the PV-PI loop polynomials.

The LQR of eqs 4.23-4.27 exists once, here: :class:`ShipPlant` (the design plant's numbers),
:func:`lqr_plant` (its matrices), :func:`lqr_design` (scipy's CARE, result
:class:`LQRDesign`). The controller block (:mod:`gyrostab.controller`, ``lqr_from_design``),
the design tools (:mod:`gyrostab.design`: Table 6.4, tuning) and the report all call it;
:mod:`gyrostab.design` re-exports every LQR name. One sign convention, the physical one of
docs/ARCHITECTURE.md (``B = [0, -n L / I, 1]^T``, ``u = -K x``): :attr:`LQRDesign.gain` is
always in it, :attr:`LQRDesign.thesis_gain` is the same gain in the thesis's convention (its
printed B has +L: the roll and roll-rate entries change sign). The PV-PI polynomials are
derived in the controller module's docstring. Bad input raises
:class:`~gyrostab.errors.ParameterError` naming the block ``"analysis"``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = [
    "THESIS_SIGN",
    "ShipPlant",
    "LQRDesign",
    "LqrDesign",
    "lqr_plant",
    "thesis_printed_plant",
    "lqr_design",
    "lqr_gain",
    "riccati_residual",
    "pvpi_characteristic_polynomial",
    "thesis_eq_4_17_polynomial",
]

_BLOCK = "analysis"
#: Roll and roll-rate entries change sign between our convention and the thesis's.
THESIS_SIGN = np.array([-1.0, -1.0, 1.0])


# --------------------------------------------------------------------------- design plant
@dataclasses.dataclass(frozen=True)
class ShipPlant:
    """Coefficients of the linear roll + gyro design model.

    Attributes
    ----------
    inertia : float
        I44 [kg·m²], roll inertia including added inertia (eq 4.11 / Table 5.5).
    damping : float
        B44 [N·m·s/rad] (eq 4.12: 0 in theory, 1.41 identified).
    stiffness : float
        C44 [N·m/rad] (eq 4.13).
    angular_momentum : float
        s L = s J_spin·Ω [N·m·s] of one gyro (eq 4.14 with J3₃₃): L along the gimbal's z axis,
        negative for ``gyro.spin_direction`` s = −1.
    n_gyros : int
        Number of gyros n (eq 2.37).
    """

    inertia: float
    damping: float
    stiffness: float
    angular_momentum: float
    n_gyros: int = 1

    def __post_init__(self) -> None:
        for name in ("inertia", "stiffness"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(_BLOCK, name, value, "must be finite and > 0")
        if not (math.isfinite(self.damping) and self.damping >= 0):
            raise ParameterError(_BLOCK, "damping", self.damping, "must be finite and >= 0")
        if not math.isfinite(self.angular_momentum):
            raise ParameterError(_BLOCK, "angular_momentum", self.angular_momentum,
                                 "must be finite")
        if not (isinstance(self.n_gyros, int) and self.n_gyros >= 1):
            raise ParameterError(_BLOCK, "n_gyros", self.n_gyros, "must be an integer >= 1")

    @property
    def natural_frequency(self) -> float:
        """Undamped roll natural frequency ω₄₄ = √(C44/I44) [rad/s] (eq 2.19)."""
        return math.sqrt(self.stiffness / self.inertia)

    @property
    def damping_ratio(self) -> float:
        """Roll damping ratio B44 / (2√(C44·I44)) [-] (eq 2.21)."""
        return self.damping / (2.0 * math.sqrt(self.stiffness * self.inertia))

    def replace(self, **changes: Any) -> ShipPlant:
        """Copy with some coefficients changed (e.g. ``angular_momentum`` for another rpm)."""
        return dataclasses.replace(self, **changes)


def lqr_plant(plant: ShipPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Design matrices of eqs 4.23-4.25 derived properly (our sign convention).

    ``x = [phi, phi', alpha]``, ``u = alpha'``::

        A = [[0, 1, 0], [-C/I, -B/I, 0], [0, 0, 0]],   B = [0, -n L / I, 1]^T

    Parameters
    ----------
    plant : ShipPlant

    Returns
    -------
    A : ndarray, shape (3, 3)
    B : ndarray, shape (3, 1)
        For u = α' (τ_gyro = −n L α').
    Bw : ndarray, shape (3, 1)
        ``[0, 1/I, 0]ᵀ`` for the wave torque τ_wave.
    """
    inertia = plant.inertia
    a = np.array([
        [0.0, 1.0, 0.0],
        [-plant.stiffness / inertia, -plant.damping / inertia, 0.0],
        [0.0, 0.0, 0.0],
    ])
    b = np.array([[0.0], [-plant.n_gyros * plant.angular_momentum / inertia], [1.0]])
    bw = np.array([[0.0], [1.0 / inertia], [0.0]])
    return a, b, bw


def thesis_printed_plant(plant: ShipPlant) -> tuple[np.ndarray, np.ndarray]:
    """The state-space matrices exactly as eq 4.25 prints them.

    ``A = [[0, 1, 0], [−C44, −B44, 0], [0, I44, 0]]``, ``B = [0, L, 1]ᵀ`` (n·L with n gyros).
    The printed form is not dimensionally consistent (no division by I44, and a row
    α' = I44·φ' that contradicts u = α'); it is kept only to check what the thesis's own
    matrices give (controllability, LQR gains).
    """
    i, b, c = plant.inertia, plant.damping, plant.stiffness
    nl = plant.n_gyros * plant.angular_momentum
    A = np.array([[0.0, 1.0, 0.0], [-c, -b, 0.0], [0.0, i, 0.0]])
    B = np.array([[0.0], [nl], [1.0]])
    return A, B


# --------------------------------------------------------------------------- LQR
@dataclasses.dataclass(frozen=True)
class LQRDesign:
    """An LQR design u = −K x for x = [φ, φ', α], u = α' (result of :func:`lqr_design`).

    Attributes
    ----------
    gain : ndarray, shape (3,)
        K in our sign convention (``B = [0, −nL/I, 1]ᵀ``), whatever the design structure.
    thesis_gain : ndarray, shape (3,)
        The same gain in the thesis's sign convention (its printed B has +L): the roll and
        roll-rate entries change sign, the precession entry does not.
    riccati : ndarray, shape (3, 3)
        Stabilising solution P of the ARE (eq 4.26).
    closed_loop_poles : ndarray, shape (3,)
        Eigenvalues of A − B K of the structure designed on [rad/s].
    residual : float
        Relative Riccati residual, see :func:`riccati_residual`.
    """

    gain: np.ndarray
    thesis_gain: np.ndarray
    riccati: np.ndarray
    closed_loop_poles: np.ndarray
    residual: float

    # Names of the design tools' former result type, kept for one release.
    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the thesis's symbol
        """Deprecated name of :attr:`gain`."""
        return self.gain

    @property
    def K_thesis(self) -> np.ndarray:  # noqa: N802 - the thesis's symbol
        """Deprecated name of :attr:`thesis_gain`."""
        return self.thesis_gain

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the thesis's symbol
        """Deprecated name of :attr:`riccati`."""
        return self.riccati


#: Deprecated name of :class:`LQRDesign` (the controller's former result type).
LqrDesign = LQRDesign


def riccati_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray
                     ) -> float:
    """Relative residual of eq 4.26, ‖AᵀP + PA + Q − PBR⁻¹BᵀP‖_F / max(1, ‖Q‖_F, ‖AᵀP‖_F)."""
    R = np.atleast_2d(R)
    res = A.T @ P + P @ A + Q - P @ B @ np.linalg.solve(R, B.T @ P)
    scale = max(1.0, float(np.linalg.norm(Q)), float(np.linalg.norm(A.T @ P)))
    return float(np.linalg.norm(res) / scale)


def lqr_design(
    Q: Any,
    R: Any,
    plant: ShipPlant,
    *,
    structure: str = "derived",
) -> LQRDesign:
    """Solve the continuous LQR of eqs 4.26-4.27 for the design plant.

    Parameters
    ----------
    Q : array_like, shape (3,) or (3, 3)
        State weight (diagonal entries for [φ, φ', α] or the full matrix).
    R : float or array_like
        Input weight on α'.
    plant : ShipPlant
    structure : {"derived", "printed"}
        ``"derived"``: :func:`lqr_plant` (our convention, what the controller uses);
        ``"printed"``: :func:`thesis_printed_plant` (to compare with the thesis's numbers;
        its gain comes out in the thesis's convention and :attr:`LQRDesign.gain` is that gain
        turned into ours).

    Returns
    -------
    LQRDesign

    Raises
    ------
    ParameterError
        For a Q that is not 3x3 positive semidefinite, an R that is not a positive scalar, or
        an unknown ``structure``; scipy's ``LinAlgError`` / ``ValueError`` when the Riccati
        equation has no stabilising solution.

    Notes
    -----
    The Riccati equation is solved by :func:`scipy.linalg.solve_continuous_are` and
    K = R⁻¹BᵀP (what ``control.lqr`` computes when slycot is absent, to the bit). The third
    column of A is zero for both structures, so **K3 = √(Q33/R) exactly**, for any plant
    (what this says about Table 6.4: docs/report.md).
    """
    import scipy.linalg

    if structure == "derived":
        A, B, _ = lqr_plant(plant)
    elif structure == "printed":
        A, B = thesis_printed_plant(plant)
    else:
        raise ParameterError(_BLOCK, "structure", structure, "must be 'derived' or 'printed'")
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 1:
        Q = np.diag(Q)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if Q.shape != (3, 3) or np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) < -1e-14):
        raise ParameterError(_BLOCK, "Q", Q.tolist(), "must be a 3x3 positive semidefinite matrix")
    if R.shape != (1, 1) or not R[0, 0] > 0:
        raise ParameterError(_BLOCK, "R", R.tolist(), "must be a positive scalar")
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P).ravel()
    poles = np.linalg.eigvals(A - B @ K[None, :])
    ours = K if structure == "derived" else K * THESIS_SIGN
    return LQRDesign(
        gain=ours,
        thesis_gain=ours * THESIS_SIGN,
        riccati=P,
        closed_loop_poles=poles,
        residual=riccati_residual(A, B, Q, R, P),
    )


def lqr_gain(
    inertia: float,
    damping: float,
    stiffness: float,
    angular_momentum: float,
    n_gyros: int,
    q: tuple[float, float, float],
    r: float,
) -> np.ndarray:
    """Deprecated (one release): ``lqr_design(q, r, ShipPlant(...)).gain``."""
    import warnings

    warnings.warn("controller.lqr_gain is deprecated; use lqr_design(q, r, ShipPlant(...)).gain",
                  DeprecationWarning, stacklevel=2)
    plant = ShipPlant(inertia, damping, stiffness, angular_momentum, n_gyros)
    return lqr_design(q, r, plant).gain


# --------------------------------------------------------------------------- PV-PI
def pvpi_characteristic_polynomial(
    inertia: float, damping: float, stiffness: float, angular_momentum: float,
    kp: float, kv: float, kt: float, ki: float, ke: float, kei: float, n_gyros: int = 1,
) -> np.ndarray:
    """Closed-loop characteristic polynomial of the PV-PI realisation (ideal actuator).

    ``(I s^2 + B s + C)(s^2 + K_E s + K_EI) + n L s (K_V s + K_P)(K_T s + K_I)``.

    Returns
    -------
    ndarray, shape (5,)
        ``[a4, a3, a2, a1, a0]``.
    """
    ship = np.array([inertia, damping, stiffness])
    inner = np.array([1.0, ke, kei])
    gyro = n_gyros * angular_momentum * np.polymul([kv, kp], [kt, ki])
    return np.polyadd(np.polymul(ship, inner), np.polymul(gyro, [1.0, 0.0]))


def thesis_eq_4_17_polynomial(
    inertia: float, damping: float, stiffness: float, angular_momentum: float,
    kp: float, kv: float, kt: float, ki: float, ke: float, kei: float,
) -> np.ndarray:
    """Denominator of eq 4.17 exactly as printed (eqs 4.18-4.22), ``[a4, ..., a0]``."""
    big_l = angular_momentum
    return np.array([
        inertia,
        inertia * ke + damping,
        inertia * kei + damping * ke + stiffness + big_l * kt * kv,
        damping * kei + stiffness * ke + big_l * kt * kp + big_l * kv * ki,
        stiffness * kei + big_l * kp * ki,
    ])
