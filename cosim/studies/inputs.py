"""Command-line values shared by the design commands (``tune``, ``size``): seas and a ship's
size. Each bad value is a :class:`cosim.errors.UsageError` naming the option.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..errors import UsageError

__all__ = ["SEA_HELP", "MAX_HS", "MAX_PERIOD", "parse_sea", "SHIP_SIZE_FIELDS",
           "parse_ship_size"]

#: Largest significant wave height [m] and period [s] of a design sea (beyond any ocean's).
MAX_HS, MAX_PERIOD = 50.0, 100.0

SEA_HELP = ("thesis (the base set's sea) | tp (its period read as the peak period Tp) | ssN "
            "(Table 2.1 code N) | SPECTRUM:HS:T (Hs [m], period [s]: T1 for ittc/issc, Tp "
            "otherwise); any of them *G for the disturbance gain T_M = G (thesis*1.25)")


def parse_sea(text: str, base_wave: Any, length_scale: float = 1.0,
              option: str = "--sea", base_name: str = "thesis sea") -> Any:
    """A :class:`gyrostab.design.tuning.SeaState` from one ``--sea`` value (:data:`SEA_HELP`).

    ``ssN`` takes the base set's spectrum, Froude-scaled by ``length_scale``; ``thesis`` is
    the base set's sea, named ``base_name``.

    Raises
    ------
    UsageError
        A value of none of these forms (naming ``option``).
    """
    from gyrostab.design import tuning
    from gyrostab.errors import ParameterError

    raw = text
    text = text.strip().lower()
    gain = None
    if "*" in text:
        text, _, factor = text.partition("*")
        try:
            gain = float(factor)
        except ValueError:
            raise UsageError(f"{option} {raw!r}: the gain after '*' must be a number") from None
        if not (math.isfinite(gain) and gain > 0):
            raise UsageError(f"{option} {raw!r}: the gain T_M must be > 0")
    label = f" T_M {gain:g}" if gain is not None else ""
    try:
        if text == "thesis":
            return tuning.sea_state(base_wave, name=base_name + label, gain=gain)
        if text == "tp":
            if base_wave.spectrum not in tuning.MEAN_PERIOD_SPECTRA:
                raise UsageError(f"{option} {raw!r}: the base sea ({base_wave.spectrum}) "
                                 "already takes the peak period")
            return tuning.sea_state(base_wave, spectrum="pm", period=float(base_wave.t1),
                                    name="Tp reading" + label, gain=gain)
        if text.startswith("ss") and text[2:].isdigit():
            return tuning.sea_state(base_wave, code=int(text[2:]), length_scale=length_scale,
                                    gain=gain)
        parts = text.split(":")
        if len(parts) == 3:
            try:
                hs, period = float(parts[1]), float(parts[2])
            except ValueError:
                raise UsageError(f"{option} {raw!r}: Hs and T must be numbers") from None
            if not 0 < hs <= MAX_HS:  # a calm sea has nothing to design for; 1e308 overflows
                raise UsageError(f"{option} {raw!r}: Hs = {hs:g} m must be > 0 and at most "
                                 f"{MAX_HS:g} m")
            if not 0 < period <= MAX_PERIOD:
                raise UsageError(f"{option} {raw!r}: T = {period:g} s must be > 0 and at "
                                 f"most {MAX_PERIOD:g} s")
            return tuning.sea_state(base_wave, spectrum=parts[0], hs=hs, period=period,
                                    gain=gain)
    except ParameterError as exc:
        raise UsageError(f"{option} {raw!r}: {exc}") from None
    raise UsageError(f"{option} {raw!r}: expected thesis, tp, ssN (Table 2.1) or "
                     "SPECTRUM:HS:T, optionally *GAIN")


#: ``--ship-size`` fields and their units.
SHIP_SIZE_FIELDS = {"length": "m", "beam": "m", "draft": "m", "displacement": "kg", "gm": "m"}


def parse_ship_size(text: str, option: str = "--ship-size") -> dict[str, float]:
    """``length=L,beam=B,draft=T,displacement=KG,gm=GM`` as a dict of floats (SI), each
    field exactly once, each value a finite number > 0
    (:func:`cosim.command_options.key_values`).

    Raises
    ------
    UsageError
        A malformed item, an unknown, repeated or missing field, or a bad value.
    """
    from ..command_options import key_values

    try:
        return key_values(option, SHIP_SIZE_FIELDS)(text)
    except argparse.ArgumentTypeError as exc:
        units = ", ".join(f"{k} [{u}]" for k, u in SHIP_SIZE_FIELDS.items())
        raise UsageError(f"{option} {exc} ({units})") from None
