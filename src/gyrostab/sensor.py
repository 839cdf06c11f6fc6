"""Sensor block: MPU-6050 IMU with a complementary filter, and the precession encoder.

A sampled block (period ``sample_period``, 1 ms on the rig's STM32). At each sample it

1. forms the gyro reading ``omega_m = phi' (+ bias + noise)`` (quantised to the gyro LSB),
2. forms the accelerometer's specific force at height ``r = lever_arm`` above the roll axis
   (plus bias and noise on y, noise on z; each axis quantised to the accelerometer LSB)::

       f_y = g sin(phi) - r phi''        f_z = g cos(phi) - r phi'^2

3. fuses them with the complementary filter of eq 4.2::

       theta_i = K (theta_{i-1} + omega_m,i dt) + (1 - K) atan2(f_y, f_z)

   initialised from the accelerometer alone (``theta_0 = atan2(f_y, f_z)``) at the first
   sample,
4. quantises the precession with the incremental encoder on the motor shaft
   (``encoder_counts`` counts per motor revolution, 500 lines x 4 = 2000 on the HEDL 5540,
   through the gear ratio N: one count is ``2 pi / (counts N)`` of precession, 1.98e-5 rad).

Frame of the IMU (body axes): x forward, y athwartships to **port**, z up (right-handed), so a
roll phi (starboard down = positive rotation about x) gives ``f_y = +g sin(phi)`` and
``atan2(f_y, f_z) = phi`` at rest. A point above the roll axis moves to starboard (-y) when
phi increases, hence the ``-r phi''`` tangential term; the centripetal term ``-r phi'^2`` acts
along z. (The brief's ``f_y = g sin(phi) + r phi''`` has the tangential sign of a y axis to
starboard, which would flip the gravity term as well; the formula above is the consistent
one.) The thesis writes eq 4.1/4.2 as ``atan2(a_y, a_x)``: that is right only if its sensor x
axis is vertical (Fig 4.1 shows a two-axis sensor with x and y in the tilt plane), so its
``a_x`` is our ``f_z``.

Noise: white, band-limited to ``*_bandwidth``; per-sample standard deviation
``density * sqrt(bandwidth)`` (physics.md section 6: 0.005 deg/s/sqrt(Hz) and
400 ug/sqrt(Hz) for the MPU-6050). Each update draws exactly three standard normals from the
caller's ``rng`` (gyro, f_y, f_z) when ``noise`` is true and none when it is false, so
identical seeds give identical noise. With ``noise = False`` there is no noise and no bias: the
outputs are exact apart from the quantisation that is enabled (a step of 0 disables it).

Not modelled: the MPU-6050's DLPF lag (the bandwidths only set the noise level) and sensor
dynamics in general; the thesis identifies the whole feedback path as ``1/(0.0001 s + 0.91)``
(Table 5.3), a 0.1 ms lag, below the 1 ms sample period.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .block import DiscreteBlock, Sample, column, last_made
from .errors import InputError
from .schema import BlockParams, param
from .units import G

__all__ = [
    "SensorParams",
    "BLOCK",
    "initial_state",
    "update",
    "sampler",
    "measurement",
    "measurement_over_runs",
    "MeasurementOverRuns",
    "uses_roll_acc",
    "outputs",
    "sample_period",
    "quantize",
    "specific_force",
    "filter_time_constant",
    "encoder_step",
    "noise_sigmas",
]

_NAME = "sensor"


@dataclasses.dataclass(frozen=True)
class SensorParams(BlockParams):
    """Parameters of the ``sensor`` block (SI units).

    Attributes
    ----------
    sample_period : float
        Sampling period dt [s] (1e-3 on the rig).
    noise : bool
        Add random noise and biases (True) or produce exact values (False).
    seed : int
        Seed of the noise generator (used by the caller that owns the ``rng``).
    comp_gain : float
        Complementary-filter gain K_comp in [0, 1) (eq 4.2; the thesis uses 0.98).
    gyro_noise_density : float
        Gyro rate-noise density [rad/s/sqrt(Hz)] (MPU-6050: 0.005 deg/s/sqrt(Hz) = 8.727e-5).
    gyro_bandwidth : float
        Gyro noise bandwidth [Hz] (the DLPF setting, e.g. 44).
    gyro_bias : float
        Gyro zero-rate offset [rad/s] (uncalibrated MPU-6050: up to 20 deg/s; a calibrated
        residual is ~0).
    gyro_quantization : float
        Gyro LSB [rad/s]; 0 = none (+-250 deg/s range: 1/131 deg/s = 1.3323e-4).
    accel_noise_density : float
        Accelerometer noise density [m/s2/sqrt(Hz)] (MPU-6050: 400 ug/sqrt(Hz) = 3.9227e-3).
    accel_bandwidth : float
        Accelerometer noise bandwidth [Hz].
    accel_bias : float
        Zero-g offset of the athwartships (y) axis [m/s2] (MPU-6050: up to 50 mg).
    accel_quantization : float
        Accelerometer LSB [m/s2]; 0 = none (+-2 g range: 1/16384 g = 5.9855e-4).
    lever_arm : float
        Height r of the IMU above the roll axis [m] (near 0 on the rig).
    encoder_counts : int
        Encoder counts per motor revolution (HEDL 5540: 500 lines x 4 = 2000); 0 = exact.
    gear_ratio : float
        Gear ratio N between the encoder (motor shaft) and the gimbal (159).
    """

    block = _NAME

    sample_period: float = param("s", "sampling period dt (eq 4.2)", minimum=0.0,
                                 exclusive_minimum=True)
    noise: bool = param("", "add random noise and biases (false = exact values)",
                        kind="boolean")
    seed: int = param("", "seed of the noise generator", kind="integer", minimum=0)
    comp_gain: float = param("", "complementary filter gain K_comp (eq 4.2)", minimum=0.0,
                             maximum=0.999999)
    gyro_noise_density: float = param("rad/s/Hz0.5", "gyro rate noise density", minimum=0.0)
    gyro_bandwidth: float = param("Hz", "gyro noise bandwidth (DLPF)", minimum=0.0,
                                  exclusive_minimum=True)
    gyro_bias: float = param("rad/s", "gyro zero-rate offset")
    gyro_quantization: float = param("rad/s", "gyro LSB (0 = none)", minimum=0.0)
    accel_noise_density: float = param("m/s2/Hz0.5", "accelerometer noise density",
                                       minimum=0.0)
    accel_bandwidth: float = param("Hz", "accelerometer noise bandwidth (DLPF)", minimum=0.0,
                                   exclusive_minimum=True)
    accel_bias: float = param("m/s2", "accelerometer zero-g offset, y axis")
    accel_quantization: float = param("m/s2", "accelerometer LSB (0 = none)", minimum=0.0)
    lever_arm: float = param("m", "IMU height above the roll axis")
    encoder_counts: int = param("", "encoder counts per motor revolution (0 = exact)",
                                kind="integer", minimum=0)
    gear_ratio: float = param("", "gear ratio between encoder and gimbal", minimum=0.0,
                              exclusive_minimum=True)


STATE_NAMES = ("roll_meas", "roll_rate_meas", "precession_meas", "initialised")
INPUT_NAMES = ("roll", "roll_rate", "roll_acc", "precession")
OUTPUT_NAMES = ("roll_meas", "roll_rate_meas", "precession_meas")


def quantize(value: float, step: float) -> float:
    """Round ``value`` to the nearest multiple of ``step`` (mid-tread); ``step = 0``: exact."""
    if step <= 0.0:
        return value
    return step * math.floor(value / step + 0.5)


def encoder_step(p: SensorParams) -> float:
    """Precession resolution of the encoder ``2 pi / (counts N)`` [rad] (0 if exact)."""
    if p.encoder_counts == 0:
        return 0.0
    return 2.0 * math.pi / (p.encoder_counts * p.gear_ratio)


def filter_time_constant(p: SensorParams) -> float:
    """Complementary-filter time constant ``tau = K dt / (1 - K)`` [s] (physics.md s6).

    The accelerometer branch is a first-order low pass with pole ``K`` per sample, i.e.
    ``exp(-dt / tau_exact) = K``; ``K dt / (1 - K)`` is its first-order expansion (0.049 s
    for K = 0.98 at 1 kHz, exact 0.0495 s).
    """
    return p.comp_gain * p.sample_period / (1.0 - p.comp_gain)


def specific_force(roll: float, roll_rate: float, roll_acc: float,
                   lever_arm: float) -> tuple[float, float]:
    """Specific force ``(f_y, f_z)`` [m/s2] at height ``lever_arm`` above the roll axis.

    ``f_y = g sin(phi) - r phi''``, ``f_z = g cos(phi) - r phi'^2`` (y to port, z up; see the
    module docstring).
    """
    return (
        G * math.sin(roll) - lever_arm * roll_acc,
        G * math.cos(roll) - lever_arm * roll_rate * roll_rate,
    )


def sample_period(p: SensorParams) -> float:
    """Sampling period [s]."""
    return p.sample_period


def initial_state(p: SensorParams) -> np.ndarray:
    """``[roll_meas, roll_rate_meas, precession_meas, initialised]``, all 0 before sample 1."""
    return np.zeros(4)


def update(t: float, x: np.ndarray, u: np.ndarray, p: SensorParams,
           rng: np.random.Generator | None) -> np.ndarray:
    """One sample of the sensor chain (eq 4.2 and the encoder); the array form of :func:`sampler`.

    Parameters
    ----------
    t : float
        Sample time [s].
    x : ndarray, shape (4,)
        ``[roll_meas [rad], roll_rate_meas [rad/s], precession_meas [rad], initialised]``.
    u : ndarray, shape (4,)
        ``[roll phi [rad], roll_rate phi' [rad/s], roll_acc phi'' [rad/s2],
        precession alpha [rad]]`` at ``t``.
    p : SensorParams
    rng : numpy.random.Generator or None
        Noise source; three standard normals are drawn per call when ``p.noise``; may be
        None when ``p.noise`` is False.

    Returns
    -------
    ndarray, shape (4,)
        The new state; its first three entries are the outputs.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    """
    new, _ = _sampler(p)(t, (float(x[0]), float(x[1]), float(x[2]), float(x[3])),
                    (float(u[0]), float(u[1]), float(u[2]), float(u[3])), rng)
    return np.array(new)


def sampler(p: SensorParams) -> Sample:
    """The scalar sample of ``p``: ``sample(t, x, u, rng) -> (x_next, y)``, lists of floats.

    ``x``, ``u`` and ``rng`` as for :func:`update`; ``x_next`` is the new state and ``y`` the
    outputs of :func:`outputs` from it. :func:`update` is a wrapper of it and both call
    :func:`measurement`'s function, so the results and the variates drawn are the same.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    """
    measure = measurement(p)
    noise = bool(p.noise)
    isfinite = math.isfinite

    def sample(t: float, x: Sequence[float], u: Sequence[float], rng: Any
               ) -> tuple[list[float], list[float]]:
        roll, roll_rate, roll_acc, precession = u
        total = roll + roll_rate + roll_acc + precession
        if total - total != 0.0:  # NaN or inf: one test per sample
            for name, value in zip(INPUT_NAMES, u, strict=True):
                if not isfinite(value):
                    raise InputError(_NAME, name, value, t)
        roll_meas, gyro, precession_meas = measure(
            x[0], x[3] > 0.5, roll, roll_rate, roll_acc, precession,
            rng.standard_normal(3) if noise else None)
        return ([roll_meas, gyro, precession_meas, 1.0],
                [roll_meas, gyro, precession_meas])

    return sample


