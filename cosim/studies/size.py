"""Gyro sizing for a boat from its data: ``python -m cosim size [options]``.

The boat: ``--displacement`` [kg] and ``--gm`` [m] with ``--roll-period`` [s] or
``--roll-inertia`` [kg·m²] (or ``--beam`` [m] for the eqs 2.17-2.18 estimate),
``--damping-ratio`` and, for the block-coefficient check, ``--length`` / ``--beam`` /
``--draft`` [m] (:func:`gyrostab.design.boat.ship_from_data`); without them the base set's
ship (``--set``, default ``yacht_15m``) or ``--ship-size``. The sea: ``--sea`` (as ``tune``'s)
or ``--spectrum``, ``--hs`` [m], ``--period`` [s] and ``--period-type`` (tp / t1 / tz, which
period was quoted; :func:`gyrostab.design.boat.spectrum_period`), ``--gamma``,
``--slope-coefficient`` and ``--band`` [rad/s].

Two questions:

* forward (default): the angular momentum L [N·m·s] that reaches ``--reduction`` with the
  precession at ``--precession-deg`` at ``--peak-factor`` σ under body-state control
  (:func:`gyrostab.design.sizing.size_gyro`), beside the flat-spectrum hand estimate and
  whether it applies;
* inverse (``--angular-momentum L [L ...]`` with ``--spin-rpm N [N ...]``): the reduction,
  the precession at k σ, the drive's peak torque and power of each unit
  (:func:`gyrostab.design.sizing.rate_gyro`); several units give a catalogue table.

Every derived quantity is printed: I44 + A44, B44, C44, the natural roll period, the sea's
three periods, the uncontrolled roll RMS. ``--fmu`` checks the result in the time domain
through the FMU co-simulation (``build/GyroStabilizer.ssp``; the system of
:func:`gyrostab.design.sizing.sized_system`: flywheel, scaled drive, body-state control) and
prints the measured reduction and precession beside the predicted ones (with the fast
reference's figures for the same runs). ``--out`` writes ``size.json``.

Exit status: 0 done, 2 bad input or an unreachable target (one line naming the option or
the variable).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import UsageError
from . import DefaultSystem, system_to_run
from .inputs import MAX_HS, MAX_PERIOD, SEA_HELP, parse_sea, parse_ship_size

__all__ = ["build_parser", "main", "size_text", "boat_text", "catalogue_table",
           "time_domain_check"]

_SIGNALS = ("ship.roll", "motor.precession", "motor.current")
#: What ``size --out`` writes (``tune.args`` for a single sizing).
SIZE_OUTPUTS = ("size.json", "tune.args")
#: Most gyros rated in one call.
MAX_UNITS = 100


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m cosim size`` (one-line usage errors, exit 2)."""
    from cosim.command_options import OneLineParser, count, real

    positive = real(above=0)
    p = OneLineParser(prog="python -m cosim size", description=(
        "Size a gyrostabilizer for a boat and a design sea (angular momentum, spin, drive "
        "torque and power), or rate given gyros (--angular-momentum); --fmu checks the "
        "result in the time domain through the FMUs."))
    p.add_argument("--set", dest="set_name", default="yacht_15m",
                   help="base thesis case / SSP parameter set: the drive family, sensor and "
                   "what the boat options leave out (default yacht_15m)")
    boat = p.add_argument_group("boat (SI units; without them the set's ship)")
    boat.add_argument("--displacement", type=positive, metavar="KG",
                      help="displacement mass [kg] (22 t = 22000)")
    boat.add_argument("--gm", type=positive, metavar="M", help="metacentric height GM [m]")
    boat.add_argument("--roll-period", type=positive, metavar="S",
                      help="natural roll period T44 [s]; gives I44 + A44 = C44 (T44/2pi)^2")
    boat.add_argument("--roll-inertia", type=positive, metavar="KG.M2",
                      help="total roll inertia I44 + A44 [kg.m2] (instead of --roll-period)")
    boat.add_argument("--damping-ratio", type=real(0, below=10), default=None, metavar="ZETA",
                      help="roll damping ratio [-] (default 0.1, thesis eq 2.21: 'generally "
                      "around 0.1')")
    boat.add_argument("--length", type=positive, metavar="M", help="length [m] (block coefficient "
                      "check)")
    boat.add_argument("--beam", type=positive, metavar="M",
                      help="beam [m] (block coefficient; I44 = 1.3 m (0.4 B)^2 without a roll "
                      "period or inertia, eqs 2.17-2.18)")
    boat.add_argument("--draft", type=positive, metavar="M", help="draft [m] (block coefficient)")
    boat.add_argument("--ship-size", default=None, metavar="length=L,beam=B,draft=T,"
                      "displacement=KG,gm=GM", help="all five at once (m, m, m, kg, m)")
    sea = p.add_argument_group("design sea")
    sea.add_argument("--sea", default=None, help=f"{SEA_HELP} (default: the set's sea)")
    sea.add_argument("--spectrum", choices=("pm", "bretschneider", "jonswap", "ittc", "issc"),
                     default=None, help="wave spectrum (with --hs and --period)")
    sea.add_argument("--hs", type=real(above=0, high=MAX_HS), metavar="M",
                     help="significant wave height [m]")
    sea.add_argument("--period", type=real(above=0, high=MAX_PERIOD), metavar="S",
                     help="wave period [s]")
    sea.add_argument("--period-type", choices=("tp", "t1", "tz"), default=None,
                     help="which period --period is: peak Tp, mean T1 or zero-crossing Tz "
                     "(default the spectrum's own: T1 for ittc/issc, Tp otherwise)")
    sea.add_argument("--gamma", type=real(1, 7), default=None, help="JONSWAP peak enhancement [-] "
                     "(default 3.3)")
    sea.add_argument("--slope-coefficient", type=positive, default=None, metavar="R",
                     help="effective wave-slope coefficient r of the roll moment [-] (default "
                     "the set's, 1: the long-wave limit; real hulls 0.5-1)")
    sea.add_argument("--band", default=None, metavar="LO,HI",
                     help="wave frequency band [rad/s] (default the set's)")
    sea.add_argument("--length-scale", type=positive, default=1.0,
                     help="Froude scale model/full for Table 2.1 codes (default 1)")
    gyro = p.add_argument_group("gyro and design")
    gyro.add_argument("--reduction", type=real(above=0, below=100), default=70.0, metavar="PERCENT",
                      help="target roll-RMS reduction [%%] (default 70)")
    gyro.add_argument("--precession-deg", type=real(above=0, below=90), default=60.0, metavar="DEG",
                      help="precession amplitude allowed at the peak factor [deg] (default 60)")
    gyro.add_argument("--peak-factor", type=positive, default=4.0, metavar="K",
                      help="the precession limit is reached at K sigma (default 4)")
    gyro.add_argument("--spin-rpm", type=positive, nargs="+", default=None, metavar="RPM",
                      help="flywheel speed [rpm] (default the set's); one per "
                      "--angular-momentum, or one for all")
    gyro.add_argument("--angular-momentum", type=positive, nargs="+", default=None,
                      metavar="NMS", help="rate these gyros instead of sizing one: angular "
                      "momentum L [N.m.s] of each")
    gyro.add_argument("--gimbal-inertia", type=positive, default=None, metavar="KG.M2",
                      help="gimbal inertia about the precession axis I_p [kg.m2] (default "
                      "4.21 x the flywheel's spin inertia, the rig's ratio)")
    gyro.add_argument("--n-gyros", type=count(1, 100), default=None,
                      help="identical units (default 1)")
    check = p.add_argument_group("time-domain check")
    check.add_argument("--fmu", action="store_true",
                       help="run the result through the FMU co-simulation and print the "
                       "measured reduction and precession")
    check.add_argument("--ssp", type=Path, default=None, help="SSP for --fmu (default "
                       "build/GyroStabilizer.ssp)")
    p.add_argument("--out", type=Path, default=None, help="write size.json there")
    return p


