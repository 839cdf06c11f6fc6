"""FMI/SSP unit definitions: SI base-unit exponents of the unit strings the blocks declare."""

from __future__ import annotations

import re
from xml.etree import ElementTree as ET

__all__ = ["unit_exponents", "unit_element"]


#: SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) of the unit symbols we use.
_SYMBOLS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "g": {"kg": 1},  # scaled by factor 1e-3, see _FACTORS
    "m": {"m": 1},
    "s": {"s": 1},
    "A": {"A": 1},
    "K": {"K": 1},
    "mol": {"mol": 1},
    "cd": {"cd": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "Hz": {"s": -1},
    "C": {"A": 1, "s": 1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
}
_FACTORS = {"g": 1e-3}
_TOKEN = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def unit_exponents(unit: str) -> tuple[dict[str, int], float] | None:
    """SI base-unit exponents and factor of an FMI-style unit string.

    The notation is Modelica's: factors joined by ``.``, one optional ``/`` for the
    denominator, integer exponents written after the symbol (``"kg.m2"``, ``"rad/s2"``,
    ``"N.m.s/rad"``). ``"1"`` and ``""`` are dimensionless.

    Parameters
    ----------
    unit : str

    Returns
    -------
    (dict, float) or None
        Exponents by base unit (zero entries dropped) and the scale factor to SI; ``None`` if
        a symbol is unknown or the syntax is not understood (e.g. ``"1/sqrt(Hz)"``).
    """
    if unit in ("", "1"):
        return {}, 1.0
    numerator, _, denominator = unit.partition("/")
    exponents: dict[str, int] = {}
    factor = 1.0
    for part, sign in ((numerator, 1), (denominator, -1)):
        if not part or part == "1":
            continue
        for token in part.split("."):
            match = _TOKEN.match(token)
            if match is None or match.group(1) not in _SYMBOLS:
                return None
            power = sign * int(match.group(2) or 1)
            for base, exponent in _SYMBOLS[match.group(1)].items():
                exponents[base] = exponents.get(base, 0) + exponent * power
            factor *= _FACTORS.get(match.group(1), 1.0) ** power
    return {k: v for k, v in exponents.items() if v != 0}, factor


def unit_element(tag: str, name: str, *, ssc: bool = False) -> ET.Element:
    """``<Unit name><BaseUnit .../></Unit>`` (FMI) or ``ssc:Unit``/``ssc:BaseUnit`` (SSP).

    A unit without integer SI exponents (the sensor noise densities ``rad/s/Hz0.5`` and
    ``m/s2/Hz0.5``) gets no ``BaseUnit``: FMI 2.0 allows that, SSP 1.0 does not, so the SSD
    leaves such units off its connectors (see :func:`ssd_document`).
    """
    unit = ET.Element(tag, {"name": name})
    parsed = unit_exponents(name)
    if parsed is None:
        return unit
    exponents, factor = parsed
    attributes = {k: str(v) for k, v in exponents.items()}
    if factor != 1.0:
        attributes["factor"] = repr(factor)
    ET.SubElement(unit, "ssc:BaseUnit" if ssc else "BaseUnit", attributes)
    return unit
