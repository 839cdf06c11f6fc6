"""In-process tests of the generic FMU adapter (``fmus/gyrostab_slave.py``), no zip involved.

The adapter is exercised on three tiny stand-in blocks defined here (a continuous first-order
lag with direct feedthrough, a sampled accumulator with seeded noise, a sine source), whose
closed forms are known, so these tests do not depend on the real gyrostab blocks.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
from pythonfmu.enums import Fmi2Status

from gyrostab.block import ContinuousBlock, DiscreteBlock, SourceBlock
from gyrostab.schema import BlockParams, param

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fmus"))

from gyrostab_slave import GyrostabSlave  # noqa: E402


# ---------------------------------------------------------------------------- stand-in blocks
@dataclasses.dataclass(frozen=True)
class LagParams(BlockParams):
    block = "lag"
    time_constant: float = param(
        "s", "tau of dx/dt = (u - x)/tau", minimum=0.0, exclusive_minimum=True
    )
    feedthrough: float = param("", "d of y2 = x + d*u")
    initial_value: float = param("", "x(0)")
    mode: str = param("", "unused switch", kind="string", choices=("a", "b"))



def _lag_step(t, x, u, p, h):
    # exact ZOH solution of dx/dt = (u - x)/tau
    decay = math.exp(-h / p.time_constant)
    return np.array([u[0] + (x[0] - u[0]) * decay])


LAG = ContinuousBlock(
    name="lag",
    params=LagParams,
    state_names=("value",),
    input_names=("u",),
    output_names=("x", "y"),
    initial_state=lambda p: np.array([p.initial_value]),
    derivatives=lambda t, x, u, p: np.array([(u[0] - x[0]) / p.time_constant]),
    outputs=lambda t, x, u, p: np.array([x[0], x[0] + p.feedthrough * u[0]]),
    step=_lag_step,
)

LAG_DEFAULT = LagParams(time_constant=0.5, feedthrough=2.0, initial_value=1.0, mode="a")


@dataclasses.dataclass(frozen=True)
class CounterParams(BlockParams):
    block = "counter"
    sample_period: float = param("s", "T", minimum=0.0, exclusive_minimum=True)
    noise: float = param("", "std of the added noise", minimum=0.0)
    seed: int = param("", "RNG seed", kind="integer", minimum=0)


COUNTER = DiscreteBlock(
    name="counter",
    params=CounterParams,
    state_names=("count", "sum"),
    input_names=("u",),
    output_names=("count", "sum"),
    initial_state=lambda p: np.zeros(2),
    update=lambda t, x, u, p, rng: np.array([x[0] + 1.0, x[1] + u[0] + p.noise * rng.normal()]),
    outputs=lambda t, x, p: x.copy(),
    sample_period=lambda p: p.sample_period,
)

COUNTER_DEFAULT = CounterParams(sample_period=0.002, noise=0.1, seed=7)


@dataclasses.dataclass(frozen=True)
class SineParams(BlockParams):
    block = "sine"
    amplitude: float = param("N.m", "A")
    frequency: float = param("Hz", "f", minimum=0.0)


SINE = SourceBlock(
    name="sine",
    params=SineParams,
    output_names=("tau_wave",),
    outputs=lambda t, p: np.array([p.amplitude * math.sin(2 * math.pi * p.frequency * t)]),
)


class Lag(GyrostabSlave):
    """Stand-in continuous slave."""

    block_name = "lag"

    @classmethod
    def load_block(cls):
        return LAG

    @classmethod
    def default_params(cls):
        return LAG_DEFAULT


class Counter(GyrostabSlave):
    """Stand-in discrete slave."""

    block_name = "counter"

    @classmethod
    def load_block(cls):
        return COUNTER

    @classmethod
    def default_params(cls):
        return COUNTER_DEFAULT


class Sine(GyrostabSlave):
    """Stand-in source slave."""

    block_name = "sine"

    @classmethod
    def load_block(cls):
        return SINE

    @classmethod
    def default_params(cls):
        return SineParams(amplitude=2.0, frequency=0.5)


# ---------------------------------------------------------------------------- helpers
def vr(slave: GyrostabSlave, name: str) -> int:
    return next(v.value_reference for v in slave.variable_info if v.name == name)


def start(cls, **values) -> GyrostabSlave:
    slave = cls(instance_name="test")
    for name, value in values.items():
        info = next(v for v in slave.variable_info if v.name == name)
        setter = {
            "real": slave.set_real,
            "integer": slave.set_integer,
            "boolean": slave.set_boolean,
            "string": slave.set_string,
        }[info.kind]
        setter([info.value_reference], [value])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave._exit_status = slave.exit_initialization_mode()
    return slave


def errors(slave: GyrostabSlave) -> list[str]:
    return [m.msg for m in slave.log_queue if m.status == Fmi2Status.error]


# ---------------------------------------------------------------------------- registration
def test_variables_follow_the_block_descriptor():
    slave = Lag(instance_name="x")
    names = [(v.name, v.causality, v.variability) for v in slave.variable_info]
    assert names == [
        ("time_constant", "parameter", "tunable"),
        ("feedthrough", "parameter", "tunable"),
        ("initial_value", "parameter", "fixed"),
        ("mode", "parameter", "fixed"),
        ("u", "input", "continuous"),
        ("x", "output", "continuous"),
        ("y", "output", "continuous"),
        ("state.value", "local", "continuous"),
    ]
    assert [v.value_reference for v in slave.variable_info] == list(range(8))
    start_values = {v.name: v.start for v in slave.variable_info if v.causality == "parameter"}
    assert start_values == LAG_DEFAULT.to_dict()
    assert slave.get_string([vr(slave, "mode")]) == ["a"]
    # the exclusive minimum cannot be written as FMI min=, so it is left out
    assert next(v for v in slave.variable_info if v.name == "time_constant").minimum is None


def test_type_mismatch_is_a_type_error():
    slave = Lag(instance_name="x")
    with pytest.raises(TypeError, match="valueReference=3"):
        slave.get_real([vr(slave, "mode")])


# ---------------------------------------------------------------------------- stepping
def test_continuous_steps_reproduce_the_block_exactly():
    slave = start(Lag, u=3.0)
    h = 1e-3
    x = LAG.initial_state(LAG_DEFAULT)
    u_of_k = [3.0, 3.0, -1.0, 0.5, 2.0]
    for k, u in enumerate(u_of_k):
        slave.set_real([vr(slave, "u")], [u])
        assert slave.do_step(k * h, h)
        x = LAG.step(k * h, x, np.array([u]), LAG_DEFAULT, h)
        # same code on the same floats: bit-identical
        assert slave.get_real([vr(slave, "x")]) == [x[0]]
    # feedthrough: y reflects an input set after the step at once
    slave.set_real([vr(slave, "u")], [10.0])
    assert slave.get_real([vr(slave, "y")]) == [x[0] + 2.0 * 10.0]
    assert slave._feedthrough


def test_discrete_block_samples_at_multiples_of_its_period():
    # T = 2 ms, h = 1 ms: samples at t = 0, 2, 4 ms (start of every other step)
    slave = start(Counter, noise=0.0)
    h = 1e-3
    counts = []
    for k in range(6):
        slave.set_real([vr(slave, "u")], [float(k)])
        assert slave.do_step(k * h, h)
        counts.append(slave.get_real([vr(slave, "count"), vr(slave, "sum")]))
    assert counts == [[1, 0], [1, 0], [2, 2], [2, 2], [3, 6], [3, 6]]


def test_discrete_block_with_a_step_longer_than_its_period_updates_every_sample():
    slave = start(Counter, noise=0.0)
    slave.set_real([vr(slave, "u")], [1.0])
    assert slave.do_step(0.0, 0.01)  # 5 samples (0, 2, 4, 6, 8 ms) with the held input
    assert slave.get_real([vr(slave, "count"), vr(slave, "sum")]) == [5.0, 5.0]


def test_discrete_sampling_is_robust_to_accumulated_time():
    # t accumulated by repeated addition drifts by ~1e-16 s; the integer sample index does not
    slave = start(Counter, noise=0.0, sample_period=1e-3)
    t = 0.0
    for _ in range(10_000):
        assert slave.do_step(t, 1e-4)
        t += 1e-4
    # 10 000 steps of 0.1 ms = 1 s = exactly 1000 samples of 1 ms
    assert slave.get_real([vr(slave, "count")]) == [1000.0]


def test_source_outputs_at_end_of_step():
    slave = start(Sine)
    assert slave.do_step(0.0, 0.25)
    assert slave.get_real([0 + 2]) == [2.0 * math.sin(2 * math.pi * 0.5 * 0.25)]


# ---------------------------------------------------------------------------- errors
def test_invalid_parameter_gives_error_status_and_a_named_message():
    slave = start(Lag, time_constant=-1.0)
    assert slave._exit_status == Fmi2Status.error
    assert errors(slave) == ["lag.time_constant = -1.0: must be > 0"]
    assert slave.do_step(0.0, 1e-3) is False  # refused, not raised
    assert slave.failure == "lag.time_constant = -1.0: must be > 0"


def test_unknown_choice_is_rejected_naming_the_parameter():
    slave = start(Lag, mode="zzz")
    assert slave._exit_status == Fmi2Status.error
    assert errors(slave)[0].startswith("lag.mode = 'zzz': must be one of a, b")


def test_nan_input_is_reported_with_name_and_time():
    slave = start(Lag)
    assert slave.do_step(0.0, 1e-3)
    slave.set_real([vr(slave, "u")], [float("nan")])
    assert slave.do_step(1e-3, 1e-3) is False
    assert errors(slave) == ["lag.u = nan at t = 0.001 s: input must be finite"]


def test_tunable_parameter_takes_effect_at_next_step_and_is_revalidated():
    slave = start(Lag, u=1.0)
    assert slave.do_step(0.0, 1e-3)
    slave.set_real([vr(slave, "feedthrough")], [5.0])
    assert slave.do_step(1e-3, 1e-3)
    x, y = slave.get_real([vr(slave, "x"), vr(slave, "y")])
    assert y == x + 5.0 * 1.0
    slave.set_real([vr(slave, "time_constant")], [0.0])
    assert slave.do_step(2e-3, 1e-3) is False
    assert errors(slave) == ["lag.time_constant = 0.0: must be > 0"]


def test_fixed_parameter_cannot_change_after_initialisation():
    slave = start(Lag)
    slave.set_real([vr(slave, "initial_value")], [4.0])
    assert slave.do_step(0.0, 1e-3) is False
    assert "lag.initial_value = 4.0: is not tunable" in errors(slave)[0]


# ---------------------------------------------------------------------------- FMU state
def _run(slave, t0, n, h, inputs):
    out = []
    for k in range(n):
        if inputs:
            slave.set_real([vr(slave, "u")], [inputs(t0 + k * h)])
        assert slave.do_step(t0 + k * h, h)
        out.append(slave.get_real([v.value_reference for v in slave.variable_info
                                   if v.causality in ("output", "local")]))
    return out


@pytest.mark.parametrize("cls", [Lag, Counter, Sine])
def test_state_round_trip_is_bit_identical(cls):
    h = 1e-3
    inputs = None if cls is Sine else (lambda t: math.sin(7 * t))
    slave = start(cls)
    _run(slave, 0.0, 37, h, inputs)
    saved = slave._get_fmu_state()
    first = _run(slave, 37 * h, 50, h, inputs)
    slave._set_fmu_state(saved)
    assert _run(slave, 37 * h, 50, h, inputs) == first
    # through serialisation, into a fresh instance
    data = cls._fmu_state_to_bytes(saved)
    other = start(cls)
    other._set_fmu_state(cls._fmu_state_from_bytes(pickle.loads(pickle.dumps(data))))
    assert _run(other, 37 * h, 50, h, inputs) == first


def test_state_includes_rng_and_tuned_parameters():
    slave = start(Counter)
    _run(slave, 0.0, 10, 1e-3, lambda t: 1.0)
    saved = slave._get_fmu_state()
    slave.set_real([vr(slave, "noise")], [3.0])
    noisy = _run(slave, 0.01, 10, 1e-3, lambda t: 1.0)
    slave._set_fmu_state(saved)
    restored = _run(slave, 0.01, 10, 1e-3, lambda t: 1.0)
    assert restored != noisy  # the tuned noise level was rolled back too
    slave._set_fmu_state(saved)
    assert _run(slave, 0.01, 10, 1e-3, lambda t: 1.0) == restored


def test_step_size_noise_from_float_time_differences_is_removed():
    # libcosim passes h = t[k+1] - t[k] in doubles: 0.0010000000000000009, 0.0009999999999999992
    # ...; the adapter rounds h to 9 significant digits so the result is bit-identical to an
    # exact 1 ms step (and the blocks' (p, h)-keyed discretisation caches hit)
    exact, noisy = start(Lag, u=2.0), start(Lag, u=2.0)
    for k, h in enumerate([0.0010000000000000009, 0.0009999999999999992, 0.001]):
        assert exact.do_step(k * 1e-3, 1e-3)
        assert noisy.do_step(k * 1e-3, h)
        assert noisy.get_real([vr(noisy, "x")]) == exact.get_real([vr(exact, "x")])


def test_outputs_in_initialisation_mode_follow_parameters_and_inputs():
    # masters exchange values in initialisation mode (libcosim/ecos: N set/get passes)
    slave = Lag(instance_name="x")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set_real([vr(slave, "initial_value")], [20.0])
    slave.set_real([vr(slave, "u")], [1.5])
    assert slave.get_real([vr(slave, "x"), vr(slave, "y")]) == [20.0, 20.0 + 2.0 * 1.5]
    slave.set_real([vr(slave, "time_constant")], [-3.0])  # invalid: reported at exit only
    assert slave.get_real([vr(slave, "x")]) == [20.0]
    assert errors(slave) == []
    assert slave.exit_initialization_mode() == Fmi2Status.error
    assert errors(slave) == ["lag.time_constant = -3.0: must be > 0"]


# ---------------------------------------------------------------------------- the real six
#: docs/ARCHITECTURE.md "Block names, FMU model names and FMU variable names", with units.
CONTRACT = {
    "Wave": ("wave", {}, {"tau_wave": "N.m"}),
    "Ship": (
        "ship",
        {"tau_wave": "N.m", "tau_gyro": "N.m", "added_inertia": "kg.m2"},
        {"roll": "rad", "roll_rate": "rad/s", "roll_acc": "rad/s2"},
    ),
    "Gyro": (
        "gyro",
        {"roll_rate": "rad/s", "precession": "rad", "precession_rate": "rad/s",
         "roll_acc": "rad/s2"},
        {
            "tau_roll": "N.m",
            "tau_precession": "N.m",
            "spin_speed": "rad/s",
            "angular_momentum": "N.m.s",
            "added_roll_inertia": "kg.m2",
            "spin_torque": "N.m",
        },
    ),
    "Motor": (
        "motor",
        {"rate_cmd": "rad/s", "load_torque": "N.m"},
        {"precession": "rad", "precession_rate": "rad/s", "current": "A", "voltage": "V"},
    ),
    "Sensor": (
        "sensor",
        {"roll": "rad", "roll_rate": "rad/s", "roll_acc": "rad/s2", "precession": "rad"},
        {"roll_meas": "rad", "roll_rate_meas": "rad/s", "precession_meas": "rad"},
    ),
    "Controller": (
        "controller",
        {"roll_meas": "rad", "roll_rate_meas": "rad/s", "precession_meas": "rad"},
        {"rate_cmd": "rad/s"},
    ),
}


@pytest.mark.parametrize("model", list(CONTRACT))
def test_real_slaves_follow_the_wiring_contract(model):
    import importlib

    from gyrostab import parameters

    block_name, inputs, outputs = CONTRACT[model]
    slave = getattr(importlib.import_module(model), model)(instance_name=block_name)
    assert slave.block.name == block_name
    by_causality = {
        c: {v.name: v.unit for v in slave.variable_info if v.causality == c}
        for c in ("input", "output")
    }
    assert by_causality["input"] == inputs
    assert by_causality["output"] == outputs
    # every Params field is a parameter, start = the default set
    default = parameters.load(block_name).to_dict()
    starts = {v.name: v.start for v in slave.variable_info if v.causality == "parameter"}
    assert starts == default
    names = [v.name for v in slave.variable_info]
    assert len(names) == len(set(names))  # FMI names are unique


@dataclasses.dataclass(frozen=True)
class ClashParams(BlockParams):
    block = "sine"
    tau_wave: float = param("N.m", "a parameter named like the output")


class Clash(GyrostabSlave):
    """A block whose parameter shares its name with an output (FMI names must be unique)."""

    block_name = "sine"

    @classmethod
    def load_block(cls):
        return dataclasses.replace(SINE, params=ClashParams)

    @classmethod
    def default_params(cls):
        return ClashParams(tau_wave=1.0)


def test_parameter_named_like_a_signal_is_refused():
    with pytest.raises(ValueError, match=r"sine: parameter\(s\) tau_wave named like a signal"):
        Clash(instance_name="clash")


# ---------------------------------------------------------------------------- fast paths
def _lag_stepper(p, h):
    calls.append((p, h))
    decay = math.exp(-h / p.time_constant)

    def advance(t, x, u):
        x_next = u[0] + (x[0] - u[0]) * decay  # the arithmetic of _lag_step
        return [x_next], [x_next, x_next + p.feedthrough * u[0]]

    return advance


calls: list = []


class FastLag(Lag):
    """The stand-in lag with a scalar stepper."""

    @classmethod
    def load_block(cls):
        return dataclasses.replace(LAG, stepper=_lag_stepper)


def test_stepper_is_made_once_per_parameter_record_and_step_size():
    calls.clear()
    fast, array = start(FastLag, u=1.0), start(Lag, u=1.0)
    outputs = [vr(fast, "x"), vr(fast, "y")]
    for k in range(5):
        assert fast.do_step(k * 1e-3, 1e-3) and array.do_step(k * 1e-3, 1e-3)
    assert len(calls) == 1
    fast.set_real([vr(fast, "feedthrough")], [3.0])  # a new record: a new stepper
    array.set_real([vr(array, "feedthrough")], [3.0])
    for k in range(5, 8):
        assert fast.do_step(k * 1e-3, 1e-3) and array.do_step(k * 1e-3, 1e-3)
    assert fast.do_step(8e-3, 2e-3) and array.do_step(8e-3, 2e-3)  # a new step size too
    assert [h for _, h in calls] == [1e-3, 1e-3, 2e-3]
    assert calls[1][0] is calls[2][0]
    assert fast.get_real(outputs) == array.get_real(outputs)  # the same arithmetic, same bits
    saved = fast._get_fmu_state()  # the state is the block's list of floats
    assert type(saved.values["_state"]) is list and saved.values["_state"] is not fast._state


@pytest.mark.parametrize("model", [m for m in CONTRACT if m != "Wave"])
def test_real_slaves_fast_path_equals_array_path_bit_for_bit(model):
    # the block's stepper / sampler against the array API through the same adapter: the same
    # outputs and states at every step, across a state round trip, with random inputs of
    # about twice a coupled run's range (the motor's rate command 10 rad/s: saturating).
    # (The wave's grid synthesis equals its sum of cosines to 1e-12, not bit for bit:
    # tests/unit/test_wave.py.)
    import importlib

    cls = getattr(importlib.import_module(model), model)
    fast = start(cls)
    slow = start(cls)
    fast_path = "stepper" if slow._continuous else "sampler"
    slow.use_block(dataclasses.replace(slow.block, **{fast_path: None}))
    rng = np.random.default_rng(11)
    in_vrs = [vr(fast, n) for n in fast.input_names]
    out_vrs = [v.value_reference for v in fast.variable_info
               if v.causality in ("output", "local")]
    # (the added roll inertia within +-0.5 kg.m2: the ship's 1.82 kg.m2 stays positive)
    scale = np.array([10.0 if n == "rate_cmd" else 0.1 if n == "added_inertia" else 2.0
                      for n in fast.input_names])
    for k in range(400):
        u = (rng.normal(size=len(in_vrs)) * scale).tolist()
        for slave in (fast, slow):
            slave.set_real(in_vrs, u)
            assert slave.do_step(k * 1e-3, 1e-3), errors(slave)
        assert fast.get_real(out_vrs) == slow.get_real(out_vrs)
        if k == 200:
            for slave in (fast, slow):
                slave._set_fmu_state(
                    slave._fmu_state_from_bytes(slave._fmu_state_to_bytes(
                        slave._get_fmu_state())))
    made = {s: s._stepper if s._continuous else s._sampler for s in (fast, slow)}
    assert made[slow].__qualname__.startswith(("stepper_for.", "sampler_for."))  # array API
    assert made[fast].__module__.startswith("gyrostab.")  # the block's own fast path


def test_requests_in_any_order_and_subsets_give_the_same_values():
    # a master repeats its own request every step (libcosim: the connected outputs only, in
    # its own order); the adapter serves each request like the block-ordered one
    import importlib

    cls = importlib.import_module("Gyro").Gyro
    ordered, shuffled = start(cls), start(cls)
    ins = [vr(ordered, n) for n in ordered.input_names]
    outs = [vr(ordered, n) for n in ordered.output_names]
    rng = np.random.default_rng(5)
    for k in range(6):
        u = rng.normal(size=len(ins)).tolist()
        ordered.set_real(ins, u)
        if k == 3:  # one input alone, then all in the other order again
            shuffled.set_real(ins[1:2], u[1:2])
        shuffled.set_real(ins[::-1], u[::-1])
        assert ordered.do_step(k * 1e-3, 1e-3) and shuffled.do_step(k * 1e-3, 1e-3)
        full = ordered.get_real(outs)
        assert shuffled.get_real(outs[2:0:-1]) == full[2:0:-1]
        assert shuffled.get_real(outs[3:]) == full[3:]
        assert shuffled.get_real(outs + [vr(shuffled, "state.spin_speed")]) == [
            *full, ordered.get_real([vr(ordered, "state.spin_speed")])[0]]
        assert shuffled.get_real(outs) == full
    with pytest.raises(ValueError):
        shuffled.set_real(ins, [0.0])


@pytest.mark.parametrize("block", ["Ship", "Gyro", "Motor", "Sensor", "Controller"])
def test_a_second_request_of_outputs_inputs_and_states_alternating_with_the_first(block):
    # a master reading its connected outputs every step and, every k steps, every signal (a
    # recorder): both requests served from their pickers give each variable's own getter
    import importlib

    cls = importlib.import_module(block).__dict__[block]
    slave = start(cls)
    ins = [vr(slave, n) for n in slave.input_names]
    outs = [vr(slave, n) for n in slave.output_names]
    states = [vr(slave, f"state.{n}") for n in slave.state_names]
    every = [*outs[:1], *states[::-1], *ins, *outs[1:]]  # any order
    rng = np.random.default_rng(11)
    for k in range(40):
        if ins:
            slave.set_real(ins, rng.normal(size=len(ins)).tolist())
        assert slave.do_step(k * 1e-3, 1e-3)
        assert slave.get_real(outs) == [slave._real_get[v]() for v in outs]
        if k % 3 == 0:
            assert slave.get_real(every) == [slave._real_get[v]() for v in every]
    assert slave._signals_vrs == every and slave._get_vrs == outs  # both kept


def test_step_sizes_from_float_time_points_late_in_a_run_are_the_step_meant():
    # differences of float time points near t = 1000 s (libcosim's ns -> s) are off by up to
    # ~1e-13 s, 1e-10 of a 1 ms step: all are the 1 ms step, the stepper is made once
    calls.clear()
    exact, noisy = start(FastLag, u=2.0), start(FastLag, u=2.0)
    points = [(1_000_000_000_000 + k * 1_000_000) / 1e9 for k in range(200)]
    steps = {b - a for a, b in zip(points, points[1:], strict=False)}
    assert len(steps) > 1 and max(abs(h / 1e-3 - 1.0) for h in steps) > 5e-13
    for a, b in zip(points, points[1:], strict=False):
        assert exact.do_step(a, 1e-3) and noisy.do_step(a, b - a)
    assert noisy.get_real([vr(noisy, "x")]) == exact.get_real([vr(exact, "x")])
    assert [h for _, h in calls] == [1e-3, 1e-3]
