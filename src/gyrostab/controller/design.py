"""Linear design of the controller: the LQR of eqs 4.23-4.27 and the PV-PI loop polynomials.

Pure functions of the design plant's numbers (no block parameters); the controller block
(:mod:`gyrostab.controller`) uses :func:`lqr_design` for ``lqr_from_design`` and re-exports
every name here. Signs: the physical ones of docs/ARCHITECTURE.md (``B = [0, -n L / I, 1]^T``);
the polynomials are derived in the controller module's docstring.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "LqrDesign",
    "lqr_plant",
    "lqr_design",
    "lqr_gain",
    "pvpi_characteristic_polynomial",
    "thesis_eq_4_17_polynomial",
]


class LqrDesign(NamedTuple):
    """Result of :func:`lqr_design`.

    Attributes
    ----------
    gain : ndarray, shape (3,)
        K in ``u = -K x``.
    riccati : ndarray, shape (3, 3)
        Stabilising solution P of eq 4.26.
    closed_loop_poles : ndarray, shape (3,)
        Eigenvalues of ``A - B K`` [rad/s].
    a : ndarray, shape (3, 3)
    b : ndarray, shape (3, 1)
    """

    gain: np.ndarray
    riccati: np.ndarray
    closed_loop_poles: np.ndarray
    a: np.ndarray
    b: np.ndarray


def lqr_plant(
    inertia: float, damping: float, stiffness: float, angular_momentum: float, n_gyros: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Linear design plant of eqs 4.23-4.25 with the physical sign of the gyro torque.

    ``x = [phi, phi', alpha]``, ``u = alpha'``::

        A = [[0, 1, 0], [-C/I, -B/I, 0], [0, 0, 0]],   B = [0, -n L / I, 1]^T

    Parameters
    ----------
    inertia : float
        I44 [kg.m2].
    damping : float
        B44 [N.m.s/rad].
    stiffness : float
        C44 [N.m/rad].
    angular_momentum : float
        L [N.m.s].
    n_gyros : int
        n.

    Returns
    -------
    (ndarray (3, 3), ndarray (3, 1))
        ``(A, B)``.
    """
    a = np.array([
        [0.0, 1.0, 0.0],
        [-stiffness / inertia, -damping / inertia, 0.0],
        [0.0, 0.0, 0.0],
    ])
    b = np.array([[0.0], [-n_gyros * angular_momentum / inertia], [1.0]])
    return a, b


def lqr_design(
    inertia: float,
    damping: float,
    stiffness: float,
    angular_momentum: float,
    n_gyros: int,
    q: tuple[float, float, float],
    r: float,
) -> LqrDesign:
    """LQR design of eqs 4.26-4.27 on :func:`lqr_plant` with ``Q = diag(q)``, ``R = r``.

    Returns
    -------
    LqrDesign
        Gain K (``u = -K x``), Riccati solution P and the closed-loop poles.
    """
    import control

    a, b = lqr_plant(inertia, damping, stiffness, angular_momentum, n_gyros)
    k, s, e = control.lqr(a, b, np.diag(np.asarray(q, dtype=float)), np.array([[float(r)]]))
    return LqrDesign(np.asarray(k, dtype=float).ravel(), np.asarray(s, dtype=float),
                     np.asarray(e), a, b)


def lqr_gain(
    inertia: float,
    damping: float,
    stiffness: float,
    angular_momentum: float,
    n_gyros: int,
    q: tuple[float, float, float],
    r: float,
) -> np.ndarray:
    """The gain K (shape (3,), ``u = -K x``) of :func:`lqr_design`."""
    return lqr_design(inertia, damping, stiffness, angular_momentum, n_gyros, q, r).gain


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
