"""Controllability and the LQR on the linear plant (thesis §4.4, eqs 4.26–4.27, Table 6.4).

The LQR design itself (:func:`lqr_design`, :class:`LQRDesign`, :func:`riccati_residual`) is
the one of :mod:`gyrostab.controller.design`, re-exported here; this module adds the Kalman
rank test, the Table 6.4 rows and the closed loop under a gain. Gains are for
u = −K·[φ, φ', α] in our sign convention (τ_gyro = −n L α'); the thesis's convention flips
the roll entries (:attr:`LQRDesign.thesis_gain`). Bad input raises
:class:`~gyrostab.errors.ParameterError` naming the block ``"analysis"``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import control as ct
import numpy as np

from ..controller.design import THESIS_SIGN, LQRDesign, lqr_design, riccati_residual
from ..errors import ParameterError
from .linear_plant import ShipPlant, linear_plant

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


# --------------------------------------------------------------------------- Table 6.4
def table_6_4(plant: ShipPlant, *, structure: str = "derived") -> list[dict[str, Any]]:
    """Recompute every Table 6.4 row from the controller data sets ``lqr_exp1``…``lqr_exp5``.

    Each row's Q/R come from :func:`gyrostab.parameters.load` (``q_roll``, ``q_roll_rate``,
    ``q_precession``, ``r_rate``) and the thesis K from the set's ``k_roll``, ``k_roll_rate``,
    ``k_precession`` (stored in our sign convention).

    Returns
    -------
    list of dict
        Keys ``set``, ``Q`` (3 diagonal entries), ``R``, ``K`` (ours), ``K_thesis_convention``
        (ours in the thesis's sign),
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
                "K": design.gain,
                "K_thesis_convention": design.thesis_gain,
                "K_thesis_printed": thesis_ours * THESIS_SIGN,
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
