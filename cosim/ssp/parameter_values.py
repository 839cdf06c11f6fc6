"""Values given by the user for a run, converted once to the variables' FMI types.

``convert_value`` turns a Python value into the variable's base type (Real: finite float;
Integer: a whole number within FMI's 32 bits; Boolean: bool or ``"true"``/``"false"``/
``"1"``/``"0"``; String);
``run_parameter_values`` merges a named SSP parameter set with ``"instance.variable"``
overrides. Errors are :class:`gyrostab.errors.ParameterError` naming the instance and the
variable.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

from gyrostab.errors import ParameterError

from .system import System, fmi_integer

__all__ = ["ParamValue", "convert_value", "run_parameter_values"]

ParamValue = float | int | str | bool


def convert_value(inst: str, var: str, base_type: str, value: Any) -> Any:
    """``value`` as the FMI base type ``base_type`` of ``inst.var`` (see the module docstring).

    Raises
    ------
    ParameterError
        A value of the wrong type, or a non-finite Real.
    """
    try:
        if base_type == "Real":
            if isinstance(value, bool):
                raise TypeError
            v = float(value)
            if not math.isfinite(v):
                raise ParameterError(inst, var, value, "must be finite")
            return v
        if base_type == "Integer":
            if isinstance(value, bool):
                raise TypeError
            if isinstance(value, numbers.Integral):
                whole = int(value)
            else:  # "7", 7.0: exactly a whole number, or refused
                real = float(value)
                if not real.is_integer():
                    raise TypeError
                whole = int(real)
            try:
                return fmi_integer(whole)
            except ValueError as exc:
                raise ParameterError(inst, var, value, str(exc).partition(" is ")[2]) from None
        if base_type == "Boolean":
            if isinstance(value, str):
                low = value.strip().lower()
                if low not in ("true", "false", "1", "0"):
                    raise TypeError
                return low in ("true", "1")
            if value not in (0, 1, True, False):
                raise TypeError
            return bool(value)
        return str(value)
    except ParameterError:
        raise
    except (TypeError, ValueError):
        raise ParameterError(inst, var, value, f"must be a {base_type} value") from None


def run_parameter_values(
    system: System, parameter_set: str | None, params: Mapping[str, ParamValue] | None
) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The typed values a run writes: ``({instance: {variable: value}}, components without
    the named set)``. ``params`` (``"instance.variable"`` -> value) override the set's values.

    Raises
    ------
    ParameterError
        Unknown instance or variable, a variable that is not a parameter or an input, a
        constant, or a value of the wrong type.
    """
    sysm = system
    values = sysm.parameter_values(parameter_set)
    without_set = [c for c in sysm.components if parameter_set and c not in values]
    for qualified, value in (params or {}).items():
        inst, _, var = str(qualified).partition(".")
        comp = sysm.components.get(inst)
        if comp is None:
            raise ParameterError(inst, var, value, f"no instance {inst!r} in the system")
        v = comp.variables.get(var)
        if v is None:
            raise ParameterError(inst, var, value, f"instance {inst!r} has no such variable")
        if v.causality not in ("parameter", "input"):
            raise ParameterError(inst, var, value,
                                 f"causality {v.causality!r} cannot be set")
        if v.variability == "constant":
            raise ParameterError(inst, var, value, "is a constant")
        values.setdefault(inst, {})[var] = convert_value(inst, var, v.base_type, value)
    return values, without_set