# =========================================================================== inputs
def _check(args: argparse.Namespace) -> None:
    """The options that must agree with each other (each value's range is its type's)."""
    if args.angular_momentum and len(args.angular_momentum) > MAX_UNITS:
        raise UsageError(f"--angular-momentum: {len(args.angular_momentum)} values, at most "
                         f"{MAX_UNITS}")
    if args.roll_period is not None and args.roll_inertia is not None:
        raise UsageError("--roll-period and --roll-inertia: give one of them")
    boat = [args.displacement, args.gm, args.roll_period, args.roll_inertia, args.length,
            args.beam, args.draft, args.damping_ratio]
    if args.ship_size and any(v is not None for v in boat[:2]):
        raise UsageError("--ship-size and --displacement/--gm: give the boat once")
    if any(v is not None for v in boat) and not args.ship_size and (
            args.displacement is None or args.gm is None):
        raise UsageError("--displacement and --gm are both needed for the boat "
                         f"(missing {'--displacement' if args.displacement is None else '--gm'})")
    sea_opts = [args.spectrum, args.hs, args.period, args.period_type, args.gamma]
    if args.sea is not None and any(v is not None for v in sea_opts):
        raise UsageError("--sea and --spectrum/--hs/--period: give the sea once")
    if any(v is not None for v in sea_opts) and (args.hs is None or args.period is None):
        raise UsageError(f"--{'hs' if args.hs is None else 'period'} is needed with "
                         "--spectrum/--period/--period-type")
    spins, units = args.spin_rpm or [], args.angular_momentum or []
    if len(spins) > 1 and len(spins) != len(units):
        raise UsageError(f"--spin-rpm: {len(spins)} values for {len(units)} "
                         "--angular-momentum values (give one, or one per unit)")


