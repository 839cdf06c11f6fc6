"""Ship roll coefficients estimated from geometry: the test rig (eqs 4.11, 4.13) and a ship's
size (eqs 2.17-2.21). Re-exported by :mod:`gyrostab.ship`.
"""

from __future__ import annotations

import math

from ..schema import RigGeometry
from ..units import G

__all__ = ["rig_inertia", "rig_stiffness", "estimate_from_size", "hydrostatic_stiffness",
           "roll_damping"]


def rig_inertia(rig: RigGeometry) -> float:
    """Theoretical roll inertia of the test rig about the metacentre axis (thesis eq 4.11).

    ``I44 = (m3 + m2) r11² + m1 g11² + J1₁₁ + J3₁₁ + J2₁₁`` with Tables 3.1/3.2; gives
    0.86185 kg·m² (the thesis's Table 5.5 prints 0.8615, 0.04 % lower).

    Parameters
    ----------
    rig : RigGeometry
        Masses [kg], inertia tensors [kg·m²] and lengths [m] (:func:`gyrostab.parameters.rig`).
    """
    return (
        (rig.m3 + rig.m2) * rig.r11**2
        + rig.m1 * rig.g11**2
        + rig.J1[0][0]
        + rig.J3[0][0]
        + rig.J2[0][0]
    )


def rig_stiffness(rig: RigGeometry, g: float = G) -> float:
    """Theoretical pendulum stiffness of the test rig (thesis eq 4.13).

    ``C44 = g [(m2 + m3) r11 + m1 g11]``. We use standard gravity g = 9.80665 m/s²
    (:data:`gyrostab.units.G`): C44 = 30.954 N·m/rad; with g = 9.81 it would be 30.965
    (+0.034 %). The thesis's Table 5.5 prints 30.94 (our value is 0.045 % higher).

    Parameters
    ----------
    rig : RigGeometry
        Rig masses [kg] and lengths [m].
    g : float
        Gravitational acceleration [m/s²].
    """
    return g * ((rig.m2 + rig.m3) * rig.r11 + rig.m1 * rig.g11)


def estimate_from_size(
    mass: float,
    beam: float,
    gm: float,
    natural_frequency: float | None = None,
    damping_ratio: float = 0.1,
) -> dict[str, float]:
    """Estimate roll coefficients from a ship's size (thesis eqs 2.17-2.21).

    ``I44 = m (0.4 B)²`` (2.17), ``A44 = 0.3 I44`` (2.18),
    ``C44 = ω44² (I44 + A44)`` (2.19) if ``natural_frequency`` is given, else
    ``C44 = m g GM`` (2.20), and ``B44 = 2 β_d √(C44 (I44 + A44))`` (2.21).

    Parameters
    ----------
    mass : float
        Displacement mass m [kg], > 0.
    beam : float
        Beam L_BM [m], > 0.
    gm : float
        Transverse metacentric height GM [m], > 0.
    natural_frequency : float, optional
        Undamped natural roll frequency ω44 [rad/s].
    damping_ratio : float
        Roll damping ratio β_d (thesis: "generally around 0.1").

    Returns
    -------
    dict
        ``{"inertia": I44 + A44, "damping": B44, "stiffness": C44, "gm": GM}`` in SI units,
        ready for ``ShipParams.replace(**result)``.

    Raises
    ------
    ParameterError
        If an argument is not positive (``damping_ratio`` may be 0).
    """
    from ..errors import ParameterError

    for name, value in (("mass", mass), ("beam", beam), ("gm", gm)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ParameterError("ship", name, value, "must be a finite number > 0")
    if natural_frequency is not None and not (
        math.isfinite(natural_frequency) and natural_frequency > 0
    ):
        raise ParameterError("ship", "natural_frequency", natural_frequency, "must be > 0")
    if not (math.isfinite(damping_ratio) and damping_ratio >= 0):
        raise ParameterError("ship", "damping_ratio", damping_ratio, "must be >= 0")
    rigid_inertia = mass * (0.4 * beam) ** 2
    total_inertia = 1.3 * rigid_inertia  # I44 + A44 with A44 = 0.3 I44
    if natural_frequency is not None:
        stiffness = natural_frequency**2 * total_inertia
    else:
        stiffness = hydrostatic_stiffness(mass, gm)
    damping = roll_damping(damping_ratio, stiffness, total_inertia)
    return {"inertia": total_inertia, "damping": damping, "stiffness": stiffness, "gm": gm}


def hydrostatic_stiffness(mass: float, gm: float) -> float:
    """Roll restoring stiffness ``C44 = m g GM`` [N.m/rad] (thesis eq 2.20) of a displacement
    mass [kg] and a metacentric height [m]."""
    return mass * G * gm


def roll_damping(damping_ratio: float, stiffness: float, inertia: float) -> float:
    """Linear roll damping ``B44 = 2 β_d √(C44 (I44 + A44))`` [N.m.s/rad] (thesis eq 2.21) of
    a damping ratio, a stiffness [N.m/rad] and the total roll inertia [kg.m2]."""
    return 2.0 * damping_ratio * math.sqrt(stiffness * inertia)
