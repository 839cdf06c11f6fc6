"""Stability margins of the linearised loop, broken at the rate command, and their robustness.

The loop of :mod:`gyrostab.design.spectral` (ship + gyro + motor from the blocks' own
functions, the controller's linear realisation, the one-sample Padé delay) is cut between the
controller's output and the drive's input. With ``P(s)`` the plant from the applied rate
command to the controller's inputs ``[roll, roll_rate, precession]``, ``K(s)`` the controller
from those inputs to its command and ``D(s)`` the Padé delay, the loop transfer in the
negative-feedback convention is::

    L(s) = −K(s) P(s) D(s)        (return difference 1 + L; the closed loop is u = K P D u)

Figures of one loop (:class:`Margins`):

* gain margin: at every phase crossover (``L`` real and negative) the factor ``k = −1/L`` that
  would put ``1 + kL`` through zero; the margin is the smallest ``|20 log10 k|`` [dB] (an
  increase or a reduction of the loop gain, whichever is closer);
* phase margin: at every gain crossover (``|L| = 1``) ``180° − |∠L|`` (∠L in (−180°, 180°]:
  the phase lag or lead that would put ``L`` on −1 there), the smallest [deg]; a loop whose
  Nyquist curve crosses the unit circle in the right half plane (a pure damping loop, e.g.
  body-state control near the roll resonance) has more than 90° there;
* disk margin (symmetric, skew 0; Seiler, Packard & Gahinet 2020): ``α = 2 / max|(1 − L)/(1 +
  L)|``; the loop tolerates simultaneous gain and phase changes in the disk of gain
  ``(1 − α/2)/(1 + α/2) .. (1 + α/2)/(1 − α/2)`` and phase ``± 2 atan(α/2)``;
* ``stable``: every closed-loop pole in the open left half plane (the plant's open loop has
  no pole in the right half plane: the ship is damped, the drive's speed loop is stable, and
  the gimbal angle and the PV-PI integrators are poles at 0, so margins read from the
  crossings are the Nyquist margins of a stable loop).

:func:`ship_variations` gives the nominal ship and the ship with ``I44 + A44``, ``B44`` and
``C44`` each at ``1 ± spread`` and all eight corners; :class:`MarginScreen` evaluates a
controller on all of them (the plants' frequency responses are computed once).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ParameterError
from . import spectral

__all__ = [
    "Margins",
    "plant_response",
    "controller_response",
    "loop_transfer",
    "loop_margins",
    "margins",
    "ship_variations",
    "MarginScreen",
    "worst",
    "FREQUENCIES",
]

_NAME = "margins"
#: Frequency grid of the margins [rad/s]: 0.01-10⁴ rad/s (the rig's loop crosses over at
#: 10-20 rad/s and reaches −180° at 100-300 rad/s), 800 points (1.7 % spacing; a crossing is
#: interpolated linearly: tests/design/test_margins.py checks the thesis LQR's margins
#: against a grid 8 times finer).
FREQUENCIES = np.geomspace(1e-2, 1e4, 800)


@dataclasses.dataclass(frozen=True)
class Margins:
    """Margins of one loop (module docstring). Frequencies [rad/s]; ``inf`` when the loop
    has no crossover of that kind on the grid."""

    gain_margin_db: float
    gain_crossover_frequency: float
    phase_margin_deg: float
    phase_crossover_frequency: float
    disk_margin: float
    sensitivity_peak: float
    stable: bool

    @property
    def disk_gain_margin_db(self) -> float:
        """Gain margin [dB] of the disk (simultaneous with :attr:`disk_phase_margin_deg`)."""
        a = self.disk_margin
        return math.inf if a >= 2.0 else 20.0 * math.log10((1.0 + a / 2.0) / (1.0 - a / 2.0))

    @property
    def disk_phase_margin_deg(self) -> float:
        """Phase margin [deg] of the disk."""
        return math.degrees(2.0 * math.atan(self.disk_margin / 2.0))


def plant_response(plant: spectral.PlantModel, omega: np.ndarray) -> np.ndarray:
    """``P(jω)``: applied rate command → ``[roll, roll_rate, precession]``, shape (n_f, 3)."""
    n = plant.a.shape[0]
    mats = 1j * omega[:, None, None] * np.eye(n)[None] - plant.a[None]
    rhs = np.broadcast_to(plant.b[:, 0].astype(complex), (omega.size, n))[..., None]
    return np.linalg.solve(mats, rhs)[..., 0] @ plant.measure.T


def controller_response(realisation: tuple[np.ndarray, ...], omega: np.ndarray) -> np.ndarray:
    """``K(jω)``: ``[roll, roll_rate, precession]`` → rate command of a
    :func:`gyrostab.design.spectral.controller_realisation`, shape (n_f, 3)."""
    ac, bc, cc, dc = realisation
    k = np.broadcast_to(dc[0].astype(complex), (omega.size, 3)).copy()
    if ac.size:
        n = ac.shape[0]
        mats = 1j * omega[:, None, None] * np.eye(n)[None] - ac[None]
        states = np.linalg.solve(mats, np.broadcast_to(bc.astype(complex),
                                                       (omega.size, *bc.shape)))
        k += np.einsum("j,fjk->fk", cc[0], states)
    return k


def loop_transfer(plant_jw: np.ndarray, controller_jw: np.ndarray, omega: np.ndarray,
                  delay: float) -> np.ndarray:
    """``L(jω) = −K P D`` (module docstring) from :func:`plant_response` and
    :func:`controller_response` on ``omega``; ``delay`` [s] of the Padé term."""
    s = 1j * omega
    pade = (1.0 - s * delay / 2.0) / (1.0 + s * delay / 2.0)
    return -np.sum(controller_jw * plant_jw, axis=1) * pade


def _margins_rows(loop_jw: np.ndarray, omega: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray]:
    """Gain margin [dB], its frequency, phase margin [deg], its frequency, disk margin and
    sensitivity peak of every row of ``loop_jw`` (n_rows, n_f); crossings interpolated
    linearly between grid points (only there are angles and logarithms taken)."""
    shape = (loop_jw.shape[0], loop_jw.shape[1] - 1)
    im = loop_jw.imag
    # phase crossovers: Im L changes sign with Re L < 0 there
    rows, cols = np.nonzero(im[:, :-1] * im[:, 1:] < 0.0)
    f = im[rows, cols] / (im[rows, cols] - im[rows, cols + 1])
    re = loop_jw.real[rows, cols] + f * (loop_jw.real[rows, cols + 1]
                                         - loop_jw.real[rows, cols])
    left = re < 0.0
    gm = np.full(shape, np.inf)
    w_gm = np.full(shape, np.inf)
    gm[rows[left], cols[left]] = np.abs(20.0 * np.log10(-1.0 / re[left]))
    w_gm[rows[left], cols[left]] = _between(omega, cols[left], f[left])
    # gain crossovers: |L| crosses 1
    log_mag = np.log(np.abs(loop_jw))
    rows, cols = np.nonzero(log_mag[:, :-1] * log_mag[:, 1:] < 0.0)
    f = log_mag[rows, cols] / (log_mag[rows, cols] - log_mag[rows, cols + 1])
    z = loop_jw[rows, cols] + f * (loop_jw[rows, cols + 1] - loop_jw[rows, cols])
    pm = np.full(shape, np.inf)
    w_pm = np.full(shape, np.inf)
    pm[rows, cols] = np.abs(np.degrees(np.angle(-z)))
    w_pm[rows, cols] = _between(omega, cols, f)
    one_plus = 1.0 + loop_jw
    disk = 2.0 / np.max(np.abs((1.0 - loop_jw) / one_plus), axis=1)
    peak = np.max(1.0 / np.abs(one_plus), axis=1)
    return (*_row_minimum(gm, w_gm), *_row_minimum(pm, w_pm), disk, peak)


def _between(omega: np.ndarray, cols: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Frequencies a fraction ``f`` of the way from ``omega[cols]`` to ``omega[cols + 1]``."""
    return omega[cols] + f * (omega[cols + 1] - omega[cols])


