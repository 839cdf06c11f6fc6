"""The rig as a multibody model in MuJoCo and as the library's block laws, run side by side.

Multibody model (MuJoCo, independent of our derivation): the ship on a hinge about x (roll φ,
with the hydrostatic spring C44 and damper B44 as joint stiffness and damping), the gimbal on
a hinge about the ship's y (precession α), the flywheel on a hinge about the gimbal's z; every
centre of mass on the axes, gravity off, so there are no pendulum terms. The ship body's own
roll inertia is I44 − G_x − A, so that the roll inertia of the whole at α = 0 is I44 (the
library's ``ship.inertia``). Integrated by MuJoCo's own RK4 (``mj_step``).

Constraints are realised with joint armature ``ARMATURE`` (an inertia on the joint's own
diagonal of the mass matrix only, without gyroscopic coupling): on the flywheel hinge it holds
the relative spin speed (the library's ideal speed loop; the spin-up acceleration is applied
as ``ARMATURE·Ω'``), on a prescribed hinge the applied force ``ARMATURE·(q''_d + 2ζω_c e' +
ω_c² e)`` makes it follow q_d(t), set at every RK4 stage by MuJoCo's control callback. The
relative error of these realisations is ~ (physical inertia / ARMATURE) ≈ 1e-9.

Library model: the block laws themselves, :func:`gyrostab.ship.acceleration_law` (with the
added roll inertia), :func:`gyrostab.gyro.output_law` (torques, added inertia, spin torque)
and :func:`gyrostab.gyro.derivatives` (the spin ramp), with the gimbal ``I_p α'' =
tau_precession`` (I_p = the motor's ``enclosure_inertia``, no motor: a free gimbal) or a
prescribed α or φ, integrated by ``solve_ivp`` (DOP853, rtol 1e-12).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.integrate

#: Armature [kg.m2] of a constrained hinge (see the module docstring).
ARMATURE = 1e8
#: Bandwidth [rad/s] and damping ratio of the drift correction of a prescribed hinge.
CORRECTION = (200.0, 1.0)
#: Sample interval [s] of the compared trajectories.
SAMPLE = 0.01


@dataclasses.dataclass(frozen=True)
class Rig:
    """Inertias and ship coefficients of one multibody model (SI units)."""

    roll_inertia: float          # I44 at alpha = 0 (ship.inertia)
    roll_damping: float          # B44
    roll_stiffness: float        # C44
    gimbal: tuple[float, float, float]   # G_x, G_y, G_z
    flywheel_transverse: float   # A
    spin_inertia: float          # C = J_spin

    @property
    def inertia_difference(self) -> float:
        """ΔI = G_z + C − G_x − A [kg.m2]."""
        return (self.gimbal[2] + self.spin_inertia - self.gimbal[0]
                - self.flywheel_transverse)

    @property
    def precession_inertia(self) -> float:
        """I_p = G_y + A [kg.m2] (the motor's ``enclosure_inertia``)."""
        return self.gimbal[1] + self.flywheel_transverse


@dataclasses.dataclass(frozen=True)
class Case:
    """One run: initial roll, spin profile and which coordinate (if any) is prescribed."""

    name: str
    stop_time: float
    initial_roll: float = 0.0                 # rad
    spin_speed: float = 104.71975511965977    # rad/s at t = 0
    spin_acceleration: float = 0.0            # rad/s2, constant over the run
    prescribed: str | None = None             # None (free gimbal), "precession" or "roll"
    amplitude: float = 0.0                    # rad, of the prescribed sine
    frequency: float = 0.0                    # rad/s, of the prescribed sine

    def motion(self, t: float) -> tuple[float, float, float]:
        """Prescribed ``(q, q', q'')`` at ``t``: ``amplitude sin(frequency t)``."""
        a, w = self.amplitude, self.frequency
        return a * math.sin(w * t), a * w * math.cos(w * t), -a * w * w * math.sin(w * t)


def mujoco_xml(rig: Rig) -> str:
    """MJCF of the rig (module docstring); the constrained hinges carry ``ARMATURE``."""
    gx, gy, gz = rig.gimbal
    a, c = rig.flywheel_transverse, rig.spin_inertia
    ship = rig.roll_inertia - gx - a
    if ship <= 0.0:
        raise ValueError("the ship's own roll inertia I44 - G_x - A must be > 0")
    return f"""
<mujoco model="gyrostab rig">
  <option gravity="0 0 0" integrator="RK4"/>
  <worldbody>
    <body name="ship">
      <joint name="roll" type="hinge" axis="1 0 0" stiffness="{rig.roll_stiffness!r}"
             damping="{rig.roll_damping!r}"/>
      <inertial pos="0 0 0" mass="1" diaginertia="{ship!r} {ship!r} {ship!r}"/>
      <body name="gimbal">
        <joint name="precession" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="1" diaginertia="{gx!r} {gy!r} {gz!r}"/>
        <body name="flywheel">
          <joint name="spin" type="hinge" axis="0 0 1" armature="{ARMATURE!r}"/>
          <inertial pos="0 0 0" mass="1" diaginertia="{a!r} {a!r} {c!r}"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def run_mujoco(rig: Rig, case: Case, step: float) -> dict[str, np.ndarray]:
    """MuJoCo's RK4 at ``step`` [s]: ``time``, ``roll``, ``precession``, ``spin_speed``,
    ``spin_torque`` every :data:`SAMPLE`."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(mujoco_xml(rig))
    model.opt.timestep = step
    dof = {"roll": 0, "precession": 1}
    if case.prescribed is not None:
        model.dof_armature[dof[case.prescribed]] = ARMATURE
    data = mujoco.MjData(model)
    q0, v0, _ = case.motion(0.0)
    data.qpos[0] = case.initial_roll
    data.qvel[2] = case.spin_speed
    if case.prescribed is not None:
        data.qpos[dof[case.prescribed]], data.qvel[dof[case.prescribed]] = q0, v0
    omega_c, zeta = CORRECTION

    def control(m, d) -> None:  # every RK4 stage, at the stage's time
        t = d.time
        d.qfrc_applied[2] = ARMATURE * case.spin_acceleration
        if case.prescribed is not None:
            i = dof[case.prescribed]
            q, v, a = case.motion(t)
            d.qfrc_applied[i] = ARMATURE * (a + 2.0 * zeta * omega_c * (v - d.qvel[i])
                                            + omega_c * omega_c * (q - d.qpos[i]))

    every = int(round(SAMPLE / step))
    n_samples = int(round(case.stop_time / SAMPLE)) + 1
    out = {k: np.empty(n_samples) for k in ("time", "roll", "precession", "spin_speed",
                                             "spin_torque")}
    mujoco.set_mjcb_control(control)
    try:
        for k in range(n_samples):
            if k:
                mujoco.mj_step(model, data, nstep=every)
            mujoco.mj_forward(model, data)  # qacc at the sample (for the spin torque)
            out["time"][k] = k * SAMPLE
            out["roll"][k] = data.qpos[0]
            out["precession"][k] = data.qpos[1]
            out["spin_speed"][k] = data.qvel[2]
            # the torque the ideal speed loop puts on the flywheel: what the armature absorbs
            out["spin_torque"][k] = data.qfrc_applied[2] - ARMATURE * data.qacc[2]
    finally:
        mujoco.set_mjcb_control(None)
    return out


def run_library(rig: Rig, case: Case, model: str) -> dict[str, np.ndarray]:
    """The block laws with ``gyro.model = model`` (module docstring), same samples as
    :func:`run_mujoco`."""
    from gyrostab import gyro, parameters, ship

    p_ship = parameters.load("ship").replace(
        model="linear", inertia=rig.roll_inertia, damping=rig.roll_damping,
        stiffness=rig.roll_stiffness)
    ramp = case.spin_acceleration != 0.0
    p_gyro = parameters.load("gyro").replace(
        model=model, n_gyros=1, spin_inertia=rig.spin_inertia, spin_direction=1,
        gimbal_inertia_x=rig.gimbal[0], gimbal_inertia_z=rig.gimbal[2],
        flywheel_transverse_inertia=rig.flywheel_transverse, pendulum_stiffness=0.0,
        precession_damping=0.0,
        # a spin ramp that does not reach its target within the run
        spin_acceleration=case.spin_acceleration,
        target_spin_speed=(case.spin_speed + 10.0 * case.spin_acceleration * case.stop_time
                           if ramp else case.spin_speed))  # the end stops are the motor's
    acceleration = ship.acceleration_law(p_ship)
    outputs = gyro.output_law(p_gyro)
    inertia_p = rig.precession_inertia

    def accelerations(t: float, phi: float, dphi: float, alpha: float, dalpha: float,
                      spin: float) -> tuple[float, float, list[float]]:
        y = outputs(spin, dphi, alpha, dalpha, 0.0)
        roll_acc = acceleration(phi, dphi, y[0], y[4])
        return roll_acc, y[1] / inertia_p, y

    def rhs(t: float, x: np.ndarray) -> list[float]:
        phi, dphi, alpha, dalpha, spin = x
        if case.prescribed == "precession":
            alpha, dalpha, _ = case.motion(t)
        elif case.prescribed == "roll":
            phi, dphi, _ = case.motion(t)
        roll_acc, prec_acc, _ = accelerations(t, phi, dphi, alpha, dalpha, spin)
        spin_rate = float(gyro.derivatives(t, np.array([spin]), np.zeros(4), p_gyro)[0])
        return [dphi, roll_acc, dalpha, prec_acc, spin_rate]

    q0, v0, _ = case.motion(0.0)
    x0 = [case.initial_roll, 0.0, 0.0, 0.0, case.spin_speed]
    if case.prescribed == "precession":
        x0[2], x0[3] = q0, v0
    elif case.prescribed == "roll":
        x0[0], x0[1] = q0, v0
    n_samples = int(round(case.stop_time / SAMPLE)) + 1
    times = np.arange(n_samples) * SAMPLE
    sol = scipy.integrate.solve_ivp(rhs, (0.0, times[-1]), x0, method="DOP853", t_eval=times,
                                    rtol=1e-12, atol=1e-14)
    assert sol.success, sol.message
    phi, dphi, alpha, dalpha, spin = sol.y
    if case.prescribed is not None:
        motion = np.array([case.motion(t) for t in times]).T
        if case.prescribed == "precession":
            alpha, dalpha = motion[0], motion[1]
        else:
            phi, dphi = motion[0], motion[1]
    torque = np.empty(n_samples)
    for k, t in enumerate(times):
        if case.prescribed == "roll":
            roll_acc = case.motion(t)[2]
        else:
            roll_acc, _, _ = accelerations(t, phi[k], dphi[k], alpha[k], dalpha[k], spin[k])
        torque[k] = outputs(spin[k], dphi[k], alpha[k], dalpha[k], roll_acc)[5]
    return {"time": times, "roll": phi, "precession": alpha, "spin_speed": spin,
            "spin_torque": torque}


def deviation(a: dict[str, np.ndarray], b: dict[str, np.ndarray],
              names: tuple[str, ...] = ("roll", "precession")) -> float:
    """Largest ``|a − b|`` [rad] over the angle signals."""
    return max(float(np.max(np.abs(a[n] - b[n]))) for n in names)


def amounts(model: dict[str, np.ndarray], reference: dict[str, np.ndarray]
            ) -> dict[str, float]:
    """How far ``model`` is from ``reference``: roll max [deg], roll RMS of the difference
    over the RMS of the reference roll [%], precession max [deg]."""
    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x * x)))

    d_roll = model["roll"] - reference["roll"]
    return {
        "roll_max_deg": math.degrees(float(np.max(np.abs(d_roll)))),
        "roll_rms_pct": 100.0 * rms(d_roll) / rms(reference["roll"]),
        "precession_max_deg": math.degrees(
            float(np.max(np.abs(model["precession"] - reference["precession"])))),
    }


def rig_from_parameters(reading: str = "thesis") -> Rig:
    """The rig of the data files: identified ship, Table 3.1 gimbal and flywheel.

    ``reading = "thesis"``: Table 3.1's axis 2 about the precession axis (the library's
    reading, docs/gyro-dynamics.md); ``"swapped"``: the enclosure's axis 3 about it.
    """
    from gyrostab import parameters

    s, g, m = (parameters.load(b) for b in ("ship", "gyro", "motor"))
    a = g.flywheel_transverse_inertia
    gimbal = (g.gimbal_inertia_x, m.enclosure_inertia - a, g.gimbal_inertia_z)
    if reading == "swapped":
        gimbal = (gimbal[0], gimbal[2], gimbal[1])
    return Rig(s.inertia, s.damping, s.stiffness, gimbal, a, g.spin_inertia)


def without_inertia_difference(rig: Rig) -> Rig:
    """The same rig with G_x = G_z + C − A, i.e. ΔI = 0 (the thesis's equations exact)."""
    gx = rig.gimbal[2] + rig.spin_inertia - rig.flywheel_transverse
    return dataclasses.replace(rig, gimbal=(gx, rig.gimbal[1], rig.gimbal[2]))


