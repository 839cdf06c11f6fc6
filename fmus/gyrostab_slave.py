"""Generic pythonfmu adapter: one FMI 2.0 co-simulation slave per gyrostab block.

The six FMU scripts (``Wave.py`` ... ``Controller.py``) are one-line subclasses of
:class:`GyrostabSlave` naming their block. Everything else is read from the block's
descriptor (``gyrostab.<block>.BLOCK``) and its parameter dataclass, so this module holds
**no model equations**: ``do_step`` delegates to the block's scalar fast path made once per
parameter record and step size (``BLOCK.stepper`` of a continuous block, ``BLOCK.sampler``
at the sample instants of a discrete block, ``BLOCK.grid_outputs`` of the source), or to the
same contract made from its array API (``step`` + ``outputs``, ``update`` + ``outputs``,
``outputs(t, p)``) where it has none.

FMI variables (value references in this order)
----------------------------------------------
* every field of the Params dataclass, under its own name (a field named like an input or
  output is refused: FMI names are unique): causality ``parameter``; Real fields
  are ``tunable`` (a change between steps is validated and takes effect at the next
  ``do_step``), except initial conditions (``initial_*``) and ``sample_period``, which are
  ``fixed`` like every Integer / Boolean / String field; start = the block's ``default`` set
  from :func:`gyrostab.parameters.load`;
* the inputs and outputs of ``BLOCK.input_names`` / ``BLOCK.output_names``;
* one ``local`` per block state, named ``state.<state name>``.

Semantics (docs/ARCHITECTURE.md, "FMU semantics")
------------------------------------------------
* ``do_step(t, h)`` advances from ``t`` to ``t + h`` with the inputs held; outputs are then
  the values at ``t + h``. Outputs with direct feedthrough (found by probing ``outputs`` with
  perturbed inputs at initialisation) are recomputed when an input is set afterwards, so a
  Gauss-Seidel master sees ``y(t, x, u_new)``.
* In initialisation mode the outputs already follow the parameters and inputs set there
  (masters exchange values before the first step); the step size is rounded to 9
  significant digits (see :meth:`GyrostabSlave.do_step`).
* Discrete blocks keep an integer sample index ``k``; every instant ``k * T`` in ``[t, t + h)``
  triggers one ``BLOCK.update`` with the held inputs (with ``h == T`` that is the single
  sample at the start of each step); the output is held in between.
* Parameters are validated when initialisation ends; errors are logged as
  ``"<block>.<name> = <value>: <reason>"``; a non-finite input is reported naming the input
  and the time (:class:`gyrostab.errors.InputError`).
* FMU state get/set copies ALL hidden state (block state, inputs, outputs, parameters, RNG
  ``Generator`` state, sample index, time); serialised, it is data (a versioned JSON payload
  carrying the model and the GUID, checked on load: :mod:`gyrostab_fmu_state`), never code.

Errors never raise from an FMI callback: they are logged with ``Fmi2Status.error`` and the
call returns ``Fmi2Status.error`` / ``False``; the C shim (``fmus/shim``) maps them to
``fmi2Error``. (The exceptions are requests no FMU could serve, e.g. an unknown value
reference: a ``TypeError``, which the shim reports as ``fmi2Error`` naming the call.) Why,
and the other pythonfmu 0.7.0 workarounds: docs/pythonfmu-workarounds.md.

The C shim calls ``do_step``, ``get_real`` / ``set_real`` (and the Integer / Boolean ones)
and the FMU state methods itself, as bound methods found at instantiation: every slave
registers itself for it (:data:`SHIM_REGISTRY`). A repeated request reaches these callbacks
as the same ``vrs`` list object, which they never modify.

This file is one class, in sections: construction, the block calls, the FMI callbacks and
the Real hot path, the registration of the variables, parameter validation, the non-Real
callbacks and the FMU state. It uses :mod:`gyrostab_variables` (variable descriptions,
feedthrough), :mod:`gyrostab_fmu_state` (the snapshot and its bytes) and
:mod:`gyrostab_fast_paths` (the blocks' fast paths as called here).
"""