def _boat(args: argparse.Namespace, params: Any) -> tuple[Any, dict[str, Any] | None]:
    """The params with the boat of the options, and its derived coefficients (None: the
    set's ship)."""
    from gyrostab.design import boat

    data: dict[str, Any] | None = None
    if args.ship_size:
        data = parse_ship_size(args.ship_size)
    elif args.displacement is not None:
        data = {k: getattr(args, k) for k in ("displacement", "gm", "length", "beam", "draft")}
    if data is None:
        if args.damping_ratio is not None:  # the set's ship at another damping ratio
            from gyrostab import ship

            ratio = args.damping_ratio
            p = params.ship
            params = params.replace("ship", damping=ship.roll_damping(ratio, p.stiffness,
                                                                      p.inertia))
        return params, None
    coefficients = boat.ship_from_data(
        data["displacement"], data["gm"], roll_period=args.roll_period,
        roll_inertia=args.roll_inertia, beam=data.get("beam"), length=data.get("length"),
        draft=data.get("draft"),
        damping_ratio=0.1 if args.damping_ratio is None else args.damping_ratio)
    coefficients["displacement"] = data["displacement"]
    return boat.apply_ship(params, coefficients, data["displacement"]), coefficients


def _sea(args: argparse.Namespace, params: Any) -> Any:
    """The design sea (:class:`gyrostab.design.tuning.SeaState`) of the options."""
    from gyrostab.design import boat, tuning

    base = params.wave
    changes: dict[str, Any] = {}
    if args.slope_coefficient is not None:
        changes["slope_coefficient"] = args.slope_coefficient
    if args.band is not None:
        try:
            lo, hi = (float(v) for v in args.band.split(","))
        except ValueError:
            raise UsageError(f"--band {args.band!r}: expected LO,HI in rad/s") from None
        if not (0 < lo < hi and math.isfinite(hi)):
            raise UsageError(f"--band {args.band!r}: need 0 < LO < HI [rad/s]")
        changes.update(omega_min=lo, omega_max=hi)
    if changes:
        base = base.replace(**changes)
    if args.hs is not None:
        spectrum = args.spectrum or base.spectrum
        wave = base.replace(signal="spectrum", spectrum=spectrum, hs=args.hs,
                            **({"gamma": args.gamma} if args.gamma is not None else {}))
        own = "t1" if spectrum in tuning.MEAN_PERIOD_SPECTRA else "tp"
        kind = args.period_type or own
        key, value = boat.spectrum_period(wave, args.period, kind)
        wave = wave.replace(**{key: value})
        name = f"{spectrum} Hs {args.hs:g} m {kind.upper()} {args.period:g} s"
        return tuning.SeaState(name=name, wave=wave)
    if args.sea is None:
        return tuning.SeaState(name=f"the sea of {args.set_name}", wave=base)
    return parse_sea(args.sea, base, args.length_scale)


