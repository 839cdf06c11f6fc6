"""The free-decay test (thesis Fig 4.8): the closed form of the uncontrolled linear roll and
the reference simulation from an initial heel.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["analytic_free_decay", "free_decay"]


# --------------------------------------------------------------------------- free decay
def analytic_free_decay(
    t: np.ndarray,
    inertia: float,
    damping: float,
    stiffness: float,
    initial_roll: float,
    initial_roll_rate: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form free decay of I φ'' + B φ' + C φ = 0 (eq 2.16 with τ = 0).

    Valid for under-, critically and over-damped cases (via the matrix exponential of the
    2×2 system, evaluated in closed form through the eigen-decomposition).

    Returns
    -------
    roll, roll_rate : ndarray
        φ(t) [rad], φ'(t) [rad/s].
    """
    t = np.asarray(t, dtype=float)
    wn = math.sqrt(stiffness / inertia)
    zeta = damping / (2.0 * math.sqrt(stiffness * inertia))
    x0, v0 = initial_roll, initial_roll_rate
    if zeta < 1.0 - 1e-12:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        sigma = zeta * wn
        a = x0
        b = (v0 + sigma * x0) / wd
        e = np.exp(-sigma * t)
        roll = e * (a * np.cos(wd * t) + b * np.sin(wd * t))
        rate = e * ((b * wd - sigma * a) * np.cos(wd * t) - (a * wd + sigma * b) * np.sin(wd * t))
    elif zeta <= 1.0 + 1e-12:
        e = np.exp(-wn * t)
        b = v0 + wn * x0
        roll = e * (x0 + b * t)
        rate = e * (b - wn * (x0 + b * t))
    else:
        r = wn * math.sqrt(zeta * zeta - 1.0)
        s1, s2 = -zeta * wn + r, -zeta * wn - r
        c1 = (v0 - s2 * x0) / (s1 - s2)
        c2 = x0 - c1
        roll = c1 * np.exp(s1 * t) + c2 * np.exp(s2 * t)
        rate = c1 * s1 * np.exp(s1 * t) + c2 * s2 * np.exp(s2 * t)
    return roll, rate


def free_decay(
    params: Any,
    stop_time: float = 20.0,
    *,
    initial_roll: float = math.radians(20.0),
    engine: str = "fast",
    **kwargs: Any,
) -> Any:
    """Free decay from ``initial_roll`` (default 20°, Fig 4.8) with no sea.

    Sets ``ship.initial_roll``, ``ship.initial_roll_rate = 0`` and ``wave.signal = "none"``
    and runs :func:`gyrostab.reference.simulate`; the controller is whatever ``params``
    says (use ``controller.mode = "off"`` for the uncontrolled decay).

    Returns
    -------
    gyrostab.reference.Result
    """
    from .. import reference

    p = params.with_overrides(
        {
            "ship.initial_roll": float(initial_roll),
            "ship.initial_roll_rate": 0.0,
            "wave.signal": "none",
        }
    )
    return reference.simulate(p, stop_time, engine=engine, **kwargs)
