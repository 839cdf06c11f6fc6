"""Compiled stepping core: the master's fixed call plan run from C for many steps per call.

:class:`CorePlan` translates what the Python algorithms do per base step (see
:mod:`cosim.algorithms`) into a table of operations per schedule phase — batched
``fmi2SetXXX``, ``fmi2DoStep``, batched ``fmi2GetXXX`` plus output overrides, connection copies
``U[dst] = factor·Y[src] + offset``, input overrides — and runs it in ``core.c`` on the same
numpy exchange vectors, the same value-reference arrays and the same FMI functions fmpy
loaded (so instances, buffers and results are shared with the Python path, bit for bit). A
plain :class:`~cosim.observers.Recorder` (or several, each at its own ``every``) is filled from
C, row by row, in its own buffers.

Handled: Jacobi and Gauss-Seidel, multi-rate decimation (schedule period <= 4096), output
and input overrides, linear transformations. Not handled (the execution steps in Python):
the iterative algorithm, a schedule period above 4096. Slaves that are not FMUs are driven
through ctypes callbacks (tests only: slower than the Python path).

Hand-back to Python (decided by :class:`cosim.Execution`): at the end of the requested span,
every ``core_max_steps`` steps, where a manipulator or an observer other than the core-filled
recorder acts (``Manipulator.next_action_step``, ``Observer.next_call_step``), when the
recorder's buffer is full, after the step in which a stop was requested (:attr:`CorePlan.stop`),
and on a failed FMI call (reported by the slave exactly as the Python path does: instance,
function, time, status).

The C library is compiled on first use by :func:`cosim.native.load` (``$CC``, cc, gcc, clang;
cached in ``$GYROSTAB_CORE_CACHE``, else ``~/.cache/gyrostab``, else the temporary directory,
keyed by the source's hash); :func:`load_library` returns ``None`` with a one-line reason when
that is impossible (no compiler, no writable directory).
"""

from __future__ import annotations

import ctypes
import os
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import native
from .algorithms import GaussSeidelAlgorithm, JacobiAlgorithm
from .exchange import Exchange
from .fmu_slave import FMUSlave
from .observers import Recorder
from .schedule import Schedule
from .slave import FMUError, Slave

__all__ = ["CorePlan", "load_library", "unsupported_reason", "DEFAULT_MAX_STEPS"]

SOURCE = pathlib.Path(__file__).with_name("core.c")
FLAGS = ("-O2", "-std=c99", "-shared", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off",
         "-fno-fast-math", "-Wall", "-Wextra")
#: default steps per call: bounds the time between two checks for Ctrl-C / stop requests
DEFAULT_MAX_STEPS = 4096

OP_SET, OP_STEP, OP_GET, OP_COPY, OP_UFORCE = 1, 2, 3, 4, 5
DONE, FAILED, RECORDER_FULL, STOPPED = 0, 1, 2, 3
KIND_REAL, KIND_INT = 0, 1
DO_STEP_ID = -2
_I64 = ctypes.c_int64
_P = ctypes.c_void_p


# =========================================================================== C layout
class _Call(ctypes.Structure):
    _fields_ = [("fn", _P), ("vr", _P), ("n", _I64), ("values", _P), ("function", ctypes.c_int32),
                ("pad", ctypes.c_int32)]


class _Force(ctypes.Structure):
    _fields_ = [("base", _P), ("index", _I64), ("value", ctypes.c_double),
                ("kind", ctypes.c_int32), ("pad", ctypes.c_int32)]


class _Slave(ctypes.Structure):
    _fields_ = [("component", _P), ("do_step", _P), ("step_size", ctypes.c_double),
                ("set", _P), ("n_set", _I64), ("get", _P), ("n_get", _I64),
                ("forces", _P), ("n_forces", _I64), ("sampled", _P), ("n_sampled", _I64)]


class _Copy(ctypes.Structure):
    _fields_ = [("y", _P), ("u", _P), ("src", _P), ("dst", _P), ("fac", _P), ("off", _P),
                ("n", _I64), ("kind", ctypes.c_int32), ("identity", ctypes.c_int32)]


class _UForce(ctypes.Structure):
    _fields_ = [("u", _P), ("index", _P), ("values", _P), ("n", _I64),
                ("kind", ctypes.c_int32), ("pad", ctypes.c_int32)]


class _Op(ctypes.Structure):
    _fields_ = [("op", ctypes.c_int32), ("arg", ctypes.c_int32)]


