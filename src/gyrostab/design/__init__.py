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
  "uncontrollable with B44 = 0" does *not* reproduce), :func:`lqr_design` and
  :class:`LQRDesign` (the one LQR design, defined with the design plant in
  :mod:`gyrostab.controller.design`, which the controller block uses too), :func:`table_6_4`
  (LQR gains per Table 6.4 row vs the thesis K), :func:`lqr_closed_loop`.
* :mod:`~gyrostab.design.transfer` — closed-loop roll transfer functions :func:`eq_4_15`,
  :func:`pvpi_transfer_function` (our realisation of eq 4.16), :func:`eq_4_16_printed`,
  :func:`eq_4_17_printed`, :func:`closed_loop_roll`; :func:`bode_data`,
  :func:`root_locus_over_momentum` (Figs 5.10 / 5.11).
* :mod:`~gyrostab.design.free_decay` — :func:`analytic_free_decay`, :func:`free_decay`: the
  20° free-decay test (Fig 4.8).

All quantities SI, angles in radians.

The names are loaded on first use (PEP 562 ``__getattr__``), so importing a submodule such as
:mod:`gyrostab.design.metrics` does not import python-control (about 1 s of start-up that
``python -m cosim run`` does not need). ``linear_plant`` and ``free_decay`` are each a module
and a function of that module; as attributes of this package they are the functions, also
after the submodules were imported.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

#: The submodule each re-exported name comes from.
_SOURCES = {
    "free_decay": ("analytic_free_decay", "free_decay"),
    "linear_plant": ("ShipPlant", "linear_plant", "lqr_plant", "plant_from_params",
                     "thesis_printed_plant"),
    "lqr": ("Controllability", "LQRDesign", "controllability", "lqr_closed_loop", "lqr_design",
            "riccati_residual", "table_6_4"),
    "transfer": ("bode_data", "closed_loop_roll", "eq_4_15", "eq_4_16_printed",
                 "eq_4_17_printed", "is_stable", "pvpi_transfer_function",
                 "root_locus_over_momentum"),
}
_MODULE_OF = {name: module for module, names in _SOURCES.items() for name in names}


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


class _Package(types.ModuleType):
    """This package's module type: the import system binds a submodule as an attribute of
    its package when it loads it; for the two names that are a function too, the function is
    kept (or loaded on first use)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _MODULE_OF and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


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

