"""The execution's use of the compiled stepping core (:mod:`cosim.core`).

:class:`CoreStepping` decides per plan whether the core steps (``meta["stepping"]`` is
``"core"`` or ``"python"``, with the one-line reason in ``meta["stepping_notice"]``) and runs
spans of base steps in it, handing back to Python where a manipulator acts before a step,
where an observer other than the core-filled recorder acts after one, and every
``core_max_steps`` steps (a stop request ends the C loop after the current step). Errors:
``RuntimeError`` when ``core=True`` and the core cannot handle the run; FMI errors inside the
core are raised as the Python path raises them.
"""

from __future__ import annotations

from typing import Any

from . import interrupt
from .core import CorePlan, is_plain_recorder, load_library, unsupported_reason
from .execution_access import ExecutionAccess
from .fmu_slave import FMUSlave
from .observers import Observer

__all__ = ["CoreStepping"]


class CoreStepping(ExecutionAccess):
    """Stepping spans of an execution in the compiled core (see the module docstring)."""

    _core_mode: bool | None
    _core_max_steps: int
    _core_plan: CorePlan | None

    def _use_core(self) -> bool:
        """Decide (once per plan) whether the compiled core steps; note why not in meta."""
        if self._core_mode is False:
            self.meta["stepping"] = "python"
            return False
        plan = self._core_plan
        if plan is not None and plan.current():
            self.meta["stepping"] = "core"
            return True
        lib, notice = load_library()
        if not notice:
            notice = unsupported_reason(self.algorithm, self.algorithm.schedule.period)
        if not notice and self._core_mode is None:
            python = [s.name for s in self.slaves if not isinstance(s, FMUSlave)]
            if python:
                notice = f"Python slaves ({', '.join(python)}) step in Python"
        if notice:
            if self._core_mode:
                raise RuntimeError(f"core=True but {notice}")
            self.meta["stepping"] = "python"
            self.meta["stepping_notice"] = notice
            self._core_plan = None
            return False
        recorder: Any = next((o for o in self._observers if is_plain_recorder(o)), None)
        stop = None if self._core_plan is None else self._core_plan.stop
        algorithm: Any = self.algorithm  # unsupported_reason() accepted it: Jacobi or GS
        self._core_plan = CorePlan(lib, algorithm, self.start_time, self.step_size,
                                   recorder, stop)
        self.meta["stepping"] = "core"
        self.meta.pop("stepping_notice", None)
        return True

    def _run_core(self, n_end: int) -> None:
        """Step to ``n_end`` in the core, handing back to Python where it is needed: where a
        manipulator acts before a step, where an observer other than the core-filled recorder
        acts after one (:meth:`Observer.next_call_step`), every ``core_max_steps`` steps."""
        plan = self._core_plan
        assert plan is not None
        observers = [o for o in self._observers if o is not plan.recorder]
        stop = plan.stop  # shared by the plans of this execution

        def request_stop() -> None:  # from the signal handler: end the C loop after this step
            stop.value = 1

        interrupt.add_listener(request_stop)
        try:
            self._run_core_loop(self._n, n_end, observers)
        finally:
            interrupt.remove_listener(request_stop)
            stop.value = 0

    def _run_core_loop(self, n: int, n_end: int, observers: list[Observer]) -> None:
        plan = self._core_plan
        assert plan is not None
        t0, h = self.start_time, self.step_size
        manipulators = self._manipulators
        while n < n_end:
            limit = min(n_end, n + self._core_max_steps)
            if observers:
                limit = min(limit, *(max(n + 1, o.next_call_step(n + 1)) for o in observers))
            if manipulators:
                t = t0 + n * h
                for m in manipulators:
                    if m.next_action_step(n) <= n:
                        m.step_commencing(n, t)
                limit = min(limit, *(max(n + 1, m.next_action_step(n + 1))
                                     for m in manipulators))
                if not plan.current():  # an override added a variable to the exchange
                    self._use_core()
                    plan = self._core_plan
                    assert plan is not None
            try:
                n = plan.run(n, limit)
            finally:
                self._n = int(plan.outcome.steps)
            for o in observers:  # the steps in between are no-ops for them (next_call_step)
                o.step_complete(n, t0 + n * h)
            if plan.stop.value and interrupt.requested() is not None:
                self.meta.setdefault("interrupted", {
                    "signal": interrupt.signal_name(interrupt.requested() or 0),
                    "time": t0 + n * h})
                interrupt.check(t0 + n * h)