class _Item(ctypes.Structure):
    _fields_ = [("y", _P), ("index", _I64), ("column", _I64), ("kind", ctypes.c_int32),
                ("pad", ctypes.c_int32)]


class _Recorder(ctypes.Structure):
    _fields_ = [("time", _P), ("data", _P), ("capacity", _I64), ("columns", _I64),
                ("rows", _I64), ("every", _I64), ("last_step", _I64), ("items", _P),
                ("n_items", _I64)]


class _Plan(ctypes.Structure):
    _fields_ = [("t0", ctypes.c_double), ("h", ctypes.c_double), ("slaves", _P),
                ("n_slaves", _I64), ("ops", _P), ("phase_start", _P), ("period", _I64),
                ("copies", _P), ("copy_start", _P), ("uforces", _P), ("n_uforces", _I64),
                ("recorders", _P), ("n_recorders", _I64), ("last_time", _P), ("stop", _P)]


class _Outcome(ctypes.Structure):
    _fields_ = [("steps", _I64), ("reason", _I64), ("slave", _I64), ("function", _I64),
                ("status", _I64)]


_LAYOUT = (_Call, _Force, _Slave, _Copy, _UForce, _Op, _Item, _Recorder, _Plan, _Outcome)


# =========================================================================== library
_LIBRARY: Any = None
_NOTICE = ""


def load_library() -> tuple[Any, str]:
    """The compiled core (``ctypes.PyDLL``) and ``""``, or ``None`` and a one-line reason.

    Compiled once per source version and cached (module docstring); the result of the first
    call is kept for the process. ``GYROSTAB_CORE=0`` disables the core.
    """
    global _LIBRARY, _NOTICE
    if _LIBRARY is not None or _NOTICE:
        return _LIBRARY, _NOTICE
    if os.environ.get("GYROSTAB_CORE", "1") == "0":
        _NOTICE = "stepping core disabled by GYROSTAB_CORE=0"
        return None, _NOTICE
    lib, problem = native.load(SOURCE, FLAGS, "cosim-core", ctypes.PyDLL, "stepping core")
    if lib is not None:
        lib.core_run.argtypes = [_P, _I64, _I64, _P]
        lib.core_run.restype = _I64
        lib.core_floor.argtypes = [_P, _I64, _I64]
        lib.core_floor.restype = None
        lib.core_layout.argtypes = [_I64]
        lib.core_layout.restype = _I64
        bad = [t.__name__ for k, t in enumerate(_LAYOUT) if lib.core_layout(k) != ctypes.sizeof(t)]
        if not bad:
            _LIBRARY = lib
            return lib, ""
        problem = f"stepping core unavailable: struct layout differs from core.c: {', '.join(bad)}"
    _NOTICE = f"{problem}, stepping in Python"
    return None, _NOTICE


def unsupported_reason(algorithm: Any, schedule_period: int) -> str:
    """Why the core cannot run this algorithm (``""`` if it can)."""
    if type(algorithm) not in (JacobiAlgorithm, GaussSeidelAlgorithm):
        return f"the {algorithm.name} algorithm steps in Python"
    if schedule_period > Schedule._MAX_TABLE:
        return (f"schedule period {schedule_period} > {Schedule._MAX_TABLE} steps: stepping in "
                "Python")
    return ""


def is_plain_recorder(observer: Any) -> bool:
    """A :class:`Recorder` whose per-step behaviour is the stock one (the core fills it)."""
    cls = type(observer)
    return (isinstance(observer, Recorder) and cls.step_complete is Recorder.step_complete
            and cls._sample is Recorder._sample)


# =========================================================================== slaves
def _address(obj: Any) -> int:
    return ctypes.cast(obj, _P).value or 0


class _Callbacks:
    """FMI-shaped ctypes callbacks into a Python slave (tests; not faster than Python).

    One set call (``set_inputs``), one get call (``get_outputs``) and ``do_step``; an exception
    is kept in :attr:`error` and reported to the core as status Error.
    """

    RW = ctypes.CFUNCTYPE(ctypes.c_int, _P, _P, ctypes.c_size_t, _P)
    STEP = ctypes.CFUNCTYPE(ctypes.c_int, _P, ctypes.c_double, ctypes.c_double, ctypes.c_int)

    def __init__(self, slave: Slave) -> None:
        self.slave = slave
        self.error: BaseException | None = None
        self.set_fn = self.RW(lambda c, vr, n, v: self._guard(slave.set_inputs))
        self.get_fn = self.RW(lambda c, vr, n, v: self._guard(slave.get_outputs))
        self.step_fn = self.STEP(lambda c, t, h, flag: self._guard(slave.do_step, t, h))

    def _guard(self, fn: Any, *args: Any) -> int:
        try:
            fn(*args)
        except BaseException as exc:  # Ctrl-C inside a slave too: re-raised at hand-back
            self.error = exc
            return 3
        return 0


