"""Controllability and LQR design on the linear plant (thesis §4.4, eqs 4.26–4.27, Table 6.4).

Gains are for u = −K·[φ, φ', α] in our sign convention (τ_gyro = −n L α'); the thesis's
convention flips the roll entries (:attr:`LQRDesign.K_thesis`). Bad weights raise
:class:`~gyrostab.errors.ParameterError` naming the block ``"analysis"``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import control as ct
import numpy as np
import scipy.linalg

from ..errors import ParameterError
from .linear_plant import ShipPlant, linear_plant, lqr_plant, thesis_printed_plant

__all__ = [
    "Controllability",
    "controllability",
    "LQRDesign",
    "lqr_design",
    "riccati_residual",
    "table_6_4",
    "lqr_closed_loop",
]

_BLOCK = "analysis"


# --------------------------------------------------------------------------- controllability
@dataclasses.dataclass(frozen=True)
class Controllability:
    """Result of the Kalman rank test.

    Attributes
    ----------
    rank : int
        Numerical rank of W = [B, AB, A²B, ...] (SVD, tolerance ``tol``).
    n_states : int
    singular_values : ndarray
        Singular values of W, descending.
    determinant : float or None
        det W for a single-input system (the structural quantity; None otherwise).
    tol : float
        Rank tolerance used: max(shape)·eps·σ_max (MATLAB ``rank`` default).
    """

    rank: int
    n_states: int
    singular_values: np.ndarray
    determinant: float | None
    tol: float

    @property
    def controllable(self) -> bool:
        """True if the rank equals the number of states."""
        return self.rank == self.n_states


def controllability(A: Any, B: Any = None) -> Controllability:
    """Kalman controllability test of (A, B).

    Parameters
    ----------
    A : array_like or control.StateSpace
        State matrix, or a state-space system (its first input column(s) ``B`` are used when
        ``B`` is not given).
    B : array_like, optional
        Input matrix.

    Returns
    -------
    Controllability

    Notes
    -----
    For :func:`lqr_plant`, with β = B/I, γ = C/I and b = −nL/I::

        W = [B, AB, A²B] = [[0, b, −βb], [b, −βb, (β² − γ)b], [1, 0, 0]],
        det W = −γ·b² = −(C44/I44)·(nL/I44)²,

    independent of B44: controllable whenever C44 ≠ 0 and L ≠ 0. The thesis's "uncontrollable
    with B44 = 0" (§4.4) does not reproduce; the variants checked: docs/report.md.
    """
    if isinstance(A, ct.StateSpace):
        sys = A
        A = np.asarray(sys.A, dtype=float)
        B = np.asarray(sys.B, dtype=float) if B is None else np.asarray(B, dtype=float)
    else:
        A = np.asarray(A, dtype=float)
        if B is None:
            raise ParameterError(_BLOCK, "B", None, "input matrix required")
        B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n:
        raise ParameterError(_BLOCK, "A", A.shape, f"A must be square and match B {B.shape}")
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    W = np.hstack(blocks)
    sv = np.linalg.svd(W, compute_uv=False)
    tol = max(W.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)
    rank = int(np.sum(sv > tol))
    det = float(np.linalg.det(W)) if W.shape[0] == W.shape[1] else None
    return Controllability(rank=rank, n_states=n, singular_values=sv, determinant=det, tol=tol)


# --------------------------------------------------------------------------- LQR
@dataclasses.dataclass(frozen=True)
class LQRDesign:
    """An LQR design u = −K x for x = [φ, φ', α], u = α'.

    Attributes
    ----------
    K : ndarray, shape (3,)
        Gain in our sign convention.
    K_thesis : ndarray, shape (3,)
        The same gain in the thesis's sign convention (its printed B has +L): the roll and
        roll-rate entries change sign, the precession entry does not.
    P : ndarray, shape (3, 3)
        Stabilising solution of the ARE (eq 4.26).
    closed_loop_poles : ndarray
        Eigenvalues of A − B K [rad/s].
    residual : float
        Relative Riccati residual, see :func:`riccati_residual`.
    """

    K: np.ndarray
    K_thesis: np.ndarray
    P: np.ndarray
    closed_loop_poles: np.ndarray
    residual: float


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
    """Solve the continuous LQR of eqs 4.26–4.27 for the design plant.

    Parameters
    ----------
    Q : array_like, shape (3,) or (3, 3)
        State weight (diagonal entries for [φ, φ', α] or the full matrix).
    R : float or array_like
        Input weight on α'.
    plant : ShipPlant
    structure : {"derived", "printed"}
        ``"derived"``: :func:`lqr_plant` (our convention, used by the controller);
        ``"printed"``: :func:`thesis_printed_plant` (to compare with the thesis's numbers).

    Returns
    -------
    LQRDesign

    Notes
    -----
    The third column of A is zero for both structures, so **K3 = √(Q33/R) exactly**, for
    any plant (what this says about Table 6.4: docs/report.md).
    """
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
    if structure == "derived":
        K_thesis = K * np.array([-1.0, -1.0, 1.0])
    else:
        K_thesis = K.copy()
    return LQRDesign(
        K=K,
        K_thesis=K_thesis,
        P=P,
        closed_loop_poles=poles,
        residual=riccati_residual(A, B, Q, R, P),
    )


def table_6_4(plant: ShipPlant, *, structure: str = "derived") -> list[dict[str, Any]]:
    """Recompute every Table 6.4 row from the controller data sets ``lqr_exp1``…``lqr_exp5``.

    Each row's Q/R come from :func:`gyrostab.parameters.load` (``q_roll``, ``q_roll_rate``,
    ``q_precession``, ``r_rate``) and the thesis K from the set's ``k_roll``, ``k_roll_rate``,
    ``k_precession`` (stored in our sign convention).

    Returns
    -------
    list of dict
        Keys ``set``, ``Q`` (3 diagonal entries), ``R``, ``K`` (ours), ``K_thesis_convention``,
        ``K_thesis_printed`` (the thesis's numbers, its convention), ``residual``,
        ``stable`` (all closed-loop poles in the open left half plane).
    """
    from .. import parameters

    rows = []
    for i in range(1, 6):
        name = f"lqr_exp{i}"
        c = parameters.load("controller", name)
        q = [c.q_roll, c.q_roll_rate, c.q_precession]
        design = lqr_design(q, c.r_rate, plant, structure=structure)
        thesis_ours = np.array([c.k_roll, c.k_roll_rate, c.k_precession], dtype=float)
        rows.append(
            {
                "set": name,
                "Q": q,
                "R": c.r_rate,
                "K": design.K,
                "K_thesis_convention": design.K_thesis,
                "K_thesis_printed": thesis_ours * np.array([-1.0, -1.0, 1.0]),
                "residual": design.residual,
                "stable": bool(np.all(design.closed_loop_poles.real < 0)),
            }
        )
    return rows



def lqr_closed_loop(plant: ShipPlant, K: Sequence[float], **plant_options: Any) -> ct.StateSpace:
    """Closed loop of :func:`linear_plant` under u = −K·[φ, φ', α] (measured states).

    ``plant_options`` are :func:`linear_plant`'s keywords (actuator, sensor lag).

    Returns
    -------
    control.StateSpace
        Input ``tau_wave``; outputs ``roll``, ``roll_rate``, ``precession`` (measured).
    """
    sys = linear_plant(plant, **plant_options)
    gain = np.asarray(K, dtype=float).reshape(1, 3)
    ctrl = ct.ss([], [], [], -gain, inputs=sys.output_labels, outputs="rate_cmd", name="lqr")
    return ct.interconnect(
        [sys, ctrl], inputs="tau_wave", outputs=sys.output_labels, name="closed_loop"
    )