#: ``sampler(p)`` of the last :func:`update` (the record by identity).
_sampler = last_made(sampler)


#: Signature of the function :func:`measurement` returns.
Measurement = Callable[
    [float, bool, float, float, float, float, "Sequence[float] | np.ndarray | None"],
    tuple[float, float, float],
]

@last_made  # the function of the last record (by identity: hashing it costs more)
def measurement(p: SensorParams) -> Measurement:
    """The sample function of ``p``: eq 4.2 and the encoder on floats.

    ``measure(roll_meas, initialised, roll, roll_rate, roll_acc, precession, draws)`` takes
    the filter's previous output ``roll_meas`` [rad] (ignored unless ``initialised``), the
    inputs of :func:`update` and the sample's three standard normals ``draws`` (gyro,
    accelerometer y, z; None without noise), and returns ``(roll_meas [rad],
    roll_rate_meas [rad/s], precession_meas [rad])``. The one implementation, used by
    :func:`update` and the fast reference; inputs are not checked here.
    """
    gyro_sigma, accel_sigma, encoder = _constants(p)
    measure = _law(p.lever_arm, p.gyro_bias, p.accel_bias, gyro_sigma, accel_sigma,
                   p.gyro_quantization, p.accel_quantization, encoder, p.comp_gain,
                   p.sample_period)
    return measure


