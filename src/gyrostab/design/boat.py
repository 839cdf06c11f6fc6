"""A boat and its design sea from the data a yard has: roll coefficients and sea periods.

Roll coefficients (thesis §2.1, eqs 2.17-2.21; :mod:`gyrostab.ship.estimates`):

* ``C44 = m g GM`` (eq 2.20) from the displacement mass m [kg] and GM [m];
* the total roll inertia ``I44 + A44`` [kg·m²], in this order of preference: given
  (``roll_inertia``), from the natural roll period T44 [s] as ``C44 (T44 / 2π)²`` (eq 2.19
  solved for the inertia), or estimated from the beam B as ``1.3 m (0.4 B)²`` (eqs 2.17-2.18:
  radius of gyration 0.4 B, added inertia 0.3 I44);
* ``B44 = 2 β_d √(C44 (I44 + A44))`` (eq 2.21) from the damping ratio β_d.

With length, beam and draft the block coefficient ``m / (ρ L B T)`` is checked to lie in
[0.2, 0.95] (a typing error in one of them, or a displacement in tonnes, shows there).

Sea periods: a yard may quote a sea by its peak period Tp, its mean period T1 = 2π m0/m1 or
its zero-crossing period Tz = 2π √(m0/m2). The spectra take Tp (PM, Bretschneider, JONSWAP)
or T1 (ITTC, ISSC); :func:`spectrum_period` finds the value of the spectrum's own period that
gives the quoted one (spectral moments on a fine grid, :func:`scipy.optimize.brentq`), so the
sea is the one quoted whichever period was given.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.optimize

from .. import ship as ship_block
from .. import wave as wave_block
from ..errors import ParameterError

__all__ = [
    "RHO_SEA",
    "PERIOD_KINDS",
    "ship_from_data",
    "apply_ship",
    "sea_periods",
    "spectrum_period",
]

_NAME = "boat"
RHO_SEA = 1025.0  # kg/m³
#: The periods a sea can be quoted by: peak, mean (m0/m1), zero-crossing (m0/m2).
PERIOD_KINDS = ("tp", "t1", "tz")
_MEAN_PERIOD_SPECTRA = ("ittc", "issc")


def _positive(name: str, value: float | None, *, allow_zero: bool = False) -> None:
    if value is None:
        return
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ParameterError(_NAME, name, value,
                             "must be a finite number " + (">= 0" if allow_zero else "> 0"))


def ship_from_data(displacement: float, gm: float, *, roll_period: float | None = None,
                   roll_inertia: float | None = None, beam: float | None = None,
                   length: float | None = None, draft: float | None = None,
                   damping_ratio: float = 0.1) -> dict[str, Any]:
    """Roll coefficients of a boat (module docstring), SI units.

    Returns ``inertia`` (I44 + A44) [kg·m²], ``damping`` B44 [N·m·s/rad], ``stiffness``
    C44 [N·m/rad], ``gm`` [m], ``natural_period`` [s], ``natural_frequency`` [rad/s],
    ``damping_ratio``, ``inertia_source`` (which input gave the inertia) and
    ``block_coefficient`` (None without length, beam and draft).

    Raises
    ------
    ParameterError
        A non-positive or non-finite input, both ``roll_period`` and ``roll_inertia``, none of
        ``roll_period`` / ``roll_inertia`` / ``beam``, or a block coefficient outside
        [0.2, 0.95].
    """
    for name, value in (("displacement", displacement), ("gm", gm),
                        ("roll_period", roll_period), ("roll_inertia", roll_inertia),
                        ("beam", beam), ("length", length), ("draft", draft)):
        _positive(name, value)
    _positive("damping_ratio", damping_ratio, allow_zero=True)
    if roll_period is not None and roll_inertia is not None:
        raise ParameterError(_NAME, "roll_inertia", roll_inertia,
                             "give the roll period or the roll inertia, not both")
    stiffness = ship_block.hydrostatic_stiffness(float(displacement), float(gm))
    if roll_inertia is not None:
        inertia, source = float(roll_inertia), "given"
    elif roll_period is not None:
        inertia, source = stiffness * (roll_period / (2.0 * math.pi)) ** 2, "roll period"
    elif beam is not None:
        inertia = ship_block.estimate_from_size(float(displacement), float(beam),
                                                float(gm))["inertia"]
        source = "beam (eqs 2.17-2.18)"
    else:
        raise ParameterError(_NAME, "roll_period", None,
                             "the roll inertia needs the roll period, the roll inertia or the "
                             "beam")
    cb = None
    if length is not None and beam is not None and draft is not None:
        cb = displacement / (RHO_SEA * length * beam * draft)
        if not 0.2 <= cb <= 0.95:
            raise ParameterError(_NAME, "displacement", displacement,
                                 f"block coefficient m/(rho L B T) = {cb:.3f} is outside "
                                 "[0.2, 0.95]: check length, beam, draft and displacement "
                                 "(in kg)")
    omega = math.sqrt(stiffness / inertia)
    return {"inertia": inertia, "stiffness": stiffness,
            "damping": ship_block.roll_damping(float(damping_ratio), stiffness, inertia),
            "gm": float(gm), "natural_frequency": omega, "natural_period": 2 * math.pi / omega,
            "damping_ratio": float(damping_ratio), "inertia_source": source,
            "block_coefficient": cb}


def apply_ship(params: Any, coefficients: dict[str, Any], displacement: float) -> Any:
    """``params`` with the ship of ``coefficients`` (:func:`ship_from_data`) and the wave's
    ship mass and GM (the controller's LQR design plant follows the ship,
    ``controller.design_plant_from_ship``; the GZ area of the nonlinear model kept at
    GM θv²/3, the rig set's choice)."""
    c = coefficients
    theta_v = float(params.ship.vanishing_angle)
    out = params.replace("ship", inertia=c["inertia"], damping=c["damping"],
                         stiffness=c["stiffness"], gm=c["gm"],
                         gz_area=c["gm"] * theta_v**2 / 3.0)
    return out.replace("wave", ship_mass=float(displacement), gm=float(c["gm"]))


def _omega_grid(wave: Any) -> np.ndarray:
    # wide enough for the moments of every spectrum of the block: m2 of PM converges slowly
    # (its tail is ω⁻⁵, ω² S ~ ω⁻³); beyond 200 rad/s lies 2e-5 of m2 of an 8 s sea
    del wave
    return np.geomspace(0.02, 200.0, 20000)


def sea_periods(wave: Any) -> dict[str, float]:
    """``{"tp", "t1", "tz"}`` [s] of the wave block's elevation spectrum (numerical moments on
    a 20 000-point grid; Tp from the parabola through the grid's peak)."""
    omega = _omega_grid(wave)
    s = wave_block.elevation_spectrum(omega, wave)
    i = min(max(int(np.argmax(s)), 1), omega.size - 2)
    # vertex of the parabola through the three log-spaced points around the grid's peak
    x, y = np.log(omega[i - 1:i + 2]), s[i - 1:i + 2]
    den = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
    a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / den
    b = (x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])) / den
    peak = float(np.exp(-b / (2 * a))) if a < 0 else float(omega[i])
    return {"tp": 2 * math.pi / peak, "t1": wave_block.mean_period(s, omega),
            "tz": wave_block.zero_crossing_period(s, omega)}


def spectrum_period(wave: Any, period: float, kind: str) -> tuple[str, float]:
    """``(key, value)``: the wave block's own period parameter (``"tp"`` or ``"t1"``, by its
    spectrum) that makes the sea's ``kind`` period (:data:`PERIOD_KINDS`) equal ``period``
    [s]. ``wave`` gives the spectrum and its shape (Hs, γ).

    Raises
    ------
    ParameterError
        An unknown ``kind`` or a non-positive ``period``.
    """
    _positive("period", period)
    if kind not in PERIOD_KINDS:
        raise ParameterError(_NAME, "period_kind", kind,
                             f"must be one of {', '.join(PERIOD_KINDS)}")
    key = "t1" if wave.spectrum in _MEAN_PERIOD_SPECTRA else "tp"
    if kind == key:
        return key, float(period)

    def error(log_value: float) -> float:
        return sea_periods(wave.replace(**{key: math.exp(log_value)}))[kind] - period

    # every period of these spectra is within a factor 2 of the others
    lo, hi = math.log(period / 3.0), math.log(period * 3.0)
    return key, float(math.exp(scipy.optimize.brentq(error, lo, hi, xtol=1e-10)))
