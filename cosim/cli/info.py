"""The ``info`` and ``validate`` commands: describe a system, list every problem of one.

Both return the exit status (``validate``: 2 when the system has a problem) and print to
``out``; a system that does not load raises (the CLI prints one line).
"""

from __future__ import annotations

import argparse
from typing import Any, TextIO

from .errors import EXIT_OK, EXIT_USAGE

__all__ = ["describe_system", "info_command", "validate_command"]


def _format_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def describe_system(system: Any) -> str:
    """Human-readable description of a loaded system (what ``info`` prints)."""
    lines = [f"system {system.name}  ({system.source})"]
    exp = system.default_experiment
    stop = "-" if exp.stop_time is None else f"{exp.stop_time:g} s"
    step = "-" if system.base_step_size is None else f"{system.base_step_size:g} s"
    lines.append(f"default experiment: start {exp.start_time:g} s, stop {stop}, base step {step}")
    lines.append("")
    lines.append(f"components ({len(system.components)}):")
    for comp in system.components.values():
        hint = "" if comp.step_size_hint is None else f", step hint {comp.step_size_hint:g} s"
        lines.append(f"  {comp.name}: {comp.source} (model {comp.model_identifier}{hint})")
        groups: dict[str, list[Any]] = {"input": [], "output": [], "parameter": []}
        for var in comp.variables.values():
            if var.causality in groups:
                groups[var.causality].append(var)
        for causality, variables in groups.items():
            if not variables:
                continue
            lines.append(f"    {causality}s:")
            width = max(len(v.name) for v in variables)
            for var in variables:
                unit = f"[{var.unit}]" if var.unit else ""
                start = _format_value(var.start)
                start_text = f" = {start}" if start and causality == "parameter" else ""
                line = f"      {var.name:<{width}}  {var.type:<7}  {unit:<12}{start_text}"
                lines.append(line.rstrip())
    lines.append("")
    lines.append(f"connections ({len(system.connections)}):")
    for conn in system.connections:
        lines.append(f"  {conn}")
    names = system.parameter_set_names
    lines.append("")
    lines.append(f"parameter sets ({len(names)}): {', '.join(names) if names else '-'}")
    return "\n".join(lines)


def info_command(args: argparse.Namespace, out: TextIO) -> int:
    """``python -m cosim info SSP``: print :func:`describe_system`; exit status 0."""
    from ..ssp.reader import load_system

    print(describe_system(load_system(args.ssp)), file=out)
    return EXIT_OK


def validate_command(args: argparse.Namespace, out: TextIO) -> int:
    """``python -m cosim validate SSP``: print every problem; exit status 2 if any, else 0."""
    from ..ssp.reader import load_system
    from ..ssp.system import SystemValidationError

    try:
        system = load_system(args.ssp)
    except SystemValidationError as exc:
        print(f"{args.ssp}: {len(exc.problems)} problem(s)", file=out)
        for problem in exc.problems:
            print(f"  - {problem}", file=out)
        return EXIT_USAGE
    print(f"{args.ssp}: valid ({len(system.components)} components, "
          f"{len(system.connections)} connections, "
          f"{len(system.parameter_set_names)} parameter sets)", file=out)
    return EXIT_OK