from __future__ import annotations

import importlib
import math
import pathlib
import types
from collections.abc import Callable
from operator import itemgetter
from typing import TYPE_CHECKING, Any, ClassVar, cast
from xml.etree import ElementTree

import gyrostab_fmu_state
import numpy as np
from gyrostab_fast_paths import grid_for, sampler_for, stepper_for
from gyrostab_fmu_state import FmuState, FmuStateError
from gyrostab_variables import START_PARSERS, VariableInfo, feedthrough_matrix, is_tunable
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status, Fmi2Variability

import gyrostab
from gyrostab import signals
from gyrostab.block import ContinuousBlock, DiscreteBlock, NormalStream, SourceBlock
from gyrostab.errors import GyrostabError, InputError, ParameterError
from gyrostab.schema import BlockParams, ParamInfo

if TYPE_CHECKING:
    from gyrostab.block import Advance, Sample


def _not_made(*args: Any) -> Any:
    """Placeholder of a fast path not made yet (do_step makes it before the first call)."""
    raise RuntimeError("fast path called before it was made")


__all__ = ["GyrostabSlave", "VariableInfo", "feedthrough_matrix", "fresh_base", "is_tunable"]

#: Relative tolerance (in units of the sample period) when deciding whether a sample instant
#: k*T lies before t + h. Communication points come from float products / sums, whose
#: rounding error is ~1e-16 * t; 1e-6 * T is far above that and far below any step size.
_SAMPLE_TOLERANCE = 1e-6

#: Name of the ``sys`` attribute through which the C shim finds the slave pythonfmu just
#: constructed: a dict, constructing thread id -> weak reference to the slave. The shim empties
#: its thread's entry before ``fmi2Instantiate`` / ``fmi2Reset`` and takes it after (see
#: fmus/shim/shim.c, "served calls"; docs/pythonfmu-workarounds.md).
SHIM_REGISTRY = "_gyrostab_shim_slaves"

#: Significant digits of the step size used. A step size computed as the difference of two
#: float time points near t is off by up to ~t * 2.2e-16, i.e. t * 2.2e-13 / h relative:
#: 9 digits absorb that up to t ~ 2000 s at h = 1 ms (docs/pythonfmu-workarounds.md).
_STEP_DIGITS = 9


def fresh_base(script_namespace: dict[str, Any] | None = None) -> type[GyrostabSlave]:
    """This module's :class:`GyrostabSlave`, re-imported if its cached copy went stale.

    The FMU scripts call ``fresh_base(globals())`` at every execution and subclass the
    result. ``script_namespace`` (the script's globals) is kept referenced for the life of the
    interpreter; when any cached ``gyrostab`` module points at a deleted file, all of them and
    this module are re-imported from the current FMU's ``resources/``. Why (two pythonfmu
    0.7.0 host-side problems): docs/pythonfmu-workarounds.md.
    """
    import os
    import sys

    if script_namespace is not None:
        parked = sys.__dict__.setdefault("_gyrostab_fmu_script_namespaces", [])
        parked.append(script_namespace)

    def ours(name: str) -> bool:
        # the package and the adapter's modules (fmus/gyrostab_*.py, bundled in every FMU)
        return name == "gyrostab" or name.startswith(("gyrostab.", "gyrostab_"))

    stale = False
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None)
        library = name == "gyrostab" or name.startswith("gyrostab.")
        if library and path and not os.path.exists(path):
            stale = True
    if not stale:
        return GyrostabSlave
    for name in [n for n in sys.modules if ours(n)]:
        del sys.modules[name]
    return importlib.import_module("gyrostab_slave").GyrostabSlave


