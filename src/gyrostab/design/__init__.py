"""Linear model and design of the rig: plant, controllability, LQR, closed loops, free decay.

One topic, the linearised ship + gyro model and the designs made on it; system
identification from measured responses is :mod:`gyrostab.design.identification`.

Everything here works on the *linearised* ship + gyro model of physics.md §1.2 / thesis
eqs 2.37–2.38 and 4.23–4.25 with cos α ≈ 1 (our sign convention, docs/ARCHITECTURE.md)::

    I44 φ'' + B44 φ' + C44 φ = τ_wave − n·L·α'        (roll, Gyro.tau_roll = −n L α' cos α)
    α' = commanded precession rate (ideal actuator), or the actuator's response to it

with L = J_spin·Ω [N·m·s]. States x = [φ, φ', α] (roll [rad], roll rate [rad/s], precession
[rad]), control input u = α' [rad/s], disturbance input τ_wave [N·m]. The LQR law is u = −K x.

Modules (each name is re-exported here as ``gyrostab.design.<name>``)
-----------------------------------------------------------------------
* :mod:`~gyrostab.design.linear_plant` — :class:`ShipPlant`, :func:`plant_from_params`, the
  state-space models :func:`lqr_plant`, :func:`thesis_printed_plant`, :func:`linear_plant`
  (optional first-order or DC-motor actuator, first-order sensor).
* :mod:`~gyrostab.design.lqr` — :func:`controllability` (Kalman rank test; why the thesis's
  "uncontrollable with B44 = 0" does *not* reproduce), :func:`lqr_design`, :func:`table_6_4`
  (LQR gains per Table 6.4 row vs the thesis K), :func:`lqr_closed_loop`.
* :mod:`~gyrostab.design.transfer` — closed-loop roll transfer functions :func:`eq_4_15`,
  :func:`pvpi_transfer_function` (our realisation of eq 4.16), :func:`eq_4_16_printed`,
  :func:`eq_4_17_printed`, :func:`closed_loop_roll`; :func:`bode_data`,
  :func:`root_locus_over_momentum` (Figs 5.10 / 5.11).
* :mod:`~gyrostab.design.free_decay` — :func:`analytic_free_decay`, :func:`free_decay`: the
  20° free-decay test (Fig 4.8).

All quantities SI, angles in radians.
"""

from __future__ import annotations

from .free_decay import analytic_free_decay, free_decay
from .linear_plant import (
    ShipPlant,
    linear_plant,
    lqr_plant,
    plant_from_params,
    thesis_printed_plant,
)
from .lqr import (
    Controllability,
    LQRDesign,
    controllability,
    lqr_closed_loop,
    lqr_design,
    riccati_residual,
    table_6_4,
)
from .transfer import (
    bode_data,
    closed_loop_roll,
    eq_4_15,
    eq_4_16_printed,
    eq_4_17_printed,
    is_stable,
    pvpi_transfer_function,
    root_locus_over_momentum,
)

__all__ = [
    "ShipPlant",
    "plant_from_params",
    "lqr_plant",
    "thesis_printed_plant",
    "linear_plant",
    "Controllability",
    "controllability",
    "LQRDesign",
    "lqr_design",
    "riccati_residual",
    "table_6_4",
    "eq_4_15",
    "pvpi_transfer_function",
    "eq_4_16_printed",
    "eq_4_17_printed",
    "closed_loop_roll",
    "lqr_closed_loop",
    "is_stable",
    "bode_data",
    "root_locus_over_momentum",
    "analytic_free_decay",
    "free_decay",
]

