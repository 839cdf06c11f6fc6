"""Gyro sizing for a boat: ``python -m cosim size [options]``.

For a boat (a parameter set, or a size through eqs 2.17-2.21) and a design sea, prints the
angular momentum L, the flywheel spin speed and inertia, the precession limit and the
body-state gain that reach the target roll reduction, with the precession drive's peak
torque, rate and power (:func:`gyrostab.design.sizing.size_gyro`), beside the closed-form hand
estimate and the Froude-scaled rig for comparison. Writes ``size.json`` with ``--out``.

Exit status: 0 done, 2 bad input or an unreachable target (one line naming the variable).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["build_parser", "main", "size_text"]


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m cosim size`` (one-line usage errors, exit 2)."""
    from cosim.command_options import OneLineParser, real

    p = OneLineParser(prog="python -m cosim size", description=(
        "Size a gyrostabilizer (momentum, spin speed, precession limit, drive torque and "
        "power) for a boat and a design sea."))
    p.add_argument("--set", dest="set_name", default="yacht_15m",
                   help="base thesis case / SSP parameter set (default yacht_15m)")
    p.add_argument("--ship-size", default=None, metavar="length=L,beam=B,draft=T,"
                   "displacement=KG,gm=GM", help="ship from its size (eqs 2.17-2.21)")
    p.add_argument("--sea", default="thesis", help="thesis | ssN | SPECTRUM:HS:T")
    p.add_argument("--length-scale", type=real(above=0), default=1.0,
                   help="Froude scale model/full for Table 2.1 codes (default 1)")
    p.add_argument("--reduction", type=real(above=0, below=100), default=70.0,
                   help="target roll-RMS reduction [%%] (default 70)")
    p.add_argument("--precession-deg", type=real(above=0, below=90), default=60.0,
                   help="precession amplitude allowed at the peak factor [deg] (default 60)")
    p.add_argument("--peak-factor", type=real(above=0), default=4.0)
    p.add_argument("--spin-rpm", type=real(above=0), default=None,
                   help="flywheel speed [rpm] (default: the set's)")
    p.add_argument("--out", type=Path, default=None, help="write size.json there")
    return p


def size_text(sized: Any, model_params: Any, boat_params: Any) -> str:
    """The sizing result as aligned text lines (degrees and rpm at this edge)."""
    from gyrostab.design import sizing

    lam = (boat_params.wave.ship_mass / model_params.wave.ship_mass) ** (1.0 / 3.0)
    f = sizing.froude_factors(lam)
    rig_l = model_params.gyro.spin_inertia * model_params.gyro.target_spin_speed
    rows = [
        ("undamped roll RMS", f"{math.degrees(sized.undamped_roll_rms):.3f} deg"),
        ("controlled roll RMS", f"{math.degrees(sized.roll_rms):.3f} deg "
                                f"(reduction {100 * sized.reduction:.1f} %)"),
        ("angular momentum L", f"{sized.angular_momentum:.6g} N.m.s (hand estimate "
                               f"{sized.hand['angular_momentum']:.6g})"),
        ("spin speed", f"{sized.spin_speed * 30 / math.pi:.0f} rpm, flywheel "
                       f"{sized.spin_inertia:.4g} kg.m2"),
        ("body-state gain K2", f"{sized.gain:.4g}"),
        ("precession limit", f"{math.degrees(sized.precession_limit):.1f} deg at the peak "
                             "factor"),
        ("precession rate peak", f"{sized.precession_rate_peak:.3g} rad/s"),
        ("drive torque peak", f"{sized.torque_peak:.4g} N.m"),
        ("drive power mean/peak", f"{sized.power_mean:.4g} / {sized.power_peak:.4g} W"),
        ("Froude length ratio", f"{lam:.3f} (mass ratio "
                                f"{boat_params.wave.ship_mass / model_params.wave.ship_mass:.4g})"),
        ("rig L Froude-scaled", f"{rig_l * f['angular_momentum']:.6g} N.m.s "
                                f"(x lambda^4.5 = {f['angular_momentum']:.4g})"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m cosim size``: 0 ok, 2 bad input / unreachable target."""
    import dataclasses

    from cosim.errors import UsageError
    from cosim.studies.tune import _ship_from_size, parse_sea
    from cosim.studies.tune.report import write_json
    from gyrostab import parameters
    from gyrostab.design import sizing
    from gyrostab.errors import ParameterError
    from gyrostab.units import rpm_to_rad_s

    args = build_parser().parse_args(argv)
    try:
        params = parameters.thesis_case(args.set_name).params
        if args.ship_size:
            params = _ship_from_size(params, args.ship_size)
        sea = parse_sea(args.sea, params.wave, args.length_scale)
        spin = None if args.spin_rpm is None else float(rpm_to_rad_s(args.spin_rpm))
        sized = sizing.size_gyro(params, sea.wave, args.reduction / 100.0,
                                 math.radians(args.precession_deg),
                                 peak_factor=args.peak_factor, spin_speed=spin)
    except (UsageError, ParameterError) as exc:
        print(f"usage error: {exc}", file=sys.stderr)
        return 2
    print(f"sizing for {args.set_name}{' (ship from size)' if args.ship_size else ''}, "
          f"design sea {sea.name}:")
    print(size_text(sized, parameters.thesis_case("lqr_1000").params, params))
    if args.out is not None:
        from cosim.out_dir import owned_out_dir

        with owned_out_dir(args.out, ("size.json",), command="size"):
            write_json(args.out / "size.json", {"set": args.set_name, "sea": sea.name,
                                                **dataclasses.asdict(sized)})
        print(f"wrote {args.out / 'size.json'}")
    return 0
