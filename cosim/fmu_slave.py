"""An FMI 2.0 co-simulation FMU as a slave, driven through fmpy's low-level ctypes functions.

Value references are resolved by name from ``modelDescription.xml``; per step
:class:`FMUSlave` makes one batched ``fmi2SetXXX`` before and one ``fmi2GetXXX`` after
``fmi2DoStep`` per base type, calling fmpy's raw ctypes functions on preallocated buffers
(numpy arrays shared with the exchange, so no per-call allocation). Every FMI status is
checked; an error raises :class:`~cosim.slave.FMUError` naming the instance, the FMI function,
the time and the last log lines the FMU wrote (captured per instance through the logger
callback).
"""

from __future__ import annotations

import ctypes
import itertools
import pathlib
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .slave import (
    BASE_TYPE_DTYPES,
    DISCARD,
    ERROR,
    FATAL,
    OK,
    WARNING,
    FMUError,
    FMUTerminated,
    Slave,
    status_name,
)
from .ssp.system import Component

__all__ = ["FMUSlave"]


# fmpy's native logger proxy (which formats the variadic message) stores ONE Python logger
# process-wide, so per-instance closures would all end up in the last instance's log. Every
# FMUSlave therefore shares one callback and passes its own id as ``componentEnvironment``;
# the dispatcher routes each message back to the instance it came from, and prints a message
# of any other FMU in the process as fmpy's default logger would.
_LOG_TARGETS: dict[int, weakref.ReferenceType[FMUSlave]] = {}
_LOG_IDS = itertools.count(1)


def _dispatch_log(env: Any, instance: bytes, status: int, category: bytes,
                  message: bytes) -> None:
    ref = _LOG_TARGETS.get(int(env or 0))
    target = ref() if ref is not None else None
    if target is None:  # unknown environment: route by instance name (last registered)
        name = instance.decode("utf-8", "replace") if instance else ""
        for r in reversed(list(_LOG_TARGETS.values())):
            t = r()
            if t is not None and t.name == name:
                target = t
                break
    if target is not None:
        target._on_log(status, category, message)
    else:  # an FMU instantiated by other code in this process (fmpy's proxy is process-wide)
        from fmpy.fmi1 import printLogMessage

        printLogMessage(env, instance, status, category, message)


_LOGGER_CALLBACK: Any = None


def _logger_callback() -> Any:
    global _LOGGER_CALLBACK
    if _LOGGER_CALLBACK is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE

        _LOGGER_CALLBACK = fmi2CallbackLoggerTYPE(_dispatch_log)
    return _LOGGER_CALLBACK


