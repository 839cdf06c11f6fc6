"""Fixed-step integrators used inside co-simulation steps.

These advance a :class:`~gyrostab.block.ContinuousBlock` over one communication step with
the inputs held constant. The monolithic reference (:mod:`gyrostab.reference`) does *not* use
them: it integrates with :func:`scipy.integrate.solve_ivp` so that it is an independent oracle.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["rk4_step", "substeps"]


def substeps(h: float, max_substep: float) -> int:
    """Number of equal sub-steps so that none exceeds ``max_substep``.

    Parameters
    ----------
    h : float
        Communication step [s], > 0.
    max_substep : float
        Largest allowed internal step [s], > 0.
    """
    return max(1, int(math.ceil(h / max_substep - 1e-9)))


def rk4_step(
    f: Callable[[float, np.ndarray, np.ndarray, object], np.ndarray],
    t: float,
    x: np.ndarray,
    u: np.ndarray,
    p: object,
    h: float,
    n: int = 1,
) -> np.ndarray:
    """Advance ``dx/dt = f(t, x, u, p)`` from ``t`` to ``t + h`` with ``n`` classical RK4 steps.

    Parameters
    ----------
    f : callable
        Right-hand side ``(t, x, u, p) -> dx/dt``.
    t : float
        Start time [s].
    x : ndarray
        State at ``t``.
    u : ndarray
        Inputs, held constant over the step.
    p : object
        Parameters passed through to ``f``.
    h : float
        Step length [s].
    n : int
        Number of sub-steps.

    Returns
    -------
    ndarray
        State at ``t + h`` (global error O((h/n)^4)).
    """
    dt = h / n
    x = np.asarray(x, dtype=float)
    for i in range(n):
        ti = t + i * dt
        k1 = f(ti, x, u, p)
        k2 = f(ti + 0.5 * dt, x + 0.5 * dt * k1, u, p)
        k3 = f(ti + 0.5 * dt, x + 0.5 * dt * k2, u, p)
        k4 = f(ti + dt, x + dt * k3, u, p)
        x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
