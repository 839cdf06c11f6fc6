"""Report sections from the co-simulations: free decay, identification, wave, performance.

4. free decay from 20°, LQR vs PV-PI (Fig 4.8); 6. system identification from the chirps
(Table 5.1 layout); 7. the wave disturbance, both readings of "T = 4 s"; 8. performance at
1000/1500/2000 rpm (Tables 6.2/6.3/6.5/6.6, Figs 6.1–6.10). Each takes the :class:`Run` of its
cases by name (a missing or failed run becomes a table row saying so) and adds its markdown,
figures and summary rows to a :class:`Report`. Every parameter a section uses (the ship of the
closed-form decay, the sea of the spectra, the thesis case of a summary) is the run's own
(:attr:`Case.thesis_case`, :attr:`Case.system_params`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .cases import PERF_ROWS, TABLE_5_1, Run
from .document import Report, cell, md_table, pyplot, rel_diff

__all__ = ["settling_time", "section_free_decay", "section_sysid", "section_wave",
           "section_performance"]


def settling_time(t: np.ndarray, y: np.ndarray, band: float) -> float | None:
    """First time [s] after which |y| stays within ``band``; None if it ends outside."""
    outside = np.nonzero(np.abs(y) > band)[0]
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == y.size - 1:
        return None
    return float(t[outside[-1] + 1])


def section_free_decay(rep: Report, runs: Mapping[str, Run]) -> None:
    from gyrostab import design

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    rows = []
    t_ref = None
    for name, label in (("free_decay_lqr", "LQR"), ("free_decay_pvpi", "PV-PI")):
        run = runs.get(name)
        if run is None or run.error:
            rows.append([label, f"run failed: {run.error if run else 'not run'}"] + [""] * 4)
            continue
        t, roll, prec = run.time, np.degrees(run["ship.roll"]), np.degrees(
            run["motor.precession"])
        t_ref, ship = t, run.case.system_params.ship  # the closed form on the run's own ship
        ax1.plot(t, roll, label=label)
        ax2.plot(t, prec, label=label)
        rows.append([label, cell(settling_time(t, roll, 2.0), ".2f"),
                     cell(settling_time(t, roll, 0.5), ".2f"), f"{np.max(np.abs(prec)):.1f}",
                     cell(settling_time(t, prec, 1.0), ".2f"),
                     f"{run.wall_time:.1f}"])
    if t_ref is not None:
        roll0, _ = design.analytic_free_decay(t_ref, ship.inertia, ship.damping,
                                                ship.stiffness, math.radians(20.0))
        ax1.plot(t_ref, np.degrees(roll0), color="gray", lw=0.8, label="no control (closed form)")
        rows.append(["no control (closed form, cross-check)",
                     cell(settling_time(t_ref, np.degrees(roll0), 2.0), ".2f"),
                     cell(settling_time(t_ref, np.degrees(roll0), 0.5), ".2f"), "0", "–", "–"])
    ax1.set_ylabel("roll φ [deg]")
    ax2.set_ylabel("precession α [deg]")
    ax2.set_xlabel("t [s]")
    if t_ref is not None:  # a curve to name (none when every run failed or was not run)
        ax1.legend(fontsize=8)
    ax1.set_title("Free decay from 20° (Fig 4.8), co-simulation")
    img = rep.save(fig, "free_decay.png")
    verdict = "A free-decay run failed; see the table."
    if len(rows) >= 2 and all(len(r) == 6 and r[1] != "" for r in rows[:2]):
        def num(text: str) -> float:
            return math.inf if text == "–" else float(text)

        lqr, pv = num(rows[0][1]), num(rows[1][1])
        lqr_p, pv_p = num(rows[0][4]), num(rows[1][4])
        if math.isinf(lqr_p) and math.isinf(pv_p):
            prec_text = ("neither controller brings α back within 1° inside the run "
                         "(not reproduced)")
        else:
            def when(x: float) -> str:
                return "not within the run" if math.isinf(x) else f"after {x:.2f} s"

            prec_text = (f"ours: α within 1° {when(pv_p)} (PV-PI) vs {when(lqr_p)} "
                         f"(LQR) → {'agrees' if pv_p <= lqr_p else 'differs'}")
        verdict = (f"Thesis: LQR damps the roll better (ours: LQR roll within 2° after "
                   f"{lqr:.2f} s, PV-PI after {pv:.2f} s → "
                   f"{'agrees' if lqr <= pv else 'differs'}); PV-PI brings the precession "
                   f"back to zero faster ({prec_text}).")
        rep.row("free decay: LQR damps roll faster", "yes" if lqr <= pv else "no", "yes",
                "Fig 4.8 is qualitative")
        rep.row("free decay: PV-PI re-centres α faster",
                "–" if math.isinf(lqr_p) and math.isinf(pv_p) else
                ("yes" if pv_p <= lqr_p else "no"), "yes", "")
    rep.add("## 4. Free decay from 20°, LQR vs PV-PI (Fig 4.8)\n\n"
            + md_table(["controller", "roll within 2° after [s]", "within 0.5° after [s]",
                        "max |α| [deg]", "α within 1° after [s]", "wall [s]"], rows)
            + "\n\n" + verdict + " Both controllers start at t = 0 without the starter ramp, "
              "flywheel at 1000 rpm. The thesis gives no numbers for Fig 4.8, so the "
              "comparison is qualitative. At 20° the precession saturates at its stops and "
              "the response is nonlinear.\n\n" + img)



def section_sysid(rep: Report, runs: Mapping[str, Run]) -> None:
    from gyrostab.design import identification

    rows = []
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    shown = False
    for (angle, amplitude), ref in sorted(TABLE_5_1.items()):
        name = f"chirp_{angle}deg_{amplitude:g}Nm"
        run = runs.get(name)
        if run is None:
            continue
        if run.error:
            rows.append([f"{angle}°", f"{amplitude:g} N m", "run failed: " + run.error,
                         "", "", "", ""])
            continue
        t, tau, roll = run.time, run["wave.tau_wave"], run["ship.roll"]
        fit = identification.fit_second_order(t, tau, roll)
        a, b, c = fit.den
        rows.append([f"{angle}°", f"{amplitude:g} N m",
                     f"1/({a:.3f} s² + {b:.3f} s + {c:.2f})",
                     f"1/({ref[0]} s² + {ref[1]} s + {ref[2]})",
                     f"{fit.natural_frequency:.2f} ({ref[3]})",
                     f"{fit.fit_percent:.2f} ({ref[4]})", f"{run.wall_time:.0f}"])
        if not shown:
            ax.plot(t, np.degrees(roll), lw=0.6, label=f"roll, {amplitude:g} N m chirp")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("φ [deg]")
            ax.legend(fontsize=8)
            shown = True
            if amplitude == 1.0 and angle == 0:
                rep.row("sysid 1 N m, 0°: ω_n [rad/s]", f"{fit.natural_frequency:.2f}",
                        "4.90", "simulated rig = identified average 5.18")
    ax.set_title("Identification chirp 0.5→2 Hz (Fig 5.5/5.6)")
    img = rep.save(fig, "chirp.png")
    rep.add("## 6. System identification (Table 5.1 layout)\n\n"
            + md_table(["enclosure", "torque", "fitted TF (ours)", "thesis TF",
                        "ω_n rad/s (thesis)", "fit % (thesis)", "wall [s]"], rows)
            + "\n\nThe chirps run through the FMUs (controller off, flywheel off, 5 ms "
              "communication step: ≥ 100 samples per period at 2 Hz) and are fitted with "
              "`gyrostab.design.identification.fit_second_order` (output-error, MATLAB "
              "tfest/compare fit %). The simulated rig *is* the linear model "
              "1/(1.82 s² + 1.41 s + 48.85), so every fit returns it with ≈ 100 % fit, "
              "whatever the amplitude. The "
              "thesis's amplitude dependence (stiffer and more damped at 0.3 N m, 60–83 % "
              "fit) is the real rig's friction and nonlinearity, which the model does not "
              "have; the 60° enclosure angle changes nothing here because, with the "
              "flywheel stopped, the gimbal angle does not enter the roll equation in our "
              "model (the rig's enclosure inertia about the roll axis does vary with it).\n\n"
            + img)


def section_wave(rep: Report, runs: Mapping[str, Run]) -> None:
    from gyrostab import parameters, wave
    from gyrostab.design import metrics

    def sea_of(name: str) -> Any:
        """The wave parameters of run ``name``, or of its thesis case when it was not run
        (``--quick`` runs no ``undamped_tp``)."""
        run = runs.get(name)
        if run is not None:
            return run.case.system_params.wave
        return parameters.thesis_case(name).params.wave

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5))
    omega = np.linspace(0.2, 12.0, 2000)
    rows = []
    for label, base, colour in (("T1 = 4 s (mean, default)", "undamped_1000", "tab:blue"),
                                ("Tp = 4 s (peak, *_tp)", "undamped_tp", "tab:red")):
        p = sea_of(base)
        s_eta = wave.elevation_spectrum(omega, p)
        hs = wave.significant_height(s_eta, omega)
        t1 = wave.mean_period(s_eta, omega)
        tp = wave.peak_period(s_eta, omega)
        s_tau = wave.moment_spectrum(omega, p)
        ax2.plot(omega, s_tau, color=colour, label=f"S_τ analytic, {label}")
        run = runs.get(base)
        std = None
        if run is not None and not run.error and "wave.tau_wave" in run:
            t, tau = run.time, run["wave.tau_wave"]
            std = float(np.std(tau))
            keep = t <= min(60.0, t[-1])
            ax1.plot(t[keep], tau[keep], lw=0.7, color=colour, label=label)
            f, psd = metrics.power_spectrum(t, tau)
            ax2.plot(2 * np.pi * f, psd / (2 * np.pi), lw=0.6, alpha=0.6, color=colour,
                     label=f"periodogram of the Wave FMU, {label}")
        m0 = float(np.sum(0.5 * (s_tau[1:] + s_tau[:-1]) * np.diff(omega)))
        rows.append([label, p.spectrum, f"{hs:.3f}", f"{t1:.2f}", f"{tp:.2f}",
                     f"{math.sqrt(m0):.4f}", cell(std, ".4f")])
    ax1.set_xlabel("t [s]")
    ax1.set_ylabel("τ_wave [N m]")
    ax1.legend(fontsize=7)
    ax1.set_title("Wave roll moment (PM, Hs 0.5 m, 17 kg, GM 0.15 m, T_M = 1)")
    ax2.set_xlim(0, 8)
    ax2.set_xlabel("ω [rad/s]")
    ax2.set_ylabel("S_τ [(N m)² s/rad]")
    ax2.legend(fontsize=7)
    img = rep.save(fig, "wave.png")
    sea = sea_of("undamped_1000")
    rep.add("## 7. Wave disturbance (§6: PM, H 0.5 m, T 4 s, m 17 kg, GM 0.15 m)\n\n"
            + md_table(["reading of T = 4 s", "spectrum", "Hs from m0 [m]", "T1 [s]", "Tp [s]",
                        "σ_τ analytic [N m]", "σ_τ of the FMU run [N m]"], rows)
            + "\n\nThe thesis calls T the 'average wave period'; Table 2.1 lists the *mean* "
              "period T1, so the default reads it as T1 (ITTC two-parameter form, peak "
              "5.18 s) and the thesis cases `*_tp` keep the peak-period reading (Tp = 4 s). "
              "The roll moment is 17 kg · g · GM · wave slope (slope coefficient 1), "
              f"{sea.n_components} components in {sea.omega_min / (2 * math.pi):g}–"
              f"{sea.omega_max / (2 * math.pi):g} Hz (a chosen band: it covers the open- and "
              "closed-loop roll resonances; section 9 shows the 1 / 2 / 3 Hz sensitivity), "
              f"seed {sea.seed}. Section 8 shows the effect of the reading on the 1000 rpm "
              "cases.\n\n" + img)


def _summary(run: Run, base: Run | None, window: tuple[float, float] | None
             ) -> dict[str, Any]:
    from cosim.studies import summary

    return summary.summarize(run, baseline=base, thesis_case=run.case.thesis_case,
                             window=window)


def _pair(s: Mapping[str, Any], th: Mapping[str, Any], key: str, spec: str) -> str:
    """``ours (sim thesis, exp thesis)`` for one Table 6.x column."""
    ref, exp = th.get(key), th.get("exp_" + key)
    refs = ", ".join(x for x in (f"sim {ref:{spec}}" if ref is not None else "",
                                 f"exp {exp:{spec}}" if exp is not None else "") if x)
    return f"{cell(s.get(key), spec)} ({refs or '–'})"


def section_performance(rep: Report, runs: Mapping[str, Run]) -> None:
    from gyrostab.design import metrics

    plt = pyplot()
    rows_sim, rows_power = [], []
    stats: dict[str, dict[str, Any]] = {}
    rows = [r for r in PERF_ROWS if r[0] in runs]
    window_q = (8.0, 20.0) if rep.quick else None
    for name, base_name, label in rows:
        run, base = runs[name], runs.get(base_name)
        th = dict(run.case.thesis_case.thesis)
        if run.error:
            rows_sim.append([name, label, "run failed: " + run.error] + [""] * 5)
            continue
        base_ok = base if base is not None and not base.error else None
        s = _summary(run, base_ok, window_q)
        stats[name] = s
        win = f"{s['window'][0]:g}–{s['window'][1]:g}"

        rows_sim.append([name, label, win, _pair(s, th, "roll_rms_deg", ".4f"),
                         _pair(s, th, "roll_max_deg", ".4f"),
                         _pair(s, th, "precession_rms_deg", ".2f"),
                         _pair(s, th, "precession_max_deg", ".2f"), f"{run.wall_time:.0f}"])
        pr = s.get("psd_area_ratio")
        fa = s.get("fft_area_ratio")
        th_fa = (th["power_area"] / th["power_area_undamped"]) if th.get("power_area") else None
        rows_power.append([name, cell(s.get("baseline_roll_rms_deg"), ".4f"),
                           cell(s.get("roll_reduction_percent"), ".1f"), cell(fa, ".4f"),
                           "PASS" if s.get("passed") else ("FAIL" if fa is not None else "–"),
                           (f"{th_fa:.4f} ({th['power_area']}/{th['power_area_undamped']})"
                            if th_fa else "–"), cell(pr, ".4f")])
        if th.get("roll_rms_deg") is not None and not rep.quick:
            rep.row(f"{name}: roll RMS [deg]", cell(s["roll_rms_deg"], ".4f"),
                    f"{th['roll_rms_deg']:.4f}", rel_diff(s["roll_rms_deg"], th["roll_rms_deg"]))
        if th_fa and fa is not None:
            rep.row(f"{name}: FFT-area ratio (f <= {metrics.FFT_AREA_BAND_HZ:g} Hz)",
                    f"{fa:.4f}", f"{th_fa:.4f}",
                    f"{'<' if s.get('passed') else '≥'} {metrics.GOAL_FFT_AREA_RATIO:g}; "
                    f"PSD-area ratio {cell(pr, '.4f')}")
        # time series and spectrum figure of this case (Figs 6.1-6.10)
        fig, axes = plt.subplots(3, 1, figsize=(7, 7))
        t = run.time
        if base_ok is not None:
            axes[0].plot(base_ok.time, np.degrees(base_ok["ship.roll"]), color="gray", lw=0.6,
                         label="undamped")
        axes[0].plot(t, np.degrees(run["ship.roll"]), lw=0.6, label=name)
        axes[0].set_ylabel("φ [deg]")
        axes[0].legend(fontsize=7)
        axes[1].plot(t, np.degrees(run["motor.precession"]), lw=0.6, color="tab:green")
        axes[1].set_ylabel("α [deg]")
        axes[1].set_xlabel("t [s]")
        for ax in axes[:2]:
            ax.axvspan(s["window"][0], s["window"][1], color="gray", alpha=0.1)
        w = tuple(s["window"])
        if base_ok is not None:
            f, a = metrics.fft_amplitude_spectrum(base_ok.time, np.degrees(base_ok["ship.roll"]),
                                                  w)
            axes[2].plot(f, a, color="gray", label="undamped")
        f, a = metrics.fft_amplitude_spectrum(t, np.degrees(run["ship.roll"]), w)
        axes[2].plot(f, a, label=name)
        axes[2].set_xlim(0, 1.5)
        axes[2].set_xlabel("f [Hz]")
        axes[2].set_ylabel("|FFT φ| [deg]")
        axes[2].legend(fontsize=7)
        axes[0].set_title(f"{name} ({label}), co-simulation")
        rep.save(fig, f"perf_{name}.png")
    reading_rows = []
    for name in ("lqr_1000", "pvpi_1000"):
        if name not in runs:
            continue
        th = dict(runs[name].case.thesis_case.thesis)
        for suffix, label in (("", "T1 = 4 s (default)"), ("_tp", "Tp = 4 s (*_tp)")):
            st = stats.get(name + suffix)
            if st is None:
                continue
            reading_rows.append([name + suffix, label, cell(st["baseline_roll_rms_deg"], ".3f"),
                                 cell(st["roll_rms_deg"], ".4f"),
                                 f"{th['roll_rms_deg']:.4f} "
                                 f"({rel_diff(st['roll_rms_deg'], th['roll_rms_deg'])})",
                                 f"{th['exp_roll_rms_deg']:.4f} "
                                 f"({rel_diff(st['roll_rms_deg'], th['exp_roll_rms_deg'])})",
                                 cell(st["precession_rms_deg"], ".2f"),
                                 f"{th['precession_rms_deg']:.2f}"])
    reading = ("\n\n**The two readings of 'T = 4 s' (1000 rpm).**\n\n" + md_table(
        ["case", "reading", "undamped roll RMS [deg]", "roll RMS [deg]", "thesis sim (Δ)",
         "thesis exp (Δ)", "precession RMS [deg]", "thesis sim"], reading_rows)
        + "\n\nThe peak-period reading puts more energy near the roll resonance (0.82 Hz) "
          "and about doubles the roll; neither reading lands on Tables 6.2/6.5 (section 9 "
          "gives the seed spread).") if reading_rows else ""
    figs = " ".join(f"![perf_{r[0]}](perf_{r[0]}.png)" for r in rows if not runs[r[0]].error)
    note_quick = ("\n\n**--quick:** 20 s runs, flywheel at speed from t = 0, controller on at 2 s "
                  "with a 3 s ramp, window 8–20 s: not comparable with the thesis's "
                  "70–180 s figures.\n"
                  if rep.quick else "")
    rep.add("## 8. Performance (Tables 6.2/6.3/6.5/6.6, Figs 6.1–6.10)\n\n"
            "Our figure (thesis simulation, thesis experiment), degrees, over the thesis's "
            "window; the roll/precession figures are co-simulations through the FMUs.\n\n"
            + md_table(["case", "thesis", "window [s]", "roll RMS", "roll MAX", "precession RMS",
                        "precession MAX", "wall [s]"], rows_sim)
            + "\n\n" + md_table(["case", "undamped roll RMS [deg]", "RR [%]",
                                 f"FFT-area ratio (f <= {metrics.FFT_AREA_BAND_HZ:g} Hz)",
                                 f"goal < {metrics.GOAL_FFT_AREA_RATIO:g}",
                                 "thesis FFT-area ratio (areas)", "PSD-area ratio (2nd figure)"],
                              rows_power)
            + note_quick + reading
            + "\n\n**Reading the comparison.** The thesis's power figures 0.0389 / 0.0427 "
              "(1000 rpm) and 0.0540 / 0.0411 (2000 rpm) against the undamped 0.3890 / "
              "0.4335 are areas under FFT *amplitude* curves; their ratios (0.100, 0.110, "
              "0.125, 0.095) are what `FFT-area ratio` compares with, and the pass/fail is judged "
              "on it. The PSD-area ratio (amplitude squared) is a second figure only: it "
              "passes 0.15 for any roll reduction above ~61 %. "
              "The *_tp rows read T = 4 s as the peak period: the sea then has more energy "
              "near the roll resonance (0.82 Hz) and the undamped roll is larger. This "
              "section is ONE realisation (seed 2024); section 9 gives mean ± sd over 11 "
              "seeds and how many sd the thesis's figures lie away: the seed spread does not "
              "explain the gap to the simulation columns, nor does the motor model (< 5 %). "
              "The sea's synthesis band (0.1–2 Hz here, unknown in the thesis) moves every "
              "figure (section 9.2). The experiment columns also contain rig friction, sensor "
              "drift and the gimbal's precession drift (Figs 6.4–6.6), which the model does "
              "not have.\n\n" + figs)