# =========================================================================== output
def _rows(rows: Sequence[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def boat_text(params: Any, coefficients: dict[str, Any] | None, sea: Any) -> str:
    """The boat and the sea with every derived quantity (degrees at this edge)."""
    from gyrostab import ship
    from gyrostab.design import boat

    s = params.ship
    omega = ship.natural_frequency(s)
    source = coefficients["inertia_source"] if coefficients else "the set's ship"
    rows = []
    if coefficients:
        rows.append(("displacement, GM", f"{coefficients['displacement']:.6g} kg, "
                     f"{coefficients['gm']:.4g} m"))
    rows += [
        ("C44 = m g GM", f"{s.stiffness:.6g} N.m/rad"),
        ("I44 + A44", f"{s.inertia:.6g} kg.m2 ({source})"),
        ("B44 = 2 zeta sqrt(C44 (I44 + A44))",
         f"{s.damping:.6g} N.m.s/rad (damping ratio {ship.damping_ratio(s):.3g})"),
        ("natural roll period T44", f"{2 * math.pi / omega:.4g} s (omega44 {omega:.4g} "
                                    "rad/s)"),
    ]
    if coefficients and coefficients.get("block_coefficient") is not None:
        rows.append(("block coefficient m/(rho L B T)",
                     f"{coefficients['block_coefficient']:.3f}"))
    w = sea.wave
    periods = boat.sea_periods(w)
    rows += [
        ("design sea", sea.name),
        ("spectrum, Hs", f"{w.spectrum}, {w.hs:.4g} m (Tp {periods['tp']:.3g} s, T1 "
                         f"{periods['t1']:.3g} s, Tz {periods['tz']:.3g} s)"),
        ("wave-slope coefficient, band", f"{w.slope_coefficient:g}, {w.omega_min:.3g}-"
                                         f"{w.omega_max:.3g} rad/s, T_M {w.gain:g}"),
    ]
    return "boat and sea:\n" + _rows(rows)


def size_text(sized: Any, model_params: Any, boat_params: Any) -> str:
    """A sizing (or a rating) as aligned text lines (degrees and rpm at this edge)."""
    from gyrostab.design import sizing

    lam = (boat_params.wave.ship_mass / model_params.wave.ship_mass) ** (1.0 / 3.0)
    f = sizing.froude_factors(lam)
    rig_l = model_params.gyro.spin_inertia * model_params.gyro.target_spin_speed
    rows = [
        ("uncontrolled roll RMS", f"{math.degrees(sized.undamped_roll_rms):.3f} deg"),
        ("controlled roll RMS", f"{math.degrees(sized.roll_rms):.3f} deg "
                                f"(reduction {100 * sized.reduction:.1f} %)"),
        ("angular momentum L", f"{sized.angular_momentum:.6g} N.m.s"),
    ]
    if sized.hand:
        gap = sized.hand["angular_momentum"] / sized.angular_momentum - 1.0
        verdict = ("applies here (within 10 %)" if sized.hand_applies else
                   "does NOT apply here: the moment spectrum is not flat across the "
                   "controlled roll's band; use the tool's L (the linear loop on the real "
                   "spectrum)")
        rows.append(("flat-spectrum hand estimate", f"{sized.hand['angular_momentum']:.6g} "
                                                   f"N.m.s ({100 * gap:+.0f} %): {verdict}"))
    rows += [
        ("spin speed, flywheel", f"{sized.spin_speed * 30 / math.pi:.0f} rpm, "
                                 f"{sized.spin_inertia:.4g} kg.m2"),
        ("gimbal inertia I_p", f"{sized.gimbal_inertia:.4g} kg.m2"),
        ("body-state gain K2", f"{sized.gain:.4g} (fixed by the {_fixed_by(sized)})"),
        (f"precession at {sized.peak_factor:g} sigma",
         f"{math.degrees(sized.precession_peak):.1f} deg (limit "
         f"{math.degrees(sized.precession_limit):.1f} deg)"),
        (f"precession rate at {sized.peak_factor:g} sigma",
         f"{sized.precession_rate_peak:.3g} rad/s"),
        ("loop margins (gain / phase)", f"{sized.gain_margin_db:.1f} dB / "
                                        f"{sized.phase_margin_deg:.1f} deg"),
        ("drive torque peak", f"{sized.torque_peak:.4g} N.m"),
        ("drive power mean/peak", f"{sized.power_mean:.4g} / {sized.power_peak:.4g} W"),
        ("Froude length ratio to the rig", f"{lam:.3f} (rig L Froude-scaled "
                                           f"{rig_l * f['angular_momentum']:.4g} N.m.s)"),
    ]
    return _rows(rows)


def _fixed_by(sized: Any) -> str:
    return ("precession limit" if sized.limited_by == "precession" else
            "margins: the gyro never reaches the precession limit with 6 dB / 45 deg")


def catalogue_table(rated: Sequence[Any]) -> str:
    """Markdown table of several rated gyros (:func:`gyrostab.design.sizing.catalogue`)."""
    k = rated[0].peak_factor
    lines = [f"| L [N.m.s] | spin [rpm] | flywheel [kg.m2] | K2 | reduction [%] | roll RMS "
             f"[deg] | precession at {k:g} sigma [deg] | rate at {k:g} sigma [rad/s] | "
             "torque peak [N.m] | power mean [W] | power peak [W] | gain fixed by |",
             "|" + "---:|" * 11 + "---|"]
    for r in rated:
        lines.append(
            f"| {r.angular_momentum:.6g} | {r.spin_speed * 30 / math.pi:.0f} | "
            f"{r.spin_inertia:.4g} | {r.gain:.4g} | {100 * r.reduction:.1f} | "
            f"{math.degrees(r.roll_rms):.3f} | {math.degrees(r.precession_peak):.1f} | "
            f"{r.precession_rate_peak:.3g} | {r.torque_peak:.4g} | {r.power_mean:.4g} | "
            f"{r.power_peak:.4g} | {r.limited_by} |")
    return "\n".join(lines)


# =========================================================================== FMU check
def time_domain_check(params: Any, sized: Any, set_name: str, ssp: Path,
                      stop_time: float | None = None) -> dict[str, Any]:
    """The sized system (:func:`gyrostab.design.sizing.sized_system`) through the FMUs and
    the fast reference, controlled and undamped: the measured reduction (roll RMS over the
    window), the precession maximum over the whole run and the window, the current maximum.
    ``stop_time`` [s] shortens the run (the window then ends there)."""
    import numpy as np

    from cosim.run import simulate
    from gyrostab import reference
    from gyrostab.design import metrics, sizing

    system, stop, window = sizing.sized_system(params, sized)
    if stop_time is not None:
        if not stop_time > window[0]:
            raise UsageError(f"stop time {stop_time:g} s: must be after the window's start "
                             f"{window[0]:g} s")
        stop, window = float(stop_time), (window[0], float(stop_time))
    overrides = system.to_dict()

    def figures(t: Any, roll: Any, roll_u: Any, prec: Any, current: Any) -> dict[str, float]:
        rms, rms_u = metrics.rms(t, roll, window), metrics.rms(t, roll_u, window)
        return {"reduction": 1.0 - rms / rms_u, "roll_rms": rms, "undamped_roll_rms": rms_u,
                "fft_area_ratio": metrics.fft_area_ratio(t, roll, roll_u, window),
                "precession_max": float(np.max(np.abs(prec))),
                "precession_max_window": metrics.peak(t, prec, window),
                "current_max": float(np.max(np.abs(current)))}

    runs = [simulate(str(ssp), parameter_set=set_name, params=ov, stop_time=stop,
                     record=_SIGNALS)
            for ov in (overrides, {**overrides, "controller.mode": "off"})]
    fmu = figures(runs[0].time, runs[0]["ship.roll"], runs[1]["ship.roll"],
                  runs[0]["motor.precession"], runs[0]["motor.current"])
    fmu["wall_time"] = float(runs[0].wall_time + runs[1].wall_time)
    ref = reference.simulate_batch([system, system.replace("controller", mode="off")], stop,
                                   engine="vectorised", signals=_SIGNALS)
    fast = figures(ref.time, ref["ship.roll"][0], ref["ship.roll"][1],
                   ref["motor.precession"][0], ref["motor.current"][0])
    return {"fmu": fmu, "reference": fast, "stop_time": stop, "window": list(window),
            "drive_current_limit": float(system.motor.current_limit),
            "drive_max_torque": _max_torque(system.motor)}


def _max_torque(motor: Any) -> float:
    from gyrostab import motor as motor_block

    return float(motor_block.max_output_torque(motor))


def _check_text(sized: Any, check: dict[str, Any]) -> str:
    f, r = check["fmu"], check["reference"]
    w0, w1 = check["window"]
    rows = [
        ("run", f"{check['stop_time']:.0f} s, window {w0:.0f}-{w1:.0f} s; drive "
                f"{check['drive_max_torque']:.4g} N.m at {check['drive_current_limit']:.4g} A"),
        ("roll reduction (RMS)", f"FMU {100 * f['reduction']:.1f} %, reference "
                                 f"{100 * r['reduction']:.1f} %, predicted "
                                 f"{100 * sized.reduction:.1f} %"),
        ("roll RMS controlled / undamped", f"FMU {math.degrees(f['roll_rms']):.3f} / "
                                           f"{math.degrees(f['undamped_roll_rms']):.3f} deg"),
        ("precession max (whole run)", f"FMU {math.degrees(f['precession_max']):.1f} deg, "
                                       f"reference {math.degrees(r['precession_max']):.1f} "
                                       f"deg, predicted {sized.peak_factor:g} sigma "
                                       f"{math.degrees(sized.precession_peak):.1f} deg"),
        ("current max", f"FMU {f['current_max']:.4g} A, reference {r['current_max']:.4g} A"),
        ("FFT-area ratio", f"FMU {f['fft_area_ratio']:.4f}, reference "
                           f"{r['fft_area_ratio']:.4f}"),
        ("FMU wall time", f"{f['wall_time']:.0f} s (controlled + undamped)"),
    ]
    return "time-domain check (FMUs, body-state control at K2):\n" + _rows(rows)


# =========================================================================== CLI
def main(argv: Sequence[str] | None = None, *, default_ssp: DefaultSystem | None = None
         ) -> int:
    """Entry point of ``python -m cosim size``: 0 ok, 2 bad input / unreachable target.

    ``default_ssp`` finds the project's system for ``--fmu`` when ``--ssp`` is not given
    (the command line passes it; :func:`cosim.studies.system_to_run`).
    """
    import dataclasses

    from cosim.studies.tune.report import write_json
    from gyrostab import parameters
    from gyrostab.design import sizing
    from gyrostab.errors import ParameterError
    from gyrostab.units import rpm_to_rad_s

    args = build_parser().parse_args(argv)
    try:
        _check(args)
        params = parameters.thesis_case(args.set_name).params
        if args.n_gyros is not None:
            params = params.replace("gyro", n_gyros=args.n_gyros)
        params, coefficients = _boat(args, params)
        sea = _sea(args, params)
        params = params.replace(wave=sea.wave)
        limit = math.radians(args.precession_deg)
        spins = [float(rpm_to_rad_s(v)) for v in args.spin_rpm] if args.spin_rpm else []
        if args.angular_momentum:
            units = [(m, spins[i] if len(spins) > 1 else (spins[0] if spins else
                                                           float(params.gyro.target_spin_speed)))
                     for i, m in enumerate(args.angular_momentum)]
            results = sizing.catalogue(params, sea.wave, units, limit,
                                       peak_factor=args.peak_factor,
                                       gimbal_inertia=args.gimbal_inertia)
        else:
            results = [sizing.size_gyro(params, sea.wave, args.reduction / 100.0, limit,
                                        peak_factor=args.peak_factor,
                                        spin_speed=spins[0] if spins else None,
                                        gimbal_inertia=args.gimbal_inertia)]
    except (UsageError, ParameterError) as exc:
        print(f"usage error: {exc}", file=sys.stderr)
        return 2
    print(boat_text(params, coefficients, sea))
    rig = parameters.thesis_case("lqr_1000").params
    if len(results) == 1:
        head = ("rating of the gyro" if args.angular_momentum else
                f"sizing for {100 * results[0].reduction:.0f} % roll reduction")
        print(f"{head} (body-state control, precession {args.precession_deg:g} deg at "
              f"{args.peak_factor:g} sigma):")
        print(size_text(results[0], rig, params))
    else:
        print(f"catalogue (body-state control, precession {args.precession_deg:g} deg at "
              f"{args.peak_factor:g} sigma):")
        print(catalogue_table(results))
    checks = []
    if args.fmu:
        try:
            ssp = system_to_run(args.ssp, default_ssp)
        except UsageError as exc:
            print(f"usage error: {exc}", file=sys.stderr)
            return 2
        for r in results:
            check = time_domain_check(params, r, args.set_name, ssp)
            checks.append(check)
            print(_check_text(r, check))
    overrides: dict[str, Any] = {}
    if len(results) == 1:
        system = sizing.sized_system(params, results[0])[0]
        overrides = system.differences(parameters.thesis_case(args.set_name).params)
    if args.out is not None:
        from cosim.out_dir import owned_out_dir
        from cosim.results_file import atomic_write_text

        with owned_out_dir(args.out, SIZE_OUTPUTS, command="size"):
            if overrides:
                lines = ["--set", args.set_name]
                for key, value in sorted(overrides.items()):
                    lines += ["--param", f"{key}={value!r}" if isinstance(value, float)
                              else f"{key}={value}"]
                atomic_write_text(args.out / "tune.args", "\n".join(lines) + "\n")
                print(f"wrote {args.out / 'tune.args'}: the sized system as tune arguments "
                      f"(python -m cosim tune @{args.out / 'tune.args'} ...)")
            write_json(args.out / "size.json", {
                "set": args.set_name, "sea": sea.name,
                "ship": {"inertia": params.ship.inertia, "damping": params.ship.damping,
                         "stiffness": params.ship.stiffness},
                "results": [dataclasses.asdict(r) for r in results],
                **(dataclasses.asdict(results[0]) if len(results) == 1 else {}),
                "time_domain": checks, "sized_system_overrides": overrides})
        print(f"wrote {args.out / 'size.json'}")
    return 0