class MeasurementOverRuns:
    """:func:`measurement` over a batch of runs: arrays of shape (runs,), channels stacked.

    ``measure(roll_meas, initialised, roll, roll_rate, roll_acc, precession, noise)`` takes
    the arguments of :func:`measurement`'s function as arrays (runs,), ``initialised`` one bool
    for all runs and ``noise`` (runs, 3) the sample's noise terms made by :meth:`noise` from
    each run's three standard normals (None if no run has noise), and returns ``(roll_meas,
    roll_rate_meas, precession_meas)`` as new arrays. ``roll_acc`` may be None when no run has
    a lever arm (:attr:`uses_roll_acc`). The float law's operations in the same order, on the
    gyro, accelerometer and encoder channels stacked into one (4, runs) array (one numpy call
    quantises all four): equal to :func:`measurement` of each run up to the sign of a zero
    (a run without noise adds ``0.0``; tests/unit/test_sensor.py).

    Parameters
    ----------
    runs : sequence of SensorParams
    """

    def __init__(self, runs: Sequence[SensorParams]) -> None:
        count = len(runs)
        on = np.array([float(bool(p.noise)) for p in runs])
        constants = [_constants(p) for p in runs]
        self.has_noise = bool(on.any())
        self.lever = column([p.lever_arm for p in runs])
        self.uses_roll_acc = uses_roll_acc(runs)
        # noise terms (gyro, f_y, f_z) = bias + sigma * draw, per run (runs, 3); a run
        # without noise gets 0
        self._bias = np.array([[p.gyro_bias, p.accel_bias, 0.0] for p in runs]) * on[:, None]
        self._sigma = np.array([[c[0], c[1], c[1]] for c in constants]) * on[:, None]
        # quantisation steps of the stacked channels [gyro, f_y, f_z, precession]
        steps = np.array([[p.gyro_quantization for p in runs], [p.accel_quantization for p in runs],
                          [p.accel_quantization for p in runs], [c[2] for c in constants]])
        positive = steps > 0.0
        self._all_rows = bool(positive.all())
        self._steps = steps[:, :1] if self._all_rows and bool(
            (steps == steps[:, :1]).all()) else steps
        self._rows = [(i, bool(positive[i].all()), steps[i], np.where(positive[i], steps[i], 1.0))
                      for i in range(4) if positive[i].any()]
        self.k = column([p.comp_gain for p in runs])
        self.dt = column([p.sample_period for p in runs])
        self._stack = np.empty((4, count))
        self._work = np.empty((4, count))

    def noise(self, draws: np.ndarray) -> np.ndarray:
        """Noise terms ``[b_g + s_g d0, b_a + s_a d1, s_a d2]`` of each run's draws, in place.

        ``draws`` (..., runs, 3): each run's three standard normals per sample (gyro,
        accelerometer y, z), as the scalar law takes them; overwritten by the terms, which are
        returned.
        """
        draws *= self._sigma
        draws += self._bias
        return draws

    def __call__(self, roll_meas: np.ndarray, initialised: bool, roll: np.ndarray,
                 roll_rate: np.ndarray, roll_acc: np.ndarray | None, precession: np.ndarray,
                 noise: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = self._stack
        f[0] = roll_rate  # gyro
        np.sin(roll, out=f[1])
        np.multiply(f[1], G, out=f[1])  # f_y = g sin(phi) - r phi'' (specific_force)
        np.cos(roll, out=f[2])
        np.multiply(f[2], G, out=f[2])  # f_z = g cos(phi) - r phi'^2
        if self.uses_roll_acc:
            f[1] -= self.lever * roll_acc
            f[2] -= self.lever * roll_rate * roll_rate
        f[3] = precession  # encoder
        if noise is not None:
            f[:3] += noise.T
        if self._all_rows:  # quantize every channel: step * floor(value / step + 0.5)
            work = self._work
            np.divide(f, self._steps, out=work)
            work += 0.5
            np.floor(work, out=work)
            np.multiply(work, self._steps, out=f)
        else:
            for i, every, step, safe in self._rows:
                if every:
                    f[i] = step * np.floor(f[i] / step + 0.5)
                else:
                    f[i] = np.where(step > 0.0, step * np.floor(f[i] / safe + 0.5), f[i])
        accel_roll = np.arctan2(f[1], f[2])
        if initialised:
            k = self.k
            accel_roll = k * (roll_meas + f[0] * self.dt) + (1.0 - k) * accel_roll
        return accel_roll, f[0].copy(), f[3].copy()


def measurement_over_runs(runs: Sequence[SensorParams]) -> MeasurementOverRuns:
    """:func:`measurement` vectorised over parameter sets (:class:`MeasurementOverRuns`)."""
    return MeasurementOverRuns(runs)


def uses_roll_acc(runs: Sequence[SensorParams]) -> bool:
    """Whether the measurement of these runs depends on ``roll_acc`` (a lever arm r != 0)."""
    return any(p.lever_arm != 0.0 for p in runs)


def _law(lever: float, gyro_bias: float, accel_bias: float, gyro_sigma: float,
         accel_sigma: float, q_gyro: float, q_accel: float, encoder: float, k: float,
         dt: float) -> Measurement:
    """Eq 4.2 and the encoder on floats (a quantisation step of 0 means none).

    :class:`MeasurementOverRuns` is its form over runs: the same operations in the same
    order on stacked channels.
    """
    sin, cos, atan2, floor = math.sin, math.cos, math.atan2, math.floor

    def measure(roll_meas: Any, initialised: bool, roll: Any, roll_rate: Any, roll_acc: Any,
                precession: Any, draws: Any) -> tuple[Any, Any, Any]:
        f_y = G * sin(roll) - lever * roll_acc  # specific_force
        f_z = G * cos(roll) - lever * roll_rate * roll_rate
        gyro = roll_rate
        if draws is not None:
            gyro = gyro + (gyro_bias + gyro_sigma * draws[0])
            f_y = f_y + (accel_bias + accel_sigma * draws[1])
            f_z = f_z + accel_sigma * draws[2]
        if q_gyro > 0.0:  # quantize
            gyro = q_gyro * floor(gyro / q_gyro + 0.5)
        if q_accel > 0.0:
            f_y = q_accel * floor(f_y / q_accel + 0.5)
            f_z = q_accel * floor(f_z / q_accel + 0.5)
        accel_roll = atan2(f_y, f_z)
        if initialised:
            roll_meas = k * (roll_meas + gyro * dt) + (1.0 - k) * accel_roll
        else:
            roll_meas = accel_roll
        if encoder > 0.0:
            precession = encoder * floor(precession / encoder + 0.5)
        return roll_meas, gyro, precession

    return measure


@last_made  # the constants of the last record (by identity: hashing it costs more)
def _constants(p: SensorParams) -> tuple[float, float, float]:
    """``(gyro noise sigma [rad/s], accelerometer sigma [m/s2], encoder step [rad])`` of p."""
    constants = (p.gyro_noise_density * math.sqrt(p.gyro_bandwidth),
                 p.accel_noise_density * math.sqrt(p.accel_bandwidth), encoder_step(p))
    return constants


def noise_sigmas(p: SensorParams) -> tuple[float, float]:
    """Per-sample standard deviations ``(gyro [rad/s], accelerometer [m/s2])`` of the white
    noise drawn at every sample (``density * sqrt(bandwidth)``; 0, 0 without noise)."""
    if not p.noise:
        return 0.0, 0.0
    gyro_sigma, accel_sigma, _ = _constants(p)
    return gyro_sigma, accel_sigma


def outputs(t: float, x: np.ndarray, p: SensorParams) -> np.ndarray:
    """``[roll_meas [rad], roll_rate_meas [rad/s], precession_meas [rad]]`` (held state)."""
    return np.array([float(x[0]), float(x[1]), float(x[2])])


BLOCK = DiscreteBlock(
    name=_NAME,
    params=SensorParams,
    state_names=STATE_NAMES,
    input_names=INPUT_NAMES,
    output_names=OUTPUT_NAMES,
    initial_state=initial_state,
    update=update,
    outputs=outputs,
    sample_period=sample_period,
    sampler=sampler,
)
