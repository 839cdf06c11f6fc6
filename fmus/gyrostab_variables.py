"""FMI variable registry of the generic adapter: what a slave declares and how it is read.

:class:`VariableRegistry` registers the FMI variables of one block (value references in this
order: every Params field under its own name, causality ``parameter``; the inputs and outputs;
one ``local`` per block state, ``state.<name>``), keeps the getter/setter tables of the
Integer, Boolean and String callbacks, reads the parameters' start values from the FMU's
own ``modelDescription.xml`` and validates parameter changes before a step (errors logged
naming the variable). :func:`feedthrough_matrix` finds the direct feedthrough that
the FMU builder (``fmus/builder``) writes to ``<ModelStructure>``. The FMI step and the Real
hot path live in :mod:`gyrostab_slave`, FMU state snapshots in :mod:`gyrostab_fmu_state`.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, cast
from xml.etree import ElementTree

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status, Fmi2Variability

from gyrostab import signals
from gyrostab.block import ContinuousBlock, DiscreteBlock, SourceBlock
from gyrostab.errors import InputError, ParameterError
from gyrostab.schema import BlockParams, ParamInfo

__all__ = ["VariableInfo", "VariableRegistry", "feedthrough_matrix", "is_tunable"]


#: Relative size of the input perturbation used to detect direct feedthrough.
_PROBE_SIZE = 1e-3

#: modelDescription.xml start attribute -> Python value, by FMI type element.
_START_PARSERS: dict[str, Callable[[str], object]] = {
    "Real": float,
    "Integer": int,
    "Boolean": lambda text: text.strip().lower() in ("true", "1"),
    "String": str,
}


def is_tunable(info: ParamInfo) -> bool:
    """Whether a parameter may change between communication steps.

    Real parameters are tunable, except initial conditions (``initial_*``) and the sample
    period, which only act at initialisation (a changed sample period would break the
    integer sample counter). Integer, Boolean and String parameters are structural: fixed.
    """
    if info.kind != "real":
        return False
    return not (info.name.startswith("initial_") or info.name == "sample_period")


def feedthrough_matrix(
    block: ContinuousBlock | DiscreteBlock | SourceBlock,
    params: BlockParams,
    state: Sequence[float] | np.ndarray | None = None,
    *,
    trials: int = 4,
    seed: int = 20240601,
) -> np.ndarray:
    """Which outputs depend directly on which inputs, found by probing ``outputs``.

    Only a continuous block's ``outputs(t, x, u, p)`` can depend on ``u``; a discrete block's
    output is computed from its state and a source has no inputs. A dependency can vanish at
    special points (``-n L alpha' cos alpha`` does not change with ``alpha`` when
    ``alpha' = 0``, nor with anything while the flywheel is at rest), so the probe uses
    ``trials`` random states and inputs (seeded) around ``state`` and perturbs each input.

    Parameters
    ----------
    block : ContinuousBlock, DiscreteBlock or SourceBlock
    params : BlockParams
        The parameter record to evaluate ``outputs`` with.
    state : sequence of float, optional
        Centre of the random states (default ``block.initial_state(params)``).
    trials : int
        Number of random probe points.
    seed : int
        Seed of the probe points (the result is deterministic).

    Returns
    -------
    ndarray of bool, shape (n_outputs, n_inputs)
        ``True`` where output i changes when input j changes.
    """
    n_out = len(block.output_names)
    n_in = len(getattr(block, "input_names", ()))
    depends = np.zeros((n_out, n_in), dtype=bool)
    if type(block).__name__ != "ContinuousBlock" or n_in == 0:
        return depends
    continuous = cast(ContinuousBlock, block)  # by class name: see GyrostabSlave.__init__
    rng = np.random.default_rng(seed)
    start = continuous.initial_state(params) if state is None else state
    centre = np.asarray(start, dtype=float)
    for _ in range(trials):
        x = centre + rng.normal(size=centre.shape) * (np.abs(centre) + 1.0)
        u = rng.normal(size=n_in) * 0.5
        base = np.asarray(continuous.outputs(0.0, x, u, params), dtype=float)
        for j in range(n_in):
            probe = u.copy()
            probe[j] += _PROBE_SIZE * max(1.0, abs(probe[j]))
            y = np.asarray(continuous.outputs(0.0, x, probe, params), dtype=float)
            depends[:, j] |= y != base
    return depends


class VariableInfo:
    """Description of one FMI variable of a slave (what the FMU builder writes to XML).

    Attributes
    ----------
    name : str
        FMI variable name.
    value_reference : int
        FMI value reference.
    kind : {"real", "integer", "boolean", "string"}
    causality : {"parameter", "input", "output", "local"}
    variability : {"fixed", "tunable", "continuous", "discrete"}
    unit : str
        SI unit in FMI notation, ``""`` if dimensionless or not a Real.
    description : str
    start : object or None
        Start value (parameters and inputs), ``None`` for calculated variables.
    minimum, maximum : float or None
        Range of a parameter.
    """

    name: str
    value_reference: int
    kind: str
    causality: str
    variability: str
    unit: str
    description: str
    start: object
    minimum: float | None
    maximum: float | None

    __slots__ = (
        "name",
        "value_reference",
        "kind",
        "causality",
        "variability",
        "unit",
        "description",
        "start",
        "minimum",
        "maximum",
    )

    def __init__(self, **fields: Any) -> None:
        for key in self.__slots__:
            setattr(self, key, fields.get(key))

    def __repr__(self) -> str:
        return f"VariableInfo({self.name!r}, vr={self.value_reference}, {self.causality})"


class VariableRegistry(Fmi2Slave):
    """The FMI variables of a :class:`gyrostab_slave.GyrostabSlave` and their non-Real callbacks.

    :meth:`_register_variables` (called once by the slave's constructor) registers every
    variable with pythonfmu and fills :attr:`variable_info` and the value-reference tables.
    """

    # set by the slave's constructor (gyrostab_slave.GyrostabSlave) before registration
    block: ContinuousBlock | DiscreteBlock | SourceBlock
    params_class: type[BlockParams]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_names: tuple[str, ...]
    _kind: str
    _param_values: dict[str, object]
    _init_values: dict[str, object]
    _params: BlockParams
    _failure: str | None
    _params_dirty: bool
    _pending: bool
    _initialized: bool
    _outputs_stale: bool
    _feedthrough: bool
    _inputs: list[float]
    _outputs: list[float]
    _state: list[float]
    _bad_input: tuple[str, float] | None
    _time: float

    def start_params(self) -> BlockParams:
        """The parameters' start values, from the FMU's own ``modelDescription.xml``.

        Read from ``resources/modelDescription.xml`` (the builder's copy: hosts need not
        unpack the top-level file); without it, :meth:`default_params`.

        Raises
        ------
        gyrostab.errors.ParameterError
            A start value that is missing or invalid for the block (naming it).
        """
        model_description = (
            pathlib.Path(self.resources) / "modelDescription.xml" if self.resources else None
        )
        if model_description is None or not model_description.is_file():
            return self.default_params()
        names = set(self.params_class.names())
        values: dict[str, object] = {}
        root = ElementTree.parse(model_description).getroot()
        for variable in root.iter("ScalarVariable"):
            name = variable.get("name")
            if name is None or variable.get("causality") != "parameter" or name not in names:
                continue
            for kind in variable:
                start = kind.get("start")
                if start is not None:
                    values[name] = _START_PARSERS[kind.tag](start)
        return self.params_class.from_dict(values)

    def _register_variables(self, defaults: BlockParams) -> None:
        """Register all FMI variables (start values of the parameters: ``defaults``)."""
        self.variable_info: list[VariableInfo] = []
        self._real_get: dict[int, Callable[[], float]] = {}
        self._real_set: dict[int, Callable[[float], None]] = {}
        self._int_get: dict[int, Callable[[], int]] = {}
        self._int_set: dict[int, Callable[[int], None]] = {}
        self._bool_get: dict[int, Callable[[], bool]] = {}
        self._bool_set: dict[int, Callable[[bool], None]] = {}
        self._str_get: dict[int, Callable[[], str]] = {}
        self._str_set: dict[int, Callable[[str], None]] = {}
        signals = set(self.input_names) | set(self.output_names)
        clash = sorted(signals & set(self.params_class.names()))
        if clash:  # FMI variable names must be unique
            raise ValueError(
                f"{self.block.name}: parameter(s) {', '.join(clash)} named like a signal"
            )
        for info in self.params_class.info():
            self._register_parameter(info, defaults)
        for index, name in enumerate(self.input_names):
            self._register_input(index, name)
        for index, name in enumerate(self.output_names):
            self._register_output(index, name)
        for index, name in enumerate(self.state_names):
            self._register_state(index, name)
        # hot path of get_real / set_real: value reference -> index, no per-variable closure
        vr_of = {v.name: v.value_reference for v in self.variable_info}
        self._input_index = {vr_of[name]: i for i, name in enumerate(self.input_names)}
        self._output_index = {vr_of[name]: i for i, name in enumerate(self.output_names)}

    # ------------------------------------------------------------------ registration
    _TYPES: ClassVar[dict[str, type]] = {
        "real": Real,
        "integer": Integer,
        "boolean": Boolean,
        "string": String,
    }

    def _add(
        self,
        kind: str,
        getter: Callable[[], Any],
        setter: Callable[[Any], None] | None,
        **fields: Any,
    ) -> None:
        causality = getattr(Fmi2Causality, fields["causality"])
        variability = getattr(Fmi2Variability, fields["variability"])
        initial = None
        if fields["causality"] in ("output", "local"):
            initial = Fmi2Initial.calculated
        var = self._TYPES[kind](
            fields["name"],
            causality=causality,
            variability=variability,
            initial=initial,
            description=fields.get("description") or None,
            getter=getter,
            setter=setter,
        )
        self.register_variable(var, nested=False)
        vr = var.value_reference
        tables: dict[str, tuple[dict[int, Any], dict[int, Any]]] = {
            "real": (self._real_get, self._real_set),
            "integer": (self._int_get, self._int_set),
            "boolean": (self._bool_get, self._bool_set),
            "string": (self._str_get, self._str_set),
        }
        table_get, table_set = tables[kind]
        table_get[vr] = getter
        if setter is not None:
            table_set[vr] = setter
        self.variable_info.append(VariableInfo(value_reference=vr, kind=kind, **fields))

    def _register_parameter(self, info: ParamInfo, defaults: BlockParams) -> None:
        name = info.name
        convert: Callable[[Any], Any] = {
            "real": float,
            "integer": int,
            "boolean": bool,
            "string": str,
        }[info.kind]

        def getter() -> Any:
            return convert(self._param_values[name])

        def setter(value: Any) -> None:
            self._param_values[name] = value
            self._params_dirty = True
            self._pending = True
            if not self._initialized:
                self._outputs_stale = True

        description = info.description
        if info.choices:
            description = f"{description} (one of: {', '.join(info.choices)})"
        self._add(
            info.kind,
            getter,
            setter,
            name=name,
            causality="parameter",
            variability="tunable" if is_tunable(info) else "fixed",
            unit=info.unit if info.kind == "real" else "",
            description=description,
            start=getattr(defaults, name),
            minimum=None if info.exclusive_minimum else info.minimum,
            maximum=info.maximum,
        )

    def _register_input(self, index: int, name: str) -> None:
        # self._inputs is looked up at call time: set_fmu_state replaces the array.
        def getter() -> float:
            return float(self._inputs[index])

        def setter(value: float) -> None:
            self._inputs[index] = value
            if value - value != 0.0:  # NaN or +-inf
                self._bad_input = (name, value)
                self._pending = True
            if self._feedthrough:
                self._outputs_stale = True

        self._add(
            "real",
            getter,
            setter,
            name=name,
            causality="input",
            variability="continuous",
            unit=self.signal_unit(name),
            description=self.signal_description(name, "input"),
            start=0.0,
        )

    def _register_output(self, index: int, name: str) -> None:
        def getter() -> float:
            if self._outputs_stale:
                self._refresh_outputs(self._time)
            return self._outputs[index]

        self._add(
            "real",
            getter,
            None,
            name=name,
            causality="output",
            variability="discrete" if self._kind == "discrete" else "continuous",
            unit=self.signal_unit(name),
            description=self.signal_description(name, "output"),
            start=None,
        )

    def _register_state(self, index: int, name: str) -> None:
        def getter() -> float:
            return float(self._state[index])

        self._add(
            "real",
            getter,
            None,
            name=f"state.{name}",
            causality="local",
            variability="discrete" if self._kind == "discrete" else "continuous",
            unit=self.signal_unit(name),
            description=f"internal state {name} of block {self.block.name}",
            start=None,
        )

    # ------------------------------------------------------------------ metadata
    def signal_unit(self, name: str) -> str:
        """SI unit of an input/output/state name (:mod:`gyrostab.signals`)."""
        return signals.unit(name)

    def signal_description(self, name: str, causality: str) -> str:
        """One-line description of an input or output (:mod:`gyrostab.signals`)."""
        return signals.description(name) or f"{causality} {name} of block {self.block.name}"

    # ------------------------------------------------------------------ errors, parameter changes
    def _fail(self, message: str) -> None:
        """Log ``message`` as an FMI error and refuse every later step."""
        self._failure = message
        self._pending = True
        self.log(message, status=Fmi2Status.error)

    @property
    def failure(self) -> str | None:
        """The message of the error that stopped this instance, or ``None``."""
        return self._failure

    def _validate(self) -> BlockParams | None:
        """Build the Params record from the current values; log and return None if invalid."""
        try:
            record = self.params_class.from_dict(self._param_values)
        except ParameterError as error:
            self._fail(str(error))
            return None
        except (TypeError, ValueError) as error:  # should not happen: Params raises the above
            self._fail(f"{self.block.name}: invalid parameters: {error}")
            return None
        return record

    def _apply_pending(self, t: float) -> bool:
        """Handle parameter changes, bad inputs and failures before a step."""
        if self._failure is not None:
            self.log(
                f"{self.block.name}: instance is in error state ({self._failure}); "
                f"do_step at t = {t:.6g} s refused",
                status=Fmi2Status.error,
            )
            return False
        if self._bad_input is not None:
            name, value = self._bad_input
            self._fail(str(InputError(self.block.name, name, value, t)))
            return False
        if self._params_dirty:
            for info in self.params_class.info():
                name = info.name
                if not is_tunable(info) and self._param_values[name] != self._init_values[name]:
                    self._fail(
                        str(
                            ParameterError(
                                self.block.name,
                                name,
                                self._param_values[name],
                                "is not tunable: it cannot change after initialisation",
                            )
                        )
                    )
                    return False
            record = self._validate()
            if record is None:
                return False
            self._params = record
            self._params_dirty = False
        self._pending = False
        return True

    # ------------------------------------------------------------------ non-Real callbacks
    def _bad_type(self, vr: int, kind: str) -> TypeError:
        return TypeError(f"Variable with valueReference={vr} is not of type {kind}!")

    def get_integer(self, vrs: list[int]) -> list[int]:  # noqa: D102
        try:
            return [self._int_get[vr]() for vr in vrs]
        except KeyError as error:
            raise self._bad_type(error.args[0], "Integer") from None

    def set_integer(self, vrs: list[int], values: list[int]) -> None:  # noqa: D102
        for vr, value in zip(vrs, values, strict=True):
            try:
                self._int_set[vr](int(value))
            except KeyError:
                raise self._bad_type(vr, "Integer") from None

    def get_boolean(self, vrs: list[int]) -> list[bool]:  # noqa: D102
        try:
            return [self._bool_get[vr]() for vr in vrs]
        except KeyError as error:
            raise self._bad_type(error.args[0], "Boolean") from None

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:  # noqa: D102
        for vr, value in zip(vrs, values, strict=True):
            try:
                self._bool_set[vr](bool(value))
            except KeyError:
                raise self._bad_type(vr, "Boolean") from None

    def get_string(self, vrs: list[int]) -> list[str]:  # noqa: D102
        try:
            return [self._str_get[vr]() for vr in vrs]
        except KeyError as error:
            raise self._bad_type(error.args[0], "String") from None

    def set_string(self, vrs: list[int], values: list[str]) -> None:  # noqa: D102
        for vr, value in zip(vrs, values, strict=True):
            try:
                self._str_set[vr](str(value))
            except KeyError:
                raise self._bad_type(vr, "String") from None
