"""Unit tests of the sensor block: complementary filter, frame, encoder, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import sensor
from gyrostab.errors import InputError, ParameterError
from gyrostab.sensor import SensorParams
from gyrostab.units import G


def thesis_sensor() -> SensorParams:
    """MPU-6050 / HEDL 5540 values (fallback if the data files are missing)."""
    return SensorParams(
        sample_period=1e-3, noise=True, seed=7, comp_gain=0.98,
        gyro_noise_density=math.radians(0.005), gyro_bandwidth=44.0, gyro_bias=0.0,
        gyro_quantization=math.radians(1.0 / 131.0), accel_noise_density=400e-6 * G,
        accel_bandwidth=44.0, accel_bias=0.0, accel_quantization=G / 16384.0, lever_arm=0.0,
        encoder_counts=2000, gear_ratio=159.0,
    )


@pytest.fixture
def params() -> SensorParams:
    try:
        from gyrostab import parameters

        return parameters.load("sensor")
    except (ImportError, ParameterError):
        return thesis_sensor()


@pytest.fixture
def exact(params) -> SensorParams:
    """Noise-free, no quantisation, exact encoder."""
    return params.replace(noise=False, gyro_quantization=0.0, accel_quantization=0.0,
                          encoder_counts=0, lever_arm=0.0)


def run(p, inputs, rng=None, x=None):
    x = sensor.initial_state(p) if x is None else x
    out = []
    for n, u in enumerate(inputs):
        x = sensor.update(n * p.sample_period, x, np.asarray(u, dtype=float), p, rng)
        out.append(sensor.outputs(n * p.sample_period, x, p))
    return np.array(out), x


def test_noise_free_steady_state_equals_true_roll(exact):
    roll = 0.1
    y, _ = run(exact, [[roll, 0.0, 0.0, 0.3]] * 500)
    # first sample: initialised from the accelerometer, atan2(g sin, g cos) = roll to 1 ulp
    assert y[0, 0] == pytest.approx(roll, abs=1e-15)
    # fixed point of eq 4.2 with zero rate is the accelerometer angle: rounding only
    np.testing.assert_allclose(y[:, 0], roll, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(y[:, 2], 0.3, rtol=0.0, atol=0.0)  # exact encoder


def test_complementary_filter_time_constant(exact):
    p = exact
    k = p.comp_gain
    dt = p.sample_period
    step = 0.05
    # start level, then the accelerometer sees a step while the gyro reads 0
    _, x = run(p, [[0.0, 0.0, 0.0, 0.0]])
    y, _ = run(p, [[step, 0.0, 0.0, 0.0]] * 300, x=x)
    n = np.arange(1, 301)
    # eq 4.2 with omega = 0 is theta_n = K theta_{n-1} + (1-K) step: error K^n exactly
    np.testing.assert_allclose(step - y[:, 0], step * k**n, rtol=1e-9, atol=1e-16)
    tau_exact = -dt / math.log(k)  # K^n = exp(-n dt / tau)
    t63 = np.interp(1 - math.exp(-1), y[:, 0] / step, n * dt)
    assert t63 == pytest.approx(tau_exact, rel=0.02)  # 1 ms sampling of a 49.5 ms decay
    # tau = K dt / (1 - K) = 49 ms is the first-order estimate of 49.5 ms: 1.1 % apart
    assert sensor.filter_time_constant(p) == pytest.approx(0.049, rel=1e-12)
    assert sensor.filter_time_constant(p) == pytest.approx(tau_exact, rel=0.011)


def test_consistent_gyro_and_accelerometer_track_a_sine(exact):
    p = exact
    amp, omega = 0.2, 2 * math.pi * 0.8
    t = np.arange(2000) * p.sample_period
    u = np.column_stack([amp * np.sin(omega * t), amp * omega * np.cos(omega * t),
                         -amp * omega**2 * np.sin(omega * t), np.zeros_like(t)])
    y, _ = run(p, u)
    # eq 4.2 integrates the rate sampled at the end of each interval: a phase lead of
    # omega dt / 2 on the gyro branch, which passes the filter's high pass (omega tau = 0.25):
    # error ~ amp (omega dt / 2) omega tau / sqrt(1 + (omega tau)^2) = 1.2e-4 rad; bound 2e-4
    assert np.max(np.abs(y[:, 0] - u[:, 0])) < 2e-4
    np.testing.assert_array_equal(y[:, 1], u[:, 1])  # exact gyro


def test_frame_and_lever_arm_signs(exact):
    # y to port, z up: at rest atan2(f_y, f_z) = roll
    f_y, f_z = sensor.specific_force(0.3, 0.0, 0.0, 0.0)
    assert math.atan2(f_y, f_z) == pytest.approx(0.3, abs=1e-15)
    # IMU 0.2 m above the roll axis, rolling starboard down with positive acceleration:
    # the sensor moves to starboard (-y), so f_y drops by r phi''
    f_y2, f_z2 = sensor.specific_force(0.0, 2.0, 5.0, 0.2)
    assert f_y2 == pytest.approx(-0.2 * 5.0, abs=1e-15)
    assert f_z2 == pytest.approx(G - 0.2 * 4.0, abs=1e-12)


def test_encoder_quantisation_step(params):
    p = params.replace(noise=False, encoder_counts=2000, gear_ratio=159.0)
    step = sensor.encoder_step(p)
    assert step == pytest.approx(2 * math.pi / (2000 * 159), rel=1e-15)  # 1.976e-5 rad
    rng = np.random.default_rng(3)
    alphas = rng.uniform(-1.2, 1.2, 200)
    y, _ = run(p, [[0.0, 0.0, 0.0, a] for a in alphas])
    counts = y[:, 2] / step
    np.testing.assert_allclose(counts, np.round(counts), rtol=0.0, atol=1e-6)  # on the grid
    assert np.max(np.abs(y[:, 2] - alphas)) <= 0.5 * step * (1 + 1e-9)  # mid-tread rounding


def test_noise_is_seeded_with_three_draws_per_update_and_right_level(params):
    p = params.replace(noise=True, gyro_quantization=0.0, accel_quantization=0.0,
                       gyro_bias=0.0, accel_bias=0.0)
    n = 20_000
    u = [[0.0, 0.0, 0.0, 0.0]] * n
    y1, _ = run(p, u, np.random.default_rng(11))
    y2, _ = run(p, u, np.random.default_rng(11))
    np.testing.assert_array_equal(y1, y2)  # same seed -> identical noise
    # exactly 3 normals per update: the generator is where a fresh one is after 3 n draws
    rng = np.random.default_rng(11)
    run(p, u[:10], rng)
    ref = np.random.default_rng(11)
    ref.standard_normal(30)
    assert rng.standard_normal() == ref.standard_normal()
    sigma = p.gyro_noise_density * math.sqrt(p.gyro_bandwidth)
    # sample std of 20 000 normals: standard error 0.5 %; 3 % tolerance
    assert np.std(y1[:, 1]) == pytest.approx(sigma, rel=0.03)


def test_noise_free_mode_draws_nothing(params):
    p = params.replace(noise=False)
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    run(p, [[0.1, 0.2, 0.0, 0.0]] * 5, rng)
    assert rng.bit_generator.state == state


def test_nan_input_raises_input_error(params):
    with pytest.raises(InputError, match=r"sensor\.roll_acc"):
        sensor.update(0.5, sensor.initial_state(params), np.array([0, 0, math.nan, 0]),
                      params, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("field", "value"),
    [("comp_gain", 1.5), ("sample_period", 0.0), ("encoder_counts", -1),
     ("gyro_noise_density", -1.0), ("noise", "yes")],
)
def test_bad_parameters_raise_parameter_error_naming_the_field(params, field, value):
    with pytest.raises(ParameterError, match=rf"sensor\.{field}"):
        params.replace(**{field: value})


# ---------------------------------------------------------------------------- noise in blocks
@pytest.mark.parametrize("block", [1, 7, 3072])
def test_block_drawn_noise_is_the_sample_by_sample_sequence(params, block):
    """A NormalStream gives every sensor sample the draws a bare Generator gives it.

    Block sizes 1 and 7 (not a multiple of 3) put refills inside a sample's three draws.
    """
    from gyrostab.block import NormalStream

    p = params.replace(noise=True)
    u = [[0.01 * math.sin(0.01 * n), 0.02, 0.0, 0.001 * n] for n in range(4000)]
    y_generator, _ = run(p, u, np.random.default_rng(p.seed))
    y_stream, _ = run(p, u, NormalStream(np.random.default_rng(p.seed), block))
    np.testing.assert_array_equal(y_stream, y_generator)  # bit-identical


def test_block_drawn_noise_state_restores_exactly(params):
    """get_state/set_state mid-block and across refills reproduce the sequence exactly."""
    import pickle

    from gyrostab.block import NormalStream

    stream = NormalStream(np.random.default_rng(3), block=10)
    stream.standard_normal(4)
    saved = pickle.loads(pickle.dumps(stream.get_state()))  # as FMU state serialisation does
    first = [stream.standard_normal(3) for _ in range(20)]  # crosses six refills
    stream.set_state(saved)
    assert [stream.standard_normal(3) for _ in range(20)] == first
    other = NormalStream(np.random.default_rng(99), block=10)  # restore into another stream
    other.set_state(saved)
    assert [other.standard_normal(3) for _ in range(20)] == first
    reference = np.random.default_rng(3)
    reference.standard_normal(4)
    assert list(reference.standard_normal(60)) == [v for draws in first for v in draws]


# ----------------------------------------------------------------------- scalar fast path
def _bits(values):
    return np.asarray(values, dtype=float).view(np.int64).tolist()


@pytest.mark.parametrize("options", [{}, {"noise": False},
                                     {"gyro_quantization": 0.0, "accel_quantization": 0.0,
                                      "encoder_counts": 0},
                                     {"lever_arm": 0.3, "gyro_bias": 0.01, "accel_bias": 0.05}])
def test_sampler_equals_update_and_the_measurement_with_generator_draws(params, options):
    """The sampler on a NormalStream, update on a bare Generator and eq 4.2's measurement
    with three draws per sample give the same bits (noise on/off, quantisation on/off)."""
    from gyrostab.block import NormalStream

    p = params.replace(**options)
    sample = sensor.BLOCK.sampler(p)
    measure = sensor.measurement(p)
    stream = NormalStream(np.random.default_rng(p.seed), block=7)
    generator, draws = np.random.default_rng(p.seed), np.random.default_rng(p.seed)
    rng = np.random.default_rng(8)
    x, x_array, roll_meas = [0.0, 0.0, 0.0, 0.0], sensor.initial_state(p), 0.0
    for n in range(2000):
        u = [float(v) for v in rng.normal(0.0, 1.0, 4) * [0.3, 0.5, 2.0, 0.4]]
        t = n * p.sample_period
        x, y = sample(t, x, u, stream)
        x_array = sensor.update(t, x_array, np.array(u), p, generator)
        expected = measure(roll_meas, n > 0, *u,
                           draws.standard_normal(3).tolist() if p.noise else None)
        roll_meas = expected[0]
        assert _bits(x) == _bits(x_array) == _bits([*expected, 1.0]), n
        assert _bits(y) == _bits(sensor.outputs(t, x_array, p)), n
    assert generator.standard_normal() == draws.standard_normal()  # same number of draws


@pytest.mark.parametrize("index", range(4))
def test_sampler_bad_input_raises_input_error_naming_block_variable_and_time(params, index):
    u = [0.1, 0.2, 0.3, 0.4]
    u[index] = math.nan if index % 2 else -math.inf
    with pytest.raises(InputError,
                       match=rf"sensor\.{sensor.INPUT_NAMES[index]} = .* at t = 0\.25 s"):
        sensor.BLOCK.sampler(params)(0.25, [0.0] * 4, u, np.random.default_rng(0))


def test_measurement_over_runs_equals_each_runs_measurement(params, libm_numpy):
    """The vectorised law (the batch reference's) against the float law of each run, with
    noise on and off and quantisation on, off and mixed across the runs."""
    runs = [params, params.replace(noise=False), params.replace(gyro_quantization=0.0),
            params.replace(accel_quantization=0.0, encoder_counts=0, lever_arm=0.2)]
    measure = sensor.measurement_over_runs(runs)
    singles = [sensor.measurement(p) for p in runs]  # the cache holds one p: call each below
    rng = np.random.default_rng(6)
    roll_meas = np.zeros(len(runs))
    for n in range(500):
        u = rng.normal(0.0, 1.0, (4, len(runs))) * [[0.3], [0.5], [2.0], [0.4]]
        draws = rng.standard_normal((len(runs), 3))
        got = measure(roll_meas, n > 0, *u, measure.noise(draws.copy()))
        for r, p in enumerate(runs):
            want = singles[r](float(roll_meas[r]), n > 0, *(float(v) for v in u[:, r]),
                              draws[r].tolist() if p.noise else None)
            # same operations in the same order; numpy's sin/cos/arctan2 may differ from the
            # C library's by an ulp (~1e-16 here), which the contracting filter keeps at that
            # size: 1e-14 is far below any real difference (one gyro LSB is 1.3e-4); equal
            # bit for bit where they are the C library's
            if libm_numpy:
                assert [float(g[r]) for g in got] == list(want)
            np.testing.assert_allclose([float(g[r]) for g in got], want, rtol=0.0, atol=1e-14)
        roll_meas = got[0]
