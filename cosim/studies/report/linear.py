"""Report sections from the linear design model (:mod:`gyrostab.design`), no co-simulation.

1. ship parameters, theoretical vs identified (Tab 3.1/3.2, Tab 5.5); 2. the precession
motor's transfer function and Bode plot (Tab 4.1, eq 4.7/4.8, Fig 4.4); 3. controllability
and the LQR gains of Table 6.4; 5. root locus over the flywheel momentum and closed-loop Bode
(Figs 5.10, 5.11). Each adds its markdown, figures and summary rows to a :class:`Report`.
The identified ship and the flywheel are those of the co-simulations the report runs
(:attr:`Case.system_params` of the ``lqr_1000`` run); the theoretical ship (Tab 3.1/3.2 by
eqs 4.11/4.13) is the data set ``rig_theoretical``, which no run uses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .cases import PVPI_GAINS, TABLE_5_5, Run, build_cases
from .document import Report, cell, md_table, pyplot, rel_diff

__all__ = ["section_ship", "section_motor", "section_lqr", "section_root_locus", "RIG_RUN"]

#: The run whose ship and flywheel stand for the rig in the linear sections (1000 rpm LQR).
RIG_RUN = "lqr_1000"


def _rig(runs: Mapping[str, Run]) -> Any:
    """The parameters (SystemParams) of the run :data:`RIG_RUN` (failed or not: its case
    says what it ran; not run, in a report that was interrupted: its case's definition)."""
    if RIG_RUN in runs:
        return runs[RIG_RUN].case.system_params
    return next(c for c in build_cases(quick=True) if c.name == RIG_RUN).system_params


def section_ship(rep: Report, runs: Mapping[str, Run]) -> tuple[Any, Any]:
    from gyrostab import design, parameters

    theo = parameters.load("ship", "rig_theoretical")  # the eqs 4.11/4.13 row: no run uses it
    ident = _rig(runs).ship
    ships = {run.case.system_params.ship for run in runs.values()}
    rows = []
    for label, ours, ref in (("theoretical (eqs 4.11-4.13)", theo, TABLE_5_5["theoretical"]),
                             ("identified (Tab 5.5 exp.)", ident, TABLE_5_5["experimental"])):
        values = (ours.inertia, ours.damping, ours.stiffness)
        wn = math.sqrt(ours.stiffness / ours.inertia)
        cells = [f"{v:.4g} ({r:g}, {rel_diff(v, r)})" for v, r in zip(values, ref, strict=True)]
        rows.append([label, *cells]
                    + [f"{wn:.3f}"])
    rep.add("## 1. Ship parameters: theoretical vs identified (Tab 3.1/3.2, Tab 5.5)\n\n"
            + md_table(["plant", "I44 [kg m²] (thesis)", "B44 [N m s/rad] (thesis)",
                        "C44 [N m/rad] (thesis)", "ω44 [rad/s]"], rows)
            + "\n\nThe theoretical values are derived from the rig geometry of Tables 3.1/3.2 "
              "(`ship.rig_inertia`, `ship.rig_stiffness`, g = 9.80665 m/s²); small differences "
              "from 0.8615 / 30.94 come from rounding in the thesis. The identified set is "
              "the thesis's weighted average of Table 5.1 and the ship of "
              + ("every co-simulation of this report" if ships == {ident} else
                 f"the {RIG_RUN} run ({len(ships)} different ships among the runs)")
              + " (the thesis's Simulink model uses it too).")
    rep.row("I44 theoretical [kg m²]", f"{theo.inertia:.4g}", "0.8615",
            rel_diff(theo.inertia, 0.8615))
    rep.row("C44 theoretical [N m/rad]", f"{theo.stiffness:.4g}", "30.94",
            rel_diff(theo.stiffness, 30.94))
    theo_plant = design.ShipPlant(theo.inertia, theo.damping, theo.stiffness, 0.0)
    ident_plant = design.ShipPlant(ident.inertia, ident.damping, ident.stiffness, 0.0)
    return theo_plant, ident_plant


def section_motor(rep: Report, runs: Mapping[str, Run]) -> None:
    import control

    from gyrostab import motor

    p = _rig(runs).motor
    tf = motor.transfer_function(p)
    num = np.ravel(tf.num[0][0])
    den = np.ravel(tf.den[0][0])
    poles = np.sort(np.real(control.poles(tf)))
    printed = control.tf([0.0103], [1.19e-9, 6.782e-7, 0.000139])
    printed_poles = control.poles(printed)
    omega = np.logspace(0, 5, 400)
    mag, _phase = (np.squeeze(a) for a in control.frequency_response(tf, omega)[:2])
    mag_p = np.squeeze(control.frequency_response(printed, omega)[0])
    dc = float(mag[0])
    corner = float(omega[np.argmax(mag < dc / math.sqrt(2.0))])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    ax.loglog(omega, mag, label="eq 4.7 with Tab 4.1 (J L = 1.19e-10)")
    ax.loglog(omega, mag_p, "--", label="eq 4.8 as printed (1.19e-9)")
    ax.axvline(corner, color="gray", lw=0.8)
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("|ω_m / V| [rad/s/V]")
    ax.set_title("Precession motor (Fig 4.4)")
    ax.legend(fontsize=8)
    img = rep.save(fig, "motor_bode.png")
    rows = [["s²", f"{den[0]:.4g}", "1.19e-9 (typo: 1.19e-10)"],
            ["s¹", f"{den[1]:.4g}", "6.782e-7"], ["s⁰", f"{den[2]:.4g}", "1.39e-4"],
            ["numerator", f"{num[-1]:.4g}", "0.0103"]]
    rep.add("## 2. Precession motor transfer function (Tab 4.1, eq 4.7/4.8, Fig 4.4)\n\n"
            + md_table(["coefficient", "ours (from Tab 4.1)", "thesis eq 4.8"], rows)
            + f"\n\nPoles {poles[0]:.1f} and {poles[1]:.1f} rad/s (real); DC gain "
              f"{dc:.1f} rad/s/V; −3 dB corner **{corner:.0f} rad/s** (thesis ≈ 200 rad/s). "
              f"With the printed 1.19e-9 the poles would be complex "
              f"({printed_poles[0]:.0f}), which contradicts Fig 4.4: J·L = (33.9+0.7)e-7 · "
              f"3.44e-5 = 1.19e-10, so eq 4.8 has a factor-10 typo.\n\n" + img)
    rep.row("motor corner frequency [rad/s]", f"{corner:.0f}", "≈ 200", "eq 4.8 typo fixed")


def section_lqr(rep: Report, theo: Any, ident: Any, runs: Mapping[str, Run]) -> None:
    from gyrostab import design

    gyro = _rig(runs).gyro
    momentum = float(gyro.spin_inertia * gyro.target_spin_speed)
    rows = []
    for label, plant in (("theoretical, B44 = 0", theo), ("identified, B44 = 1.41", ident)):
        plant = plant.replace(angular_momentum=momentum)
        A, B, _ = design.lqr_plant(plant)
        c = design.controllability(A, B)
        A2, B2 = design.thesis_printed_plant(plant)
        c2 = design.controllability(A2, B2)
        rows.append([label, f"{c.rank}/3", f"{c.determinant:.3g}", f"{c2.rank}/3",
                     "uncontrollable" if plant.damping == 0 else "controllable"])
    text = ("## 3. Controllability and LQR gains (§4.4, Table 6.4)\n\n"
            + md_table([f"plant (1000 rpm, L = {momentum:.3f} N m s)", "rank W (derived)",
                        "det W", "rank W (eq 4.25 printed)", "thesis"], rows)
            + "\n\n**Not reproduced:** det W = −(C44/I44)(nL/I44)² does not contain B44, so "
              "the plant is controllable with B44 = 0 too (see `gyrostab.design."
              "controllability`); B44 = 0 only makes the open loop marginally stable.\n\n")
    rep.row("controllable with B44 = 0", "yes (rank 3)", "no", "thesis claim not reproduced")
    lqr_rows = []
    comments = {1: "Unstable System", 2: "Unstable System", 3: "Stable, Bad Performance",
                4: "Stable, High Precession Slippage", 5: "Stable, Good Performance"}
    plant = ident.replace(angular_momentum=momentum)
    theo_rows = design.table_6_4(theo.replace(angular_momentum=momentum))
    for i, row in enumerate(design.table_6_4(plant), 1):
        k = row["K_thesis_convention"]
        kt = row["K_thesis_printed"]
        k_theo = theo_rows[i - 1]["K_thesis_convention"]
        lqr_rows.append([i, "diag(" + ", ".join(f"{q:g}" for q in row["Q"]) + ")",
                         f"{row['R']:g}", "[" + ", ".join(f"{v:.4g}" for v in k) + "]",
                         "[" + ", ".join(f"{v:.4g}" for v in k_theo) + "]",
                         "[" + ", ".join(f"{v:.4g}" for v in kt) + "]",
                         rel_diff(float(k[2]), float(kt[2])), cell(row["stable"]), comments[i]])
    text += (md_table(["exp", "Q", "R", "K ours, identified plant (thesis sign)",
                       "K ours, theoretical plant", "K thesis", "ΔK3",
                       "stable (linear)", "thesis comment"], lqr_rows)
             + "\n\nK3 = √(Q33/R) exactly (the third column of A is zero). Rows 1–3 obey this; "
               "rows 4–5 do not with the printed Q33 (K3 = 1 needs Q33 = 1e-3, K3 = 0.4082 "
               "needs 1.667e-4): typos in Table 6.4, or the K came from another Q. K1/K2 depend "
               "on the plant the thesis used (not stated); we design on the identified plant "
               "at 1000 rpm. 'Unstable' in the thesis is the rig (motor saturation, sensor "
               "noise), not the linear loop, which LQR always stabilises. The co-simulations "
               "use the thesis's K (exp 5 at 1000 rpm, its 1500/2000 rpm gains), not ours.")
    rep.add(text)
    row5 = design.table_6_4(ident.replace(angular_momentum=momentum))[4]
    rep.row("LQR K (Tab 6.4 exp 5)", "[" + ", ".join(
        f"{v:.4g}" for v in row5["K_thesis_convention"]) + "]", "[64.38, 8.89, 0.4082]",
        "printed Q33 inconsistent with K3")



def section_root_locus(rep: Report, theo: Any, ident: Any, runs: Mapping[str, Run]) -> None:
    import control

    from gyrostab import design

    gyro = _rig(runs).gyro
    j = float(gyro.spin_inertia)
    loop = design.pvpi_transfer_function(*PVPI_GAINS)
    momenta = j * np.linspace(0.0, 2.5 * 209.44, 300)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    rows = []
    for label, plant, colour in (("theoretical", theo, "tab:orange"),
                                 ("identified", ident, "tab:blue")):
        poles = design.root_locus_over_momentum(plant, loop, momenta[1:])
        ax.plot(poles.real.ravel(), poles.imag.ravel(), ".", ms=1.5, color=colour, label=label)
        worst = float(np.max(poles.real))
        rows.append([label, f"{worst:.4f}", "yes" if worst < 0 else "no"])
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlim(-15, 1)
    ax.set_ylim(-12, 12)
    ax.set_xlabel("Re s [rad/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.set_title("Root locus over L = J·Ω, 0..5000 rpm, PV-PI (Fig 5.10)")
    ax.legend(fontsize=8)
    img1 = rep.save(fig, "root_locus.png")
    omega = np.logspace(-1, 2, 500)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    bode_rows = []
    for label, plant, colour in (("theoretical", theo, "tab:orange"),
                                 ("identified", ident, "tab:blue")):
        ol = control.tf([1.0], [plant.inertia, plant.damping, plant.stiffness])
        p1000 = plant.replace(angular_momentum=j * 104.72)
        cl = design.closed_loop_roll(p1000, loop)
        mag_ol, _ = design.bode_data(ol, omega)
        mag_cl, _ = design.bode_data(cl, omega)
        ax.loglog(omega, mag_ol, "--", color=colour, label=f"OL {label}")
        ax.loglog(omega, mag_cl, color=colour, label=f"CL {label} (PV-PI, 1000 rpm)")
        band = (omega >= 1.25) & (omega <= 3.12)
        k = int(np.argmax(mag_ol))
        ratio = mag_cl / mag_ol
        notch = int(np.argmin(ratio))
        above = float(np.max(ratio))
        bode_rows.append([label, f"{omega[notch]:.2f} ({20 * math.log10(ratio[notch]):.0f} dB)",
                          f"{omega[int(np.argmax(ratio))]:.1f} ({20 * math.log10(above):+.1f} dB)",
                          f"{omega[k]:.2f}",
                          f"{20 * math.log10(mag_cl[k] / mag_ol[k]):.1f}",
                          f"{20 * math.log10(np.max(mag_cl[band] / mag_ol[band])):.1f}"])
    ax.axvspan(1.25, 3.12, color="gray", alpha=0.15)
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("|φ/τ_wave| [rad/(N m)]")
    ax.set_title("Open / closed loop roll (Fig 5.11)")
    ax.legend(fontsize=7)
    img2 = rep.save(fig, "closed_loop_bode.png")
    rep.add("## 5. Root locus and closed-loop Bode (Figs 5.10, 5.11)\n\n"
            + md_table(["plant", "max Re(pole) over 0–5000 rpm [rad/s]",
                        "stable for all speeds (thesis: yes)"], rows)
            + "\n\n" + md_table(["plant", "deepest CL/OL at ω [rad/s]",
                                 "largest CL/OL at ω [rad/s]", "OL peak ω [rad/s]",
                                 "CL/OL at the peak [dB]",
                                 "worst CL/OL in 1.25–3.12 rad/s [dB]"], bode_rows)
            + "\n\nThe PV-PI law is our realisation of eq 4.16 (one integrator fewer than "
              "printed; eq 4.17 as printed is unstable with the thesis gains, see "
              "`gyrostab.design.eq_4_17_printed`), ideal actuator. The thesis's 'significant "
              "reduction around 1 rad/s' is reproduced: the precession loop "
              "s² + K_E s + K_EI puts closed-loop zeros at √K_EI = 1 rad/s, a deep notch. "
              "The roll resonance peak (5–6 rad/s) is removed as well; by the waterbed "
              "effect the closed loop exceeds the open loop only above it (largest CL/OL "
              "column), outside the 0.2–0.5 Hz (1.25–3.12 rad/s, shaded) comfort band.\n\n"
            + img1 + "\n\n" + img2)
    stable = all(r[2] == "yes" for r in rows)
    rep.row("PV-PI stable for all flywheel speeds", "yes" if stable else "no", "yes", "")