def _slave_calls(slave: Slave, keep: list[Any]) -> tuple[int, int, list[tuple], list[tuple],
                                                         _Callbacks | None]:
    """``(component, do_step, set calls, get calls, callbacks)`` of one slave.

    A call is ``(function address, value refs address, count, values address, name)``.
    """
    if isinstance(slave, FMUSlave):
        component, do_step, setters, getters = slave.native_calls()
        conv = [[(_address(fn), _address(vr), n, _address(buf), name)
                 for fn, vr, n, buf, name in calls] for calls in (setters, getters)]
        return component, _address(do_step), conv[0], conv[1], None
    cb = _Callbacks(slave)
    keep.append(cb)
    return (0, _address(cb.step_fn), [(_address(cb.set_fn), 0, 0, 0, "set_inputs")],
            [(_address(cb.get_fn), 0, 0, 0, "get_outputs")], cb)


#: Bytes per value of each base type in the exchange buffers (fmi2Real, fmi2Integer/Boolean).
_VALUE_BYTES = {"Real": 8, "Integer": 4, "Boolean": 4}


def _split_sampled(getters: list[tuple], first: dict[str, int]) -> tuple[list[tuple], list[tuple]]:
    """A slave's get calls split into those of every step and those of its sampled-only
    variables (the tail of each base type's slice, from ``first[base_type]`` on:
    :attr:`cosim.exchange.Exchange.sampled_from`), as ``(fn, vr, n, values, name)`` rows."""
    every_step, sampled = [], []
    for fn, vr, n, buf, name in getters:
        k = min(n, first.get(name.removeprefix("fmi2Get"), n))
        if k:
            every_step.append((fn, vr, k, buf, name))
        if k < n:
            sampled.append((fn, vr + 4 * k, n - k,  # fmi2ValueReference: 4 bytes
                            buf + _VALUE_BYTES[name.removeprefix("fmi2Get")] * k, name))
    return every_step, sampled


def _kind(arr: np.ndarray) -> int:
    if arr.dtype == np.float64:
        return KIND_REAL
    if arr.dtype == np.int32:
        return KIND_INT
    raise TypeError(f"exchange vector of dtype {arr.dtype} cannot be stepped by the core")


def _struct_array(ctype: Any, rows: Sequence[Any], keep: list[Any]) -> int:
    arr = (ctype * max(1, len(rows)))(*rows)
    keep.append(arr)
    return ctypes.addressof(arr)


def _i64(values: Any, keep: list[Any]) -> int:
    arr = np.ascontiguousarray(np.atleast_1d(np.asarray(values, dtype=np.int64)))
    keep.append(arr)
    return arr.ctypes.data


