"""Generic pythonfmu adapter: one FMI 2.0 co-simulation slave per gyrostab block.

The six FMU scripts (``Wave.py`` ... ``Controller.py``) are one-line subclasses of
:class:`GyrostabSlave` naming their block. Everything else is read from the block's
descriptor (``gyrostab.<block>.BLOCK``) and its parameter dataclass, so this module holds
**no model equations**: ``do_step`` delegates to ``BLOCK.step`` (continuous blocks), to
``BLOCK.update`` at the sample instants (discrete blocks), or to ``BLOCK.outputs(t, p)``
(the source).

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
  (masters exchange values before the first step); the step size is rounded to 12
  significant digits (see :meth:`GyrostabSlave.do_step`).
* Discrete blocks keep an integer sample index ``k``; every instant ``k * T`` in ``[t, t + h)``
  triggers one ``BLOCK.update`` with the held inputs (with ``h == T`` that is the single
  sample at the start of each step); the output is held in between.
* Parameters are validated when initialisation ends; errors are logged as
  ``"<block>.<name> = <value>: <reason>"``; a non-finite input is reported naming the input
  and the time (:class:`gyrostab.errors.InputError`).
* FMU state get/set copies ALL hidden state (block state, inputs, outputs, parameters, RNG
  ``Generator`` state, sample index, time); serialisation pickles that snapshot.

Errors never raise from an FMI callback: they are logged with ``Fmi2Status.error`` and the
call returns ``Fmi2Status.error`` / ``False``; the C shim (``fmus/shim``) maps them to
``fmi2Error``. Why, and the other pythonfmu 0.7.0 workarounds: docs/pythonfmu-workarounds.md.

This module holds the FMI step and the Real hot path; the variable registry is
:mod:`gyrostab_variables`, the FMU state snapshots :mod:`gyrostab_fmu_state`.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np
from gyrostab_fmu_state import FmuStateSnapshots
from gyrostab_variables import VariableInfo, VariableRegistry, feedthrough_matrix, is_tunable
from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from gyrostab.block import ContinuousBlock, DiscreteBlock, NormalStream, SourceBlock
from gyrostab.errors import GyrostabError, InputError, ParameterError
from gyrostab.schema import BlockParams

if TYPE_CHECKING:
    from gyrostab.block import Advance, Sample

__all__ = ["GyrostabSlave", "VariableInfo", "feedthrough_matrix", "fresh_base", "is_tunable"]

#: Relative tolerance (in units of the sample period) when deciding whether a sample instant
#: k*T lies before t + h. Communication points come from float products / sums, whose
#: rounding error is ~1e-16 * t; 1e-6 * T is far above that and far below any step size.
_SAMPLE_TOLERANCE = 1e-6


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


class GyrostabSlave(FmuStateSnapshots, VariableRegistry):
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

    # ------------------------------------------------------------------ construction
    @classmethod
    def load_block(cls) -> ContinuousBlock | DiscreteBlock | SourceBlock:
        """The block descriptor, ``gyrostab.<block_name>.BLOCK``."""
        return importlib.import_module(f"gyrostab.{cls.block_name}").BLOCK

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
        self.block = block
        self.params_class = block.params
        if not self.block_name:
            type(self).block_name = block.name
        self.description = (
            (type(self).__doc__ or "").strip().splitlines()[0]
            if type(self).__doc__
            else f"gyrostab block {block.name}"
        )
        defaults = self.start_params()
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
        self._rng = None
        self._sample_index = 0
        self._time = 0.0
        self._start_time = 0.0
        self._initialized = False
        self._failure: str | None = None
        self._bad_input = None
        self._pending = False  # any of: dirty params, bad input, failure
        self._feedthrough = False
        self._period = math.nan  # sample period of a discrete block, set at initialisation

        # ---- caches of the hot path (derived: not part of the FMU state)
        self._step_in = math.nan  # last step size received ...
        self._step_used = math.nan  # ... and the value used for it (see do_step)
        # the unbound function: a bound method stored on the instance would be a reference
        # cycle, keeping a freed instance alive until the garbage collector runs
        self._advance: Callable[[GyrostabSlave, float, float], None] = {
            "continuous": type(self)._advance_continuous,
            "discrete": type(self)._advance_discrete,
            "source": type(self)._advance_source,
        }[self._kind]
        # the block's fast path for (_fast_params, _fast_step): one of the three
        self._fast_params: BlockParams | None = None
        self._fast_step = math.nan
        self._stepper: Advance | None = None
        self._sampler: Sample | None = None
        self._grid: Callable[[float], list[float]] | None = None
        self._state = self._initial_state(defaults)

        self._register_variables(defaults)
        vr_of = {v.name: v.value_reference for v in self.variable_info}
        self._input_vrs = [vr_of[name] for name in self.input_names]
        self._output_vrs = [vr_of[name] for name in self.output_names]
        self._refresh_outputs(self._start_time)
        self._feedthrough = self._probe_feedthrough()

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

    def _make_stepper(self, p: BlockParams, h: float) -> Advance:
        """``advance(t, x, u) -> (x(t + h), y(t + h))`` of the continuous block for (p, h)."""
        block = self._continuous
        assert block is not None
        if block.stepper is not None:
            return block.stepper(p, h)
        step, outputs = block.step, block.outputs

        def advance(
            t: float, x: Sequence[float], u: Sequence[float]
        ) -> tuple[list[float], list[float]]:
            inputs = np.array(u)
            x_next = step(t, np.array(x), inputs, p, h)
            y = outputs(t + h, x_next, inputs, p)
            return np.asarray(x_next, dtype=float).tolist(), np.asarray(y, dtype=float).tolist()

        return advance

    def _make_sampler(self, p: BlockParams) -> Sample:
        """``sample(t, x, u, rng) -> (x_next, y)`` of the discrete block for p."""
        block = self._discrete
        assert block is not None
        if block.sampler is not None:
            return block.sampler(p)
        update, outputs = block.update, block.outputs

        def sample(
            t: float, x: Sequence[float], u: Sequence[float], rng: Any
        ) -> tuple[list[float], list[float]]:
            x_next = update(t, np.array(x), np.array(u), p, rng)
            y = outputs(t, x_next, p)
            return np.asarray(x_next, dtype=float).tolist(), np.asarray(y, dtype=float).tolist()

        return sample

    def _make_grid(self, p: BlockParams, h: float) -> Callable[[float], list[float]]:
        """``t -> y(t)`` of the source for (p, h): its grid fast path if it has one."""
        block = self._source
        assert block is not None
        if block.grid_outputs is not None:
            return block.grid_outputs(p, h)
        outputs = block.outputs
        return lambda time: np.asarray(outputs(time, p), dtype=float).tolist()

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

    # ------------------------------------------------------------------ errors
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

        The step size is rounded to 12 significant digits (a relative change below 5e-13), so
        float-difference step sizes hit the blocks' discretisation caches (see
        docs/pythonfmu-workarounds.md).

        Returns
        -------
        bool
            True on success; False after logging an error (bad input, invalid tunable
            parameter, non-finite result, or an earlier error).
        """
        if self._pending and not self._apply_pending(current_time):
            return False
        if step_size != self._step_in:
            self._step_in = step_size
            self._step_used = float(f"{step_size:.12g}")
        try:
            self._advance(self, current_time, self._step_used)
        except Exception as error:  # noqa: BLE001 - an exception here would be fmi2Fatal
            self._fail_step(error, current_time)
            return False
        self._outputs_stale = False
        total = sum(self._outputs)
        if total - total != 0.0:  # NaN or +-inf among the outputs (or an overflowing sum)
            return self._check_outputs()
        return True

    def _advance_continuous(self, t: float, h: float) -> None:
        p = self._params
        advance = self._stepper
        if advance is None or p is not self._fast_params or h != self._fast_step:
            advance = self._stepper = self._make_stepper(p, h)
            self._fast_params, self._fast_step = p, h
        self._state, self._outputs = advance(t, self._state, self._inputs)
        self._time = t + h

    def _advance_discrete(self, t: float, h: float) -> None:
        end_time = t + h
        period = self._period
        limit = end_time - _SAMPLE_TOLERANCE * period
        k = self._sample_index
        if k * period >= limit:
            self._time = end_time
            return
        p = self._params
        sample = self._sampler
        if sample is None or p is not self._fast_params:
            sample = self._sampler = self._make_sampler(p)
            self._fast_params = p
        u, rng, state = self._inputs, self._rng, self._state
        while k * period < limit:
            state, y = sample(k * period, state, u, rng)
            k += 1
        self._state, self._outputs, self._sample_index = state, y, k
        self._time = end_time

    def _advance_source(self, t: float, h: float) -> None:
        p = self._params
        grid = self._grid
        if grid is None or p is not self._fast_params or h != self._fast_step:
            grid = self._grid = self._make_grid(p, h)
            self._fast_params, self._fast_step = p, h
        end_time = t + h
        self._outputs = grid(end_time)
        self._time = end_time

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
        if vrs == self._output_vrs:  # what a master reads after a step: all outputs, in order
            return self._outputs[:]
        outputs, index = self._outputs, self._output_index
        try:
            return [outputs[index[vr]] for vr in vrs]
        except KeyError:  # not only outputs: one getter per variable
            pass
        table = self._real_get
        try:
            return [table[vr]() for vr in vrs]
        except KeyError as error:
            raise self._bad_type(error.args[0], "Real") from None

    def set_real(self, vrs: list[int], values: list[float]) -> None:  # noqa: D102
        if vrs == self._input_vrs and len(values) == len(vrs):  # all inputs, in order
            self._inputs = list(values)
        else:
            inputs, index = self._inputs, self._input_index
            try:
                for vr, value in zip(vrs, values, strict=True):
                    inputs[index[vr]] = value
            except KeyError:  # not only inputs: one setter per variable
                table = self._real_set
                for vr, value in zip(vrs, values, strict=True):
                    try:
                        table[vr](value)
                    except KeyError:
                        raise self._bad_type(vr, "Real (settable)") from None
                return
        total = sum(values)
        if total - total != 0.0:  # NaN or +-inf among the values (or an overflowing sum)
            names, index = self.input_names, self._input_index
            for vr, value in zip(vrs, values, strict=True):
                if value - value != 0.0:
                    self._bad_input = (names[index[vr]], value)
                    self._pending = True
        if self._feedthrough:
            self._outputs_stale = True
