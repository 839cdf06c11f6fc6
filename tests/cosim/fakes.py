"""In-memory test slaves (no FMU): adders, ZOH first-order lags, static gains."""

from __future__ import annotations

import math

from cosim import InMemorySlave, Variable


def real(name: str, vr: int, causality: str, start: float = 0.0,
         variability: str = "continuous") -> Variable:
    """A Real variable."""
    if causality == "parameter":
        variability = "tunable" if variability == "continuous" else variability
    return Variable(name, vr, "Real", causality, variability, start)


def adder(name: str, increment: float = 1.0) -> InMemorySlave:
    """``y(t+h) = u(t) + increment`` (libcosim's chain test element)."""
    def step(s, t, h):
        s.values["y"] = s.values["u"] + increment
    return InMemorySlave(name, [real("u", 0, "input"), real("y", 1, "output")], step=step)


def clock(name: str) -> InMemorySlave:
    """Output ``y`` = the time at the end of the last step; logs every (t, h) it was given."""
    def step(s, t, h):
        s.extra_state.setdefault("steps", []).append((t, h))
        s.values["y"] = t + h
    return InMemorySlave(name, [real("u", 0, "input"), real("y", 1, "output")], step=step)


def lag(name: str, rate: float, x0: float) -> InMemorySlave:
    """``x' = −rate·x + u`` advanced exactly with ``u`` held (ZOH); ``y = x``."""
    def step(s, t, h):
        phi = math.exp(-rate * h)
        gamma = (1.0 - phi) / rate
        s.values["y"] = phi * s.values["y"] + gamma * s.values["u"]
    return InMemorySlave(name, [real("u", 0, "input"), real("y", 1, "output", x0)], step=step)


def gain(name: str, k: float) -> InMemorySlave:
    """Static gain ``y = k·u`` evaluated in the step with the held input."""
    def step(s, t, h):
        s.values["y"] = k * s.values["u"]
    return InMemorySlave(name, [real("u", 0, "input"), real("y", 1, "output")], step=step)


class FeedthroughGain(InMemorySlave):
    """``y = k·u + b`` updated whenever the input is set (also in initialisation mode)."""

    def __init__(self, name: str, k: float, b: float = 0.0) -> None:
        super().__init__(name, [real("u", 0, "input"), real("y", 1, "output")])
        self.k, self.b = k, b

    def set_inputs(self) -> None:
        super().set_inputs()
        self.values["y"] = self.k * self.values["u"] + self.b

    def step(self, time: float, step_size: float) -> None:
        self.values["y"] = self.k * self.values["u"] + self.b