class GyrostabSlave(Fmi2Slave):
    """FMI 2.0 co-simulation slave wrapping one gyrostab block.

    Subclasses set :attr:`block_name` (``"ship"``); the class name is the FMU model name.
    Tests may override :meth:`load_block` and :meth:`default_params` to wrap a stand-in
    block.

    Parameters
    ----------
    **kwargs
        As passed by pythonfmu (``instance_name``, ``resources``, ...).
    """

    #: Block name (``BLOCK.name``), also the SSP instance name.
    block_name: ClassVar[str] = ""
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=180.0, step_size=0.001)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Give each FMU class its own copy of this class's methods (same code, new code
        objects).

        CPython 3.11 specialises attribute access per call site for ONE type: with the six
        FMU classes sharing ``do_step`` / ``set_real`` / ``get_real``, a host stepping them in
        turn makes every ``self._x`` in them miss and fall back to the generic lookup (the
        in-process coupled loop of the six: 24.5 -> 20.3 µs per step with the copies;
        docs/performance.md). A method that uses ``super()`` (its ``__class__`` cell) or
        that the subclass defines itself is left as it is.
        """
        super().__init_subclass__(**kwargs)
        for name, function in vars(GyrostabSlave).items():
            if (isinstance(function, types.FunctionType) and name not in vars(cls)
                    and "__class__" not in function.__code__.co_freevars
                    and getattr(cls, name) is function):
                setattr(cls, name, _own_copy(function))

    # ------------------------------------------------------------------ construction
    @classmethod
    def load_block(cls) -> ContinuousBlock | DiscreteBlock | SourceBlock:
        """The block descriptor, ``gyrostab.block_descriptor(block_name)``."""
        return gyrostab.block_descriptor(cls.block_name)

    @classmethod
    def default_params(cls) -> BlockParams:
        """Build-time start values: the ``default`` set of :func:`gyrostab.parameters.load`.

        Used only where there is no ``modelDescription.xml`` yet (while the FMU is built, or
        a test instantiates the class directly); see :meth:`start_params`.
        """
        from gyrostab import parameters

        return parameters.load(cls.block_name)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        block = self.load_block()
        self.use_block(block)
        self.params_class = block.params
        if not self.block_name:
            type(self).block_name = block.name
        self.description = (
            (type(self).__doc__ or "").strip().splitlines()[0]
            if type(self).__doc__
            else f"gyrostab block {block.name}"
        )
        self._fmu_guid = ""  # the GUID of resources/modelDescription.xml (start_params)
        defaults = self.start_params()
        self.input_names = tuple(getattr(block, "input_names", ()))
        self.output_names = tuple(block.output_names)
        self.state_names = tuple(getattr(block, "state_names", ()))

        # ---- run-time state (everything in gyrostab_fmu_state.STATE_ATTRIBUTES)
        self._param_values = defaults.to_dict()
        self._params: BlockParams = defaults
        self._init_values: dict[str, object] = dict(self._param_values)
        self._params_dirty = False
        self._inputs = [0.0] * len(self.input_names)
        self._outputs = [0.0] * len(self.output_names)
        self._outputs_stale = False
        self._rng: NormalStream | None = None
        self._sample_index = 0
        self._time = 0.0
        self._start_time = 0.0
        self._initialized = False
        self._failure: str | None = None
        self._bad_input: tuple[str, float] | None = None
        self._pending = False  # any of: dirty params, bad input, failure
        self._feedthrough = False
        self._period = math.nan  # sample period of a discrete block, set at initialisation

        # ---- caches of the hot path (derived: not part of the FMU state)
        self._steps: dict[float, float] = {}  # step size received -> used (see do_step)
        self._state = self._initial_state(defaults)

        self._register_variables(defaults)
        vr_of = {v.name: v.value_reference for v in self.variable_info}
        # the request of the last get_real / set_real of outputs / inputs and how to serve it
        # (a master repeats the same request every step)
        self._get_vrs = [vr_of[name] for name in self.output_names]
        self._get_pick: Callable[[list[float]], list[float]] = list
        self._signals_vrs: list[int] = []  # a second request (a recorder's, every k steps)
        self._signals_pick: Callable[[list[float]], list[float]] = list
        self._input_vrs = [vr_of[name] for name in self.input_names]
        self._set_vrs = self._input_vrs
        self._set_pick: Callable[[list[float]], list[float]] = list
        self._refresh_outputs(self._start_time)
        self._feedthrough = self._probe_feedthrough()
        self._register_for_shim()

    def _register_for_shim(self) -> None:
        """Let the C shim find this slave (:data:`SHIM_REGISTRY`); harmless without it."""
        import sys
        import threading
        import weakref

        registry = sys.__dict__.setdefault(SHIM_REGISTRY, {})
        registry[threading.get_ident()] = weakref.ref(self)

    def use_block(self, block: ContinuousBlock | DiscreteBlock | SourceBlock) -> None:
        """Call ``block`` from now on: the constructor's, or another descriptor of the same
        block (same names and Params; tests and benchmarks wrap its functions). Its fast path
        is made at the next step."""
        self.block = block
        # by class name, not isinstance: after a re-import (fresh_base) the block may come
        # from a newer copy of gyrostab.block than the one this module imported
        self._kind = {
            "ContinuousBlock": "continuous",
            "DiscreteBlock": "discrete",
            "SourceBlock": "source",
        }[type(block).__name__]
        self._continuous = cast(ContinuousBlock, block) if self._kind == "continuous" else None
        self._discrete = cast(DiscreteBlock, block) if self._kind == "discrete" else None
        self._source = cast(SourceBlock, block) if self._kind == "source" else None
        # the block's fast path made for (_fast_params, _fast_step): the one of its kind
        self._fast_params: BlockParams | None = None
        self._fast_step = math.nan
        self._stepper: Advance = _not_made
        self._sampler: Sample = _not_made
        self._grid: Callable[[float], list[float]] = _not_made

    # ------------------------------------------------------------------ block calls
    def _initial_state(self, p: BlockParams) -> list[float]:
        if self._source is not None:
            return []
        block = self._continuous or self._discrete
        assert block is not None
        return np.asarray(block.initial_state(p), dtype=float).tolist()

    def _compute_outputs(self, t: float) -> list[float]:
        p = self._params
        if self._continuous is not None:
            x, u = np.array(self._state), np.array(self._inputs)
            y = self._continuous.outputs(t, x, u, p)
        elif self._discrete is not None:
            y = self._discrete.outputs(t, np.array(self._state), p)
        else:
            assert self._source is not None
            y = self._source.outputs(t, p)
        return np.asarray(y, dtype=float).tolist()

    def _refresh_outputs(self, t: float) -> None:
        """Recompute the outputs; before initialisation ends, from the current parameters.

        A master that exchanges values in initialisation mode (libcosim, ecos: several
        set/get passes) must see outputs consistent with the parameters it has set, e.g. an
        initial roll of 20 deg. An invalid value is only *reported* when initialisation ends;
        until then the last valid record is used.
        """
        if not self._initialized and self._params_dirty:
            try:
                record = self.params_class.from_dict(self._param_values)
            except (GyrostabError, TypeError, ValueError):
                record = None
            if record is not None:
                self._params = record
                self._state = self._initial_state(record)
        try:
            self._outputs = self._compute_outputs(t)
        except (GyrostabError, ArithmeticError, ValueError):
            pass  # e.g. a NaN input set in initialisation mode: reported by do_step
        self._outputs_stale = False

    def _probe_feedthrough(self) -> bool:
        """Whether any output of this continuous block depends directly on its inputs."""
        if self._kind != "continuous" or not self.input_names:
            return False
        return bool(feedthrough_matrix(self.block, self._params, self._state).any())

    # ------------------------------------------------------------------ FMI callbacks
    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        """Record the start time [s] (the first sample instant of a discrete block)."""
        self._start_time = float(start_time)
        self._time = self._start_time

    def exit_initialization_mode(self) -> Fmi2Status:
        """Validate the parameters and set the initial state, RNG and outputs.

        Returns
        -------
        Fmi2Status
            ``ok``, or ``error`` after logging ``"<block>.<name> = <value>: <reason>"``
            (pythonfmu ignores the value; the shim maps the logged error to fmi2Error).
        """
        record = self._validate()
        if record is None:
            return Fmi2Status.error
        try:
            self._params = record
            self._params_dirty = False
            self._init_values = dict(self._param_values)
            self._state = self._initial_state(record)
            seed = getattr(record, "seed", 0)
            self._rng = NormalStream(np.random.default_rng(int(seed)))
            if self._discrete is not None:
                period = float(self._discrete.sample_period(record))
                self._period = period
                self._sample_index = math.ceil(self._start_time / period - _SAMPLE_TOLERANCE)
            self._time = self._start_time
            self._refresh_outputs(self._time)
            self._feedthrough = self._probe_feedthrough()
        except GyrostabError as error:
            self._fail(str(error))
            return Fmi2Status.error
        except Exception as error:  # noqa: BLE001 - an exception here would be fmi2Fatal
            self._fail(f"{self.block.name}: internal error at initialisation: {error!r}")
            return Fmi2Status.error
        if self._bad_input is None:
            self._pending = False
        self._initialized = True
        return Fmi2Status.ok

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance from ``current_time`` to ``current_time + step_size`` [s].

        The step size is rounded to 9 significant digits (a relative change below 5e-10), so
        step sizes computed as float differences of time points are the step meant (see
        docs/pythonfmu-workarounds.md).

        Returns
        -------
        bool
            True on success; False after logging an error (bad input, invalid tunable
            parameter, non-finite result, or an earlier error).
        """
        if self._pending and not self._apply_pending(current_time):
            return False
        try:
            h = self._steps[step_size]
        except KeyError:
            h = self._round_step(step_size)
        end_time = current_time + h
        p = self._params
        # one function, the kinds inline: a Python call per step costs more than the branch
        try:
            if p is not self._fast_params or h != self._fast_step:
                self._make_fast_path(p, h)
            kind = self._kind
            if kind == "continuous":
                self._state, y = self._stepper(current_time, self._state, self._inputs)
            elif kind == "discrete":
                # every sample instant k T in [t, t + h), the inputs held
                period = self._period
                limit = end_time - _SAMPLE_TOLERANCE * period
                k = self._sample_index
                y = self._outputs
                if k * period < limit:
                    sample, u, rng, state = self._sampler, self._inputs, self._rng, self._state
                    while k * period < limit:
                        state, y = sample(k * period, state, u, rng)
                        k += 1
                    self._state, self._sample_index = state, k
            else:
                y = self._grid(end_time)
        except Exception as error:  # noqa: BLE001 - an exception here would be fmi2Fatal
            self._fail_step(error, current_time)
            return False
        self._outputs = y
        self._time = end_time
        self._outputs_stale = False
        total = sum(y, 0.0)  # a float start: sum's float loop
        if total - total != 0.0:  # NaN or +-inf among the outputs (or an overflowing sum)
            return self._check_outputs()
        return True

    def _round_step(self, step_size: float) -> float:
        """The step size rounded to :data:`_STEP_DIGITS` significant digits, remembered
        (masters computing it from float time points pass a few values alternately)."""
        if len(self._steps) > 64:
            self._steps.clear()
        h = self._steps[step_size] = float(f"{step_size:.{_STEP_DIGITS}g}")
        return h

    def _make_fast_path(self, p: BlockParams, h: float) -> None:
        """Make the block's fast path for the record ``p`` and the step ``h`` (kept until either
        changes: compared by identity, a record being immutable)."""
        if self._continuous is not None:
            self._stepper = stepper_for(self._continuous, p, h)
        elif self._discrete is not None:
            self._sampler = sampler_for(self._discrete, p)
        else:
            assert self._source is not None
            self._grid = grid_for(self._source, p, h)
        self._fast_params, self._fast_step = p, h

    def _fail_step(self, error: Exception, t: float) -> None:
        """Log the error a block raised in ``do_step`` at ``t`` (a model error names its cause)."""
        if isinstance(error, GyrostabError):
            self._fail(str(error))
        else:
            self._fail(f"{self.block.name}: internal error in do_step at t = {t:.6g} s: {error!r}")

    def _check_outputs(self) -> bool:
        """After a step: log and refuse a non-finite output (True if all are finite)."""
        for name, value in zip(self.output_names, self._outputs, strict=True):
            if not math.isfinite(value):
                self._fail(
                    f"{self.block.name}.{name} = {value!r} at t = {self._time:.6g} s: "
                    "non-finite output (the model diverged)"
                )
                return False
        return True

    def get_real(self, vrs: list[int]) -> list[float]:  # noqa: D102 - FMI callback
        if self._outputs_stale:
            self._refresh_outputs(self._time)
        if vrs == self._get_vrs:
            return self._get_pick(self._outputs)
        if vrs == self._signals_vrs:  # a recorder's request: outputs, inputs and states
            return self._signals_pick(self._outputs + self._inputs + self._state)
        index = self._output_index
        if all(vr in index for vr in vrs):  # outputs only: the request to serve from now on
            self._get_vrs = list(vrs)
            self._get_pick = _picker([index[vr] for vr in vrs], len(self.output_names))
            return self._get_pick(self._outputs)
        signals = self._signal_index
        if all(vr in signals for vr in vrs):  # the second request served from now on
            self._signals_vrs = list(vrs)
            self._signals_pick = _picker([signals[vr] for vr in vrs], len(signals))
            return self._signals_pick(self._outputs + self._inputs + self._state)
        table = self._real_get  # parameters among them: one getter per variable
        try:
            return [table[vr]() for vr in vrs]
        except KeyError as error:
            raise self._bad_type(error.args[0], "Real") from None

    def set_real(self, vrs: list[int], values: list[float]) -> None:  # noqa: D102
        if vrs == self._set_vrs and len(values) == len(vrs):
            self._inputs = self._set_pick(values)
        elif not self._set_real_other(vrs, values):
            return
        total = sum(values, 0.0)
        if total - total != 0.0:  # NaN or +-inf among the values (or an overflowing sum)
            names, index = self.input_names, self._input_index
            for vr, value in zip(vrs, values, strict=True):
                if value - value != 0.0:
                    self._bad_input = (names[index[vr]], value)
                    self._pending = True
        if self._feedthrough:
            self._outputs_stale = True

    def _set_real_other(self, vrs: list[int], values: list[float]) -> bool:
        """``set_real`` of a request unlike the last one; False if it set parameters."""
        index = self._input_index
        if len(vrs) != len(values):
            raise ValueError(f"{len(vrs)} value references but {len(values)} values")
        if sorted(vrs) == sorted(self._input_vrs):  # all inputs: the request from now on
            position = {vr: j for j, vr in enumerate(vrs)}
            self._set_vrs = list(vrs)
            self._set_pick = _picker([position[vr] for vr in self._input_vrs], len(vrs))
            self._inputs = self._set_pick(values)
            return True
        inputs = self._inputs
        if all(vr in index for vr in vrs):
            for vr, value in zip(vrs, values, strict=True):
                inputs[index[vr]] = value
            return True
        table = self._real_set  # not only inputs: one setter per variable
        for vr, value in zip(vrs, values, strict=True):
            try:
                table[vr](value)
            except KeyError:
                raise self._bad_type(vr, "Real (settable)") from None
        return False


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
        self._fmu_guid = root.get("guid", "")
        for variable in root.iter("ScalarVariable"):
            name = variable.get("name")
            if name is None or variable.get("causality") != "parameter" or name not in names:
                continue
            for kind in variable:
                start = kind.get("start")
                if start is not None:
                    values[name] = START_PARSERS[kind.tag](start)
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
        # position in outputs + inputs + states (the list a signals request picks from)
        picked = [*self.output_names, *self.input_names,
                  *(f"state.{name}" for name in self.state_names)]
        self._signal_index = {vr_of[name]: i for i, name in enumerate(picked)}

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
        known = next((v for v in self.variable_info if v.value_reference == vr), None)
        what = (f" ({known.name}, {known.kind} {known.causality})" if known is not None
                else " (no such variable)")
        return TypeError(f"Variable with valueReference={vr}{what} is not of type {kind}!")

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

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> FmuState:
        """All hidden state (``fmi2GetFMUstate``): :func:`gyrostab_fmu_state.snapshot`."""
        return gyrostab_fmu_state.snapshot(self)

    def _set_fmu_state(self, state: FmuState) -> None:
        """Restore a snapshot of :meth:`_get_fmu_state` (``fmi2SetFMUstate``).

        A state that is not one of this FMU (another model or GUID; bytes that
        :meth:`_fmu_state_from_bytes` could not read; values that do not fit) is refused: the
        reason is logged as an error, the instance refuses every later step (until a valid
        state is set) and nothing else changes.
        """
        try:
            gyrostab_fmu_state.restore(self, state)
        except FmuStateError as error:
            self._fail(f"{self.block.name}: fmi2SetFMUstate refused the FMU state: {error}")

    def _load_fmu_state(self, data: bytes) -> FmuState:
        """``fmi2DeSerializeFMUstate`` through the C shim: ``data`` read and checked against
        this FMU (:func:`gyrostab_fmu_state.check`).

        Raises
        ------
        gyrostab_fmu_state.FmuStateError
            Empty, truncated, corrupted or foreign bytes, or a state of another FMU (the shim
            returns fmi2Error with the message).
        """
        return gyrostab_fmu_state.check(self, gyrostab_fmu_state.state_from_bytes(data))

    @staticmethod
    def _fmu_state_to_bytes(state: FmuState) -> bytes:
        """Serialise a snapshot (``fmi2SerializeFMUstate``): the versioned format of
        :mod:`gyrostab_fmu_state`."""
        return gyrostab_fmu_state.state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> FmuState:
        """Read bytes of :meth:`_fmu_state_to_bytes` (pythonfmu's ``fmi2DeSerializeFMUstate``).

        Never raises (pythonfmu's binary would make an exception fmi2Fatal): bytes that cannot
        be read give a snapshot that :meth:`_set_fmu_state` refuses with the reason.
        """
        try:
            return gyrostab_fmu_state.state_from_bytes(state)
        except FmuStateError as error:
            return FmuState("", "", "", {}, checked=False, refused=str(error))


def _own_copy(function: types.FunctionType) -> types.FunctionType:
    """``function`` with a code object of its own (the same code: its own inline caches)."""
    copy = types.FunctionType(function.__code__.replace(), function.__globals__,
                              function.__name__, function.__defaults__, function.__closure__)
    copy.__kwdefaults__ = function.__kwdefaults__
    copy.__qualname__ = function.__qualname__
    copy.__doc__ = function.__doc__
    copy.__annotations__ = function.__annotations__
    copy.__dict__.update(function.__dict__)
    return copy


def _picker(index: list[int], n: int) -> Callable[[list[float]], list[float]]:
    """``values -> [values[i] for i in index]`` as a new list, the fastest way for ``index``."""
    if index == list(range(n)):
        return list
    if len(index) == 1:
        (i,) = index
        return lambda values: [values[i]]
    pick = itemgetter(*index)
    return lambda values: list(pick(values))