class FMUSlave(Slave):
    """An FMI 2.0 co-simulation FMU driven through fmpy's low-level ctypes functions.

    Parameters
    ----------
    component : Component
        The component (FMU path, variables, identifiers) from :func:`cosim.load_system`.
    logging_on : bool
        ``loggingOn`` argument of ``fmi2Instantiate``. On by default: pythonfmu 0.7.0
        forwards the messages an FMU logs (our parameter errors) only when it is true.
    log_callback : callable, optional
        Called as ``log_callback(instance, status_name, category, message)`` for every log
        message, in addition to storing it in :attr:`log`.

    Notes
    -----
    The FMU is unpacked once per process (:func:`cosim.ssp.archive.unpacked`, removed at
    exit): the instances of one FMU, and the runs after the first, share that copy and load
    the one shared library (``dlopen`` counts its users). :meth:`close` calls ``fmi2Terminate`` (not
    after an Error/Fatal status, which FMI forbids), then ``fmi2FreeInstance`` and unloads the
    library, each step guarded so that a failure in one never skips the next. After
    ``fmi2Fatal`` no further call is made (FMI 2.0 §2.1.3 forbids it, and pythonfmu 0.7.0
    frees its Python object on a fatal error, so ``fmi2FreeInstance`` would free it twice):
    the instance and its library are leaked instead.
    """

    def __init__(
        self,
        component: Component,
        *,
        logging_on: bool = True,
        log_callback: Callable[[str, str, str, str], None] | None = None,
    ) -> None:
        super().__init__()
        if component.fmu_path is None:
            raise ValueError(f"component {component.name!r} has no FMU file")
        self.name = component.name
        self.variables = component.variables
        self.can_get_and_set_state = component.can_get_and_set_state
        self._component = component
        self._logging_on = logging_on
        self._log_callback = log_callback
        self._fmu: Any = None
        self._c: Any = None
        self._phase = "new"  # new, instantiated, initializing, stepping, failed, closed
        self._worst = OK
        self._getters: list[tuple[Any, Any, int, Any, str]] = []
        self._setters: list[tuple[Any, Any, int, Any, str]] = []
        self._keep: list[Any] = []  # ctypes objects that must outlive the calls
        self._n_errors = 0  # log messages with status >= Error
        self._log_id = next(_LOG_IDS)
        _LOG_TARGETS[self._log_id] = weakref.ref(self)

    # ------------------------------------------------------------------ logging
    def _on_log(self, status: int, category: bytes, message: bytes) -> None:
        if status >= ERROR:
            self._n_errors += 1
        text = message.decode("utf-8", "replace") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        label = status_name(status)
        line = f"[{label}] {cat}: {text}" if cat else f"[{label}] {text}"
        self.log.append(line)
        if self._log_callback is not None:
            self._log_callback(self.name, status_name(status), cat, text)

    def _fail(self, status: int, function: str, detail: str = "") -> FMUError:
        self._worst = max(self._worst, status)
        if status >= ERROR:
            self._phase = "failed"
        return FMUError(self.name, function, self.time, status, list(self.log), detail)

    def _check(self, status: int, function: str) -> None:
        if status > WARNING:
            raise self._fail(status, function)

    def _check_logged_errors(self, before: int, function: str) -> None:
        """An FMU that logs an Error message has failed, whatever status it returned
        (pythonfmu 0.7.0 cannot return fmi2Error from Python; see fmus/gyrostab_slave.py)."""
        if self._n_errors > before:
            raise self._fail(ERROR, function, "the FMU logged an error")

    # ------------------------------------------------------------------ lifecycle
    def instantiate(self) -> None:
        """Unpack the FMU, load its library and call ``fmi2Instantiate``."""
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
        )

        from .ssp import archive

        comp = self._component
        path = pathlib.Path(comp.fmu_path)  # type: ignore[arg-type]
        try:
            # untrusted archive: size-checked, one copy per process shared by the instances
            unzip = str(path) if path.is_dir() else str(archive.unpacked(path, "fmu"))
            self._fmu = FMU2Slave(
                guid=comp.guid,
                unzipDirectory=unzip,
                modelIdentifier=comp.model_identifier,
                instanceName=self.name,
            )
        except archive.WriteError:
            raise  # names the file; not the FMU's fault
        except Exception as exc:
            raise FMUError(self.name, "fmi2Instantiate", None, FATAL, (),
                           f"cannot load {comp.source!r}: {exc}") from exc
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _logger_callback()
        callbacks.componentEnvironment = self._log_id
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))
        except Exception:  # pragma: no cover - the proxy only formats varargs messages
            pass
        self._keep.append(callbacks)
        try:
            self._fmu.instantiate(callbacks=callbacks, loggingOn=self._logging_on)
        except Exception as exc:
            self._release_library()
            raise FMUError(self.name, "fmi2Instantiate", None, FATAL, list(self.log),
                           str(exc)) from exc
        self._c = self._fmu.component
        fns = self._fmu._functions
        self._fn = {name: fns[name] for name in fns}
        self._phase = "instantiated"

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        """``fmi2SetupExperiment`` then ``fmi2EnterInitializationMode``."""
        self.time = start_time
        before = self._n_errors
        st = self._fn["fmi2SetupExperiment"](
            self._c, 0, 0.0, start_time, 0 if stop_time is None else 1,
            0.0 if stop_time is None else stop_time,
        )
        self._check(st, "fmi2SetupExperiment")
        self._check_logged_errors(before, "fmi2SetupExperiment")
        self._check(self._fn["fmi2EnterInitializationMode"](self._c),
                    "fmi2EnterInitializationMode")
        self._check_logged_errors(before, "fmi2EnterInitializationMode")
        self._phase = "initializing"

    def exit_initialization_mode(self) -> None:
        """``fmi2ExitInitializationMode``."""
        before = self._n_errors
        self._check(self._fn["fmi2ExitInitializationMode"](self._c),
                    "fmi2ExitInitializationMode")
        self._check_logged_errors(before, "fmi2ExitInitializationMode")
        self._phase = "stepping"

    def do_step(self, time: float, step_size: float) -> None:
        """``fmi2DoStep(time, step_size, noSetFMUStatePriorToCurrentPoint=true)``.

        Raises
        ------
        FMUTerminated
            ``fmi2Discard`` with ``fmi2Terminated`` true and no error logged: the FMU ended
            the simulation.
        FMUError
            Any other status above Warning.
        """
        self.time = time
        st = self._do_step(self._c, time, step_size, 1)
        if st:
            self._step_status(st)

    def _step_status(self, st: int) -> None:
        if st == WARNING:
            return
        if st == DISCARD:
            terminated = ctypes.c_int(0)
            try:
                qs = self._fn["fmi2GetBooleanStatus"](self._c, 3, ctypes.byref(terminated))
            except Exception:
                qs = ERROR
            # pythonfmu reports terminated=true after any refused step; it is a requested end
            # only if the FMU logged no error (otherwise it is the FMU's way to fail)
            if qs == OK and terminated.value and self._n_errors == 0:
                raise FMUTerminated(self.name, "fmi2DoStep", self.time, st, list(self.log),
                                    "the FMU requested the end of the simulation")
            raise self._fail(st, "fmi2DoStep",
                             "step discarded (the fixed-step master cannot retry shorter steps)")
        raise self._fail(st, "fmi2DoStep")

    def close(self) -> None:
        """Terminate (if initialised and not failed) and free; idempotent."""
        if self._fmu is None:
            return
        if self._worst >= FATAL:
            self._c = None
            self._fmu = None
            self._phase = "closed"
            return
        try:
            # fmi2Terminate is legal after initialisation only (FMI 2.0 CS state machine)
            if self._c is not None and self._phase == "stepping":
                try:
                    self._fn["fmi2Terminate"](self._c)
                except Exception:  # pragma: no cover - never let terminate block freeing
                    pass
        finally:
            try:
                if self._c is not None:
                    self._fn["fmi2FreeInstance"](self._c)
            except Exception:  # pragma: no cover
                pass
            finally:
                self._c = None
                self._release_library()
                self._phase = "closed"
                _LOG_TARGETS.pop(self._log_id, None)

    def _release_library(self) -> None:
        try:
            if self._fmu is not None:
                self._fmu.freeLibrary()
        except Exception:  # pragma: no cover
            pass
        finally:
            self._fmu = None

    # ------------------------------------------------------------------ exchange
    def bind(self, get, set_) -> None:
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        ptr_types = {"Real": ctypes.POINTER(fmi2Real),
                     "Integer": ctypes.POINTER(ctypes.c_int),
                     "Boolean": ctypes.POINTER(ctypes.c_int)}
        vr_type = ctypes.POINTER(fmi2ValueReference)
        self._getters, self._setters, self._keep_bufs = [], [], []
        for table, direction, target in ((get, "Get", self._getters),
                                         (set_, "Set", self._setters)):
            for base_type, (refs, values) in table.items():
                if len(refs) == 0:
                    continue
                refs = np.ascontiguousarray(refs, dtype=np.uint32)
                if values.dtype != BASE_TYPE_DTYPES[base_type] or not values.flags.c_contiguous:
                    raise TypeError(f"{self.name}: {base_type} buffer must be contiguous "
                                    f"{BASE_TYPE_DTYPES[base_type].__name__}")
                self._keep_bufs.extend([refs, values])
                fname = f"fmi2{direction}{base_type}"
                target.append((self._fn[fname], refs.ctypes.data_as(vr_type), len(refs),
                               values.ctypes.data_as(ptr_types[base_type]), fname))
        self._do_step = self._fn["fmi2DoStep"]
        # fast paths for the common single-type case
        self._get1 = self._getters[0] if len(self._getters) == 1 else None
        self._set1 = self._setters[0] if len(self._setters) == 1 else None

    def native_calls(self) -> tuple[int, Any, list[tuple], list[tuple]]:
        """What the stepping core (:mod:`cosim.core`) calls: ``(component, fmi2DoStep,
        setters, getters)``, each setter/getter ``(ctypes function, value refs pointer, count,
        values pointer, function name)`` as bound by :meth:`bind` (the same instance and
        buffers as the Python path)."""
        return self._c, self._do_step, list(self._setters), list(self._getters)

    def raise_for_status(self, function: str, status: int) -> None:
        """Raise what the Python path raises when ``function`` returned ``status`` (> Warning)
        at :attr:`time` (``fmi2DoStep``: :class:`FMUTerminated` for a requested end)."""
        if function == "fmi2DoStep":
            self._step_status(status)
        raise self._fail(status, function)

    def get_outputs(self) -> None:
        """One ``fmi2GetXXX`` per bound base type into the exchange buffers."""
        c = self._c
        for fn, vr, n, buf, fname in self._getters:
            st = fn(c, vr, n, buf)
            if st > WARNING:
                raise self._fail(st, fname)

    def set_inputs(self) -> None:
        """One ``fmi2SetXXX`` per bound base type from the exchange buffers."""
        c = self._c
        for fn, vr, n, buf, fname in self._setters:
            st = fn(c, vr, n, buf)
            if st > WARNING:
                raise self._fail(st, fname)

    def get_values(self, base_type: str, refs: Sequence[int]) -> list[Any]:
        """Read ``refs`` of the base type ``base_type`` (one FMI call)."""
        n = len(refs)
        vr = (ctypes.c_uint * n)(*refs)
        if base_type == "String":
            out = (ctypes.c_char_p * n)()
            self._check(self._fn["fmi2GetString"](self._c, vr, n, out), "fmi2GetString")
            return [(v or b"").decode("utf-8") for v in out]
        ctype = ctypes.c_double if base_type == "Real" else ctypes.c_int
        buf: ctypes.Array[Any] = (ctype * n)()
        fname = f"fmi2Get{'Integer' if base_type == 'Enumeration' else base_type}"
        self._check(self._fn[fname](self._c, vr, n, buf), fname)
        if base_type == "Boolean":
            return [bool(v) for v in buf]
        return list(buf)

    def set_values(self, base_type: str, refs: Sequence[int], values: Sequence[Any]) -> None:
        """Write ``values`` to ``refs`` of the base type ``base_type`` (one FMI call)."""
        n = len(refs)
        vr = (ctypes.c_uint * n)(*refs)
        arr: ctypes.Array[Any]
        if base_type == "String":
            arr = (ctypes.c_char_p * n)(*[str(v).encode("utf-8") for v in values])
            fname = "fmi2SetString"
        elif base_type == "Real":
            arr = (ctypes.c_double * n)(*[float(v) for v in values])
            fname = "fmi2SetReal"
        else:
            arr = (ctypes.c_int * n)(*[int(v) for v in values])
            fname = "fmi2SetBoolean" if base_type == "Boolean" else "fmi2SetInteger"
        self._check(self._fn[fname](self._c, vr, n, arr), fname)

    # ------------------------------------------------------------------ state
    def get_state(self, previous: Any = None) -> Any:
        """``fmi2GetFMUstate``; passing ``previous`` lets the FMU overwrite that snapshot."""
        if not self.can_get_and_set_state:
            return super().get_state(previous)
        state = previous if previous is not None else ctypes.c_void_p()
        self._check(self._fn["fmi2GetFMUstate"](self._c, ctypes.byref(state)),
                    "fmi2GetFMUstate")
        return state

    def set_state(self, state: Any) -> None:
        """``fmi2SetFMUstate``."""
        if not self.can_get_and_set_state:
            super().set_state(state)
        self._check(self._fn["fmi2SetFMUstate"](self._c, state), "fmi2SetFMUstate")

    def free_state(self, state: Any) -> None:
        """``fmi2FreeFMUstate`` (ignored after the instance is freed)."""
        if self._c is not None and state is not None:
            self._check(self._fn["fmi2FreeFMUstate"](self._c, ctypes.byref(state)),
                        "fmi2FreeFMUstate")