# =========================================================================== plan
class CorePlan:
    """The call plan of one bound algorithm on one exchange, ready for :meth:`run`.

    Parameters
    ----------
    lib : ctypes library
        From :func:`load_library`.
    algorithm : JacobiAlgorithm or GaussSeidelAlgorithm
        Bound (``algorithm.exchange``, ``schedule``, ``step_sizes``).
    t0, h : float
        Start time and base step [s] (``t_n = t0 + n·h``).
    recorders : sequence of Recorder
        Started plain recorders the core fills (each at its own ``every``).
    stop : ctypes.c_int32, optional
        The stop flag (nonzero: :meth:`run` returns after the current step); a new one by
        default, :attr:`stop`.

    The plan holds pointers into the exchange, the slaves' buffers and the recorder's arrays;
    :meth:`current` tells whether they are still the ones in use (rebuild otherwise).
    """

    def __init__(self, lib: Any, algorithm: JacobiAlgorithm | GaussSeidelAlgorithm, t0: float,
                 h: float, recorders: Sequence[Recorder] = (),
                 stop: ctypes.c_int32 | None = None) -> None:
        self.lib = lib
        self.algorithm = algorithm
        ex: Exchange = algorithm.exchange
        self.exchange = ex
        self.schedule = algorithm.schedule
        self.recorders = list(recorders)
        keep: list[Any] = []
        self._keep = keep
        self.slaves = list(algorithm.slaves)
        self.callbacks: list[_Callbacks | None] = []
        self.function_names: list[str] = []
        rows = []
        for i, s in enumerate(self.slaves):
            component, do_step, setters, getters, cb = _slave_calls(s, keep)
            self.callbacks.append(cb)
            every_step, sampled = getters, list[tuple]()
            if cb is None and round(algorithm.step_sizes[i] / h) == 1:  # read every step
                every_step, sampled = _split_sampled(getters, ex.sampled_from[i])
            calls = []
            for group in (setters, every_step, sampled):
                structs = []
                for fn, vr, n, buf, name in group:
                    self.function_names.append(name)
                    structs.append(_Call(fn, vr, n, buf, len(self.function_names) - 1, 0))
                calls.append(structs)
            rows.append(_Slave(component, do_step, float(algorithm.step_sizes[i]),
                               _struct_array(_Call, calls[0], keep), len(calls[0]),
                               _struct_array(_Call, calls[1], keep), len(calls[1]), 0, 0,
                               _struct_array(_Call, calls[2], keep), len(calls[2])))
        self._slave_structs = (_Slave * len(rows))(*rows)
        copies, copy_start = [], [0]
        for group in [ex._copies, *ex.copies_from]:
            for Y, U, src, dst, fac, off, identity in group:
                fac_a = np.ascontiguousarray(fac, dtype=np.float64)
                off_a = np.ascontiguousarray(off, dtype=np.float64)
                keep.extend([fac_a, off_a])
                copies.append(_Copy(Y.ctypes.data, U.ctypes.data, _i64(src, keep),
                                    _i64(dst, keep), fac_a.ctypes.data, off_a.ctypes.data,
                                    int(np.size(src)), _kind(Y), int(bool(identity))))
            copy_start.append(len(copies))
        ops, phase_start = self._ops(algorithm)
        self.last_time = np.full(len(rows), np.nan)
        self.stop = ctypes.c_int32(0) if stop is None else stop
        self._recs = (_Recorder * max(1, len(self.recorders)))()
        self.plan = _Plan(
            float(t0), float(h), ctypes.addressof(self._slave_structs), len(rows),
            _struct_array(_Op, ops, keep), _i64(phase_start, keep), self.schedule.period,
            _struct_array(_Copy, copies, keep), _i64(copy_start, keep), 0, 0,
            ctypes.addressof(self._recs), len(self.recorders),
            self.last_time.ctypes.data, ctypes.addressof(self.stop))
        self.outcome = _Outcome()
        self._overrides: tuple[Any, list[Any]] | None = None
        self._rec_buffers: list[tuple[Any, Any] | None] = [None] * len(self.recorders)
        self._rec_items: list[Any] = [None] * len(self.recorders)
        self._refresh()

    # ------------------------------------------------------------------ building
    def _ops(self, alg: JacobiAlgorithm | GaussSeidelAlgorithm) -> tuple[list[_Op], list[int]]:
        """Per schedule phase, the operations the algorithm's ``step`` performs, in order
        (input overrides after every copy, a no-op while there are none)."""
        ops: list[_Op] = []
        starts = [0]
        for phase in range(self.schedule.period):
            if isinstance(alg, GaussSeidelAlgorithm):
                for _s, i, steps, reads, _h in alg._plan(phase):
                    if steps:
                        ops += [_Op(OP_SET, i), _Op(OP_STEP, i)]
                    if reads:
                        ops += [_Op(OP_GET, i), _Op(OP_COPY, 1 + i), _Op(OP_UFORCE, 0)]
            else:
                stepping, reading = self.schedule.at(phase)
                for i in stepping:
                    ops += [_Op(OP_SET, i), _Op(OP_STEP, i)]
                ops += [_Op(OP_GET, i) for i in reading]
                ops += [_Op(OP_COPY, 0), _Op(OP_UFORCE, 0)]
            starts.append(len(ops))
        return ops, starts

    def _refresh(self) -> None:
        """Point the plan at the current overrides and recorder buffers (cheap; in place)."""
        ex = self.exchange
        overrides = (ex._u_force_arrays, list(ex.output_forces))
        if self._overrides is None or overrides[0] is not self._overrides[0] or any(
                a is not b for a, b in zip(overrides[1], self._overrides[1], strict=True)):
            keep: list[Any] = []
            for i, forced in enumerate(ex.output_forces):
                rows = [_Force(arr.ctypes.data, int(j), float(v), _kind(arr), 0)
                        for arr, j, v in forced]
                self._slave_structs[i].forces = _struct_array(_Force, rows, keep)
                self._slave_structs[i].n_forces = len(rows)
            uforces = []
            for U, idx, vals in ex._u_force_arrays:
                vals_a = np.ascontiguousarray(vals, dtype=U.dtype)
                keep.append(vals_a)
                uforces.append(_UForce(U.ctypes.data, _i64(idx, keep), vals_a.ctypes.data,
                                       len(idx), _kind(U), 0))
            self.plan.uforces = _struct_array(_UForce, uforces, keep)
            self.plan.n_uforces = len(uforces)
            self._override_keep = keep
            self._overrides = overrides
        for k, rec in enumerate(self.recorders):
            buffers = self._rec_buffers[k]
            if buffers is None or rec._time is not buffers[0] or rec._data is not buffers[1]:
                self._set_recorder(k, rec)
            self._recs[k].rows = rec._rows  # Python may have recorded in between
            self._recs[k].last_step = rec._last_step

    def _set_recorder(self, k: int, rec: Recorder) -> None:
        ex = self.exchange
        items = []
        for col, name in enumerate(rec.names):
            kind, j = ex.y_index[name]
            Y = ex.Y[kind]
            items.append(_Item(Y.ctypes.data, j, col, _kind(Y), 0))
        data, time = rec._data, rec._time
        if not (data.flags.c_contiguous and data.dtype == np.float64
                and time.flags.c_contiguous and time.dtype == np.float64):
            raise TypeError("recorder buffers must be contiguous float64")
        self._rec_items[k] = (_Item * max(1, len(items)))(*items)
        r = self._recs[k]
        r.time, r.data = time.ctypes.data, data.ctypes.data
        r.capacity, r.columns = min(data.shape[0], time.shape[0]), data.shape[1]
        r.every, r.items, r.n_items = rec.every, ctypes.addressof(self._rec_items[k]), len(items)
        self._rec_buffers[k] = (time, data)

    def current(self) -> bool:
        """Whether the plan still matches the algorithm's exchange and schedule (else build a
        new one: observers or manipulators added variables)."""
        alg = self.algorithm
        return alg.exchange is self.exchange and alg.schedule is self.schedule

    # ------------------------------------------------------------------ running
    def run(self, n: int, n_end: int) -> int:
        """Step from ``n`` towards ``n_end``; return the steps completed (the new ``n``).

        Returns early when the recorder buffer is full (it is grown here; call again) or the
        stop flag is set. Raises what the slave raises for a failed call (``FMUError`` or
        ``FMUTerminated``, with the time of the failing step), after syncing the recorder and
        slave times so the results so far are kept.
        """
        out = self.outcome
        self._refresh()
        for i, s in enumerate(self.slaves):
            self.last_time[i] = np.nan if s.time is None else s.time
        self.lib.core_run(ctypes.addressof(self.plan), n, n_end, ctypes.addressof(out))
        self._sync()
        if out.reason == FAILED:
            self._raise(out)
        if out.reason == RECORDER_FULL:
            for rec in self.recorders:
                if rec._rows >= min(rec._time.shape[0], rec._data.shape[0]):
                    rec._grow()
        return int(out.steps)

    def floor(self, n: int, n_end: int) -> None:
        """Issue only the plan's FMI calls for steps ``n .. n_end-1`` (benchmark floor)."""
        self.lib.core_floor(ctypes.addressof(self.plan), n, n_end)

    def _sync(self) -> None:
        for rec, r in zip(self.recorders, self._recs, strict=False):
            rec._rows = int(r.rows)
            rec._last_step = int(r.last_step)
        for s, t, cb in zip(self.slaves, self.last_time, self.callbacks, strict=True):
            if cb is None and not np.isnan(t):
                s.time = float(t)

    def _raise(self, out: _Outcome) -> None:
        i = int(out.slave)
        slave = self.slaves[i]
        cb = self.callbacks[i]
        if cb is not None:
            err, cb.error = cb.error, None
            if err is None:  # pragma: no cover - the callbacks return Error only on exceptions
                err = FMUError(slave.name, "fmi2DoStep", slave.time, int(out.status))
            raise err
        assert isinstance(slave, FMUSlave)
        function = ("fmi2DoStep" if out.function == DO_STEP_ID
                    else self.function_names[int(out.function)])
        slave.raise_for_status(function, int(out.status))