def _row_minimum(figure: np.ndarray, where: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise minimum of ``figure`` and ``where`` at it (``inf`` where a row is)."""
    j = np.argmin(figure, axis=1)
    rows = np.arange(figure.shape[0])
    return figure[rows, j], where[rows, j]


def loop_margins(loop_jw: np.ndarray, omega: np.ndarray, stable: bool) -> Margins:
    """:class:`Margins` of a loop transfer on ``omega`` (crossings interpolated linearly)."""
    return _rows_to_margins(_margins_rows(np.atleast_2d(loop_jw), omega), [stable])[0]


def _rows_to_margins(rows: tuple[np.ndarray, ...], stable: Sequence[bool]) -> list[Margins]:
    gm, w_gm, pm, w_pm, disk, peak = rows
    return [Margins(gain_margin_db=float(gm[i]), gain_crossover_frequency=float(w_pm[i]),
                    phase_margin_deg=float(pm[i]), phase_crossover_frequency=float(w_gm[i]),
                    disk_margin=float(disk[i]), sensitivity_peak=float(peak[i]),
                    stable=bool(stable[i])) for i in range(gm.size)]


def margins(params: Any, controller: Any | None = None,
            omega: np.ndarray = FREQUENCIES) -> Margins:
    """:class:`Margins` of ``params``'s plant closed by ``controller`` (default its own)."""
    controller = params.controller if controller is None else controller
    plant = spectral.plant_model(params)
    real = spectral.controller_realisation(controller)
    loop = spectral.closed_loop(plant, controller, realisation=real)
    l_jw = loop_transfer(plant_response(plant, omega), controller_response(real, omega), omega,
                         float(controller.sample_period))
    return loop_margins(l_jw, omega, loop.stable)


def ship_variations(params: Any, spread: float = 0.2) -> list[tuple[str, Any]]:
    """``(label, params)``: the nominal ship, ``I44 + A44`` (``inertia``), ``B44``
    (``damping``) and ``C44`` (``stiffness``) each at ``1 ± spread`` alone, and the eight
    corners of the box (15 ships; only the nominal one for ``spread = 0``). The controller's
    design plant stays the nominal ship's (``design_plant_from_ship`` off in the variations):
    this is the real ship departing from the design.

    Raises
    ------
    ParameterError
        ``spread`` outside [0, 1).
    """
    if not (math.isfinite(spread) and 0.0 <= spread < 1.0):
        raise ParameterError(_NAME, "ship_spread", spread, "must be in [0, 1)")
    out = [("nominal", params)]
    if spread == 0.0:
        return out
    # the controller stays as designed for the nominal ship (its design plant does not follow)
    params = params.replace("controller", design_plant_from_ship=False)
    names = ("inertia", "damping", "stiffness")
    ship = params.ship
    for name in names:
        for sign in (-1, 1):
            scaled = {name: getattr(ship, name) * (1.0 + sign * spread)}
            out.append((f"{name} {sign * spread:+.0%}", params.replace("ship", **scaled)))
    for signs in itertools.product((-1, 1), repeat=3):
        scaled = {n: getattr(ship, n) * (1.0 + s * spread) for n, s in zip(names, signs,
                                                                              strict=True)}
        label = " ".join(f"{n[0].upper()}{s * spread:+.0%}" for n, s in zip(names, signs,
                                                                            strict=True))
        out.append((label, params.replace("ship", **scaled)))
    return out


class MarginScreen:
    """Margins of controllers on a set of ships (:func:`ship_variations`); the plants and their
    frequency responses are made once, and every ship is evaluated in one array operation.

    Parameters
    ----------
    params : SystemParams
    spread : float
        Relative change of the ship's inertia, damping and stiffness (0.2 = ±20 %).
    omega : ndarray
        Frequency grid [rad/s].
    """

    def __init__(self, params: Any, spread: float = 0.2,
                 omega: np.ndarray = FREQUENCIES) -> None:
        self.omega = np.asarray(omega, dtype=float)
        self.labels: list[str] = []
        plants = []
        for label, p in ship_variations(params, spread):
            self.labels.append(label)
            plants.append(spectral.plant_model(p))
        self.nominal = plants[0]
        # the ships differ in the plant's state matrix only (rows of the ship's states)
        self.deltas = np.array([pl.a - self.nominal.a for pl in plants])
        self.responses = np.array([plant_response(pl, self.omega) for pl in plants])

    def evaluate(self, controller: Any,
                 realisation: tuple[np.ndarray, ...] | None = None,
                 nominal_loop: spectral.ClosedLoop | None = None) -> list[Margins]:
        """:class:`Margins` of ``controller`` on every ship (the order of :attr:`labels`);
        ``nominal_loop`` is its closed loop on the nominal ship when the caller has it."""
        real = spectral.controller_realisation(controller) if realisation is None \
            else realisation
        loop = nominal_loop if nominal_loop is not None else spectral.closed_loop(
            self.nominal, controller, realisation=real)
        n_p = self.nominal.a.shape[0]
        a = np.repeat(loop.a[None], len(self.labels), axis=0)
        a[:, :n_p, :n_p] += self.deltas
        stable = [bool(np.all(spectral.dynamic_poles(poles).real < 0.0))
                  for poles in np.linalg.eigvals(a)]
        k_jw = controller_response(real, self.omega)
        s = 1j * self.omega
        tau = float(controller.sample_period)
        pade = (1.0 - s * tau / 2.0) / (1.0 + s * tau / 2.0)
        l_jw = -np.einsum("fk,nfk->nf", k_jw, self.responses) * pade[None, :]
        return _rows_to_margins(_margins_rows(l_jw, self.omega), stable)


def worst(margins_list: Sequence[Margins]) -> dict[str, float]:
    """Smallest gain, phase and disk margin over a list (and whether all loops are stable)."""
    return {"gain_margin_db": min(m.gain_margin_db for m in margins_list),
            "phase_margin_deg": min(m.phase_margin_deg for m in margins_list),
            "disk_margin": min(m.disk_margin for m in margins_list),
            "stable": float(all(m.stable for m in margins_list))}
