"""Sweep grids: reading and checking a grid file, its Cartesian product, each point's overrides.

A grid (format: :mod:`cosim.studies.sweep`) becomes a list of points (:func:`expand_grid`),
and a point becomes ``"instance.variable" -> value`` overrides (:func:`point_overrides`).
A malformed grid raises :class:`GridError` naming the key and what is wrong.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gyrostab.design.tuning import MEAN_PERIOD_SPECTRA, SEA_STATES

__all__ = ["GRID_AXES", "MAX_RUNS", "MAX_SEEDS", "MAX_STEPS", "GridError", "load_grid",
           "normalise_grid", "with_seeds", "expand_grid", "point_overrides"]

#: Named grid axes (anything else goes under ``[params]`` as "instance.variable").
GRID_AXES = ("sea_state", "spectrum", "rpm", "controller", "tm", "seed")
#: Spectra whose period is the peak period Tp (the mean-period ones: MEAN_PERIOD_SPECTRA).
_SPECTRA_TP = ("pm", "bretschneider", "jonswap")
_TOP_KEYS = {"base_set", "stop_time", "step_size", "window", "baseline", "grid", "params",
             "seeds"}


#: Most runs of one sweep (grid points x seeds), checked before the product is made.
MAX_RUNS = 100_000
#: Most seeds per grid point (``seeds = N``, ``--seeds N``).
MAX_SEEDS = 10_000
#: Most steps of one run: its recording (time and two signals, 24 B a step) stays < 2.4 GB.
MAX_STEPS = 10**8
#: Base step of the project's SSP [s] (a run without ``step_size`` uses the SSP's).
_DEFAULT_STEP = 1e-3


class GridError(ValueError):
    """A malformed grid file (names the key and what is wrong)."""


def load_grid(path: str | Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON (``.json``) grid file and check its keys.

    Returns
    -------
    dict
        ``base_set``, ``stop_time`` (or None), ``step_size`` (or None), ``window`` (or None),
        ``baseline`` (bool), ``grid`` (axis -> list), ``params`` (name -> list).

    Raises
    ------
    GridError
        Unknown top-level key or axis, a value that is not a non-empty list, an unknown sea
        state or spectrum.
    """
    from ...ssp.archive import file_kind

    path = Path(path)
    kind = file_kind(path)
    if kind not in ("regular file", "missing"):
        raise GridError(f"grid {path}: is a {kind}, not a regular file")
    try:
        text = path.read_text()
    except OSError as exc:
        raise GridError(f"grid {path}: {exc.strerror or exc}") from None
    try:
        raw = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise GridError(f"grid {path}: {exc}") from None
    return normalise_grid(raw, source=str(path))


def _as_list(where: str, value: Any) -> list[Any]:
    values = value if isinstance(value, list) else [value]
    if not values:
        raise GridError(f"{where}: empty list (a product with it would have no runs)")
    return values


def normalise_grid(raw: Mapping[str, Any], source: str = "grid") -> dict[str, Any]:
    """Check a parsed grid mapping and fill the defaults (see :func:`load_grid`)."""
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise GridError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: "
                        f"{sorted(_TOP_KEYS)}")
    grid = dict(raw.get("grid", {}))
    bad_axes = set(grid) - set(GRID_AXES)
    if bad_axes:
        raise GridError(f"{source}: [grid] unknown axis {sorted(bad_axes)}; axes are "
                        f"{list(GRID_AXES)} (other parameters go under [params] as "
                        f"\"instance.variable\")")
    grid = {k: _as_list(f"{source}: grid.{k}", v) for k, v in grid.items()}
    for state in grid.get("sea_state", []):
        if state not in SEA_STATES:
            raise GridError(f"{source}: grid.sea_state = {state!r}: must be one of "
                            f"{sorted(SEA_STATES)} (Table 2.1)")
    for spectrum in grid.get("spectrum", []):
        if spectrum not in MEAN_PERIOD_SPECTRA + _SPECTRA_TP:
            raise GridError(f"{source}: grid.spectrum = {spectrum!r}: must be one of "
                            f"{list(MEAN_PERIOD_SPECTRA + _SPECTRA_TP)}")
    params = dict(raw.get("params", {}))
    for name in params:
        inst, dot, var = name.partition(".")
        if not dot or not inst or not var:
            raise GridError(f"{source}: params key {name!r}: expected \"instance.variable\"")
    params = {k: _as_list(f"{source}: params.{k}", v) for k, v in params.items()}
    window = raw.get("window")
    if window is not None and (not isinstance(window, list) or len(window) != 2
                               or not all(_is_number(v) for v in window)
                               or not 0 <= window[0] < window[1]):
        raise GridError(f"{source}: window = {window!r}: expected [t0, t1] in seconds, "
                        f"0 <= t0 < t1")
    stop_time = _positive(source, "stop_time", raw.get("stop_time"))
    step_size = _positive(source, "step_size", raw.get("step_size"))
    if stop_time is not None and stop_time / (step_size or _DEFAULT_STEP) > MAX_STEPS:
        raise GridError(f"{source}: stop_time = {stop_time:g}: "
                        f"{stop_time / (step_size or _DEFAULT_STEP):.3g} steps of "
                        f"{step_size or _DEFAULT_STEP:g} s, more than the {MAX_STEPS:.0e} a "
                        f"run may take")
    for axis in ("rpm", "tm"):
        for value in grid.get(axis, []):
            if not (_is_number(value) and value > 0):
                raise GridError(f"{source}: grid.{axis} = {value!r}: expected a finite "
                                f"number > 0")
    for value in grid.get("seed", []):
        if isinstance(value, bool) or not isinstance(value, int) or not (
                0 <= value <= 2**31 - 1):
            raise GridError(f"{source}: grid.seed = {value!r}: expected a whole number from 0 "
                            f"to 2147483647 (an FMI Integer)")
    seeds = raw.get("seeds")
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or not (
                1 <= seeds <= MAX_SEEDS):
            raise GridError(f"{source}: seeds = {seeds!r}: expected a whole number from 1 to "
                            f"{MAX_SEEDS}")
        if "seed" in grid:
            raise GridError(f"{source}: give either seeds = N or grid.seed, not both")
        grid["seed"] = _seed_axis(seeds, str(raw.get("base_set", "lqr_1000")))
    runs = math.prod(len(v) for v in (*grid.values(), *params.values()))
    if runs > MAX_RUNS:
        raise GridError(f"{source}: the grid's product is {runs} runs, more than the "
                        f"{MAX_RUNS} a sweep may have")
    return {
        "base_set": str(raw.get("base_set", "lqr_1000")),
        "stop_time": stop_time,
        "step_size": step_size,
        "window": None if window is None else [float(window[0]), float(window[1])],
        "baseline": bool(raw.get("baseline", True)),
        "grid": grid,
        "params": params,
    }


def _is_number(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _positive(source: str, key: str, value: Any) -> float | None:
    """A top-level number that must be finite and > 0 (or absent)."""
    if value is None:
        return None
    if not (_is_number(value) and value > 0):
        raise GridError(f"{source}: {key} = {value!r}: expected a finite number > 0")
    return float(value)


def _seed_axis(n: int, base_set: str) -> list[int]:
    """``n`` seeds: the base set's wave seed, then 1, 2, ...
    (:func:`cosim.studies.seeds.seed_list`)."""
    from cosim.studies.seeds import seed_list
    from gyrostab import parameters

    try:
        first = int(parameters.thesis_case(base_set).params.wave.seed)
    except Exception:  # an unknown base set is reported when its runs fail
        first = 2024
    return seed_list(n, first)


def with_seeds(grid: Mapping[str, Any], n: int) -> dict[str, Any]:
    """The grid with a ``seed`` axis of ``n`` seeds unless it already has one (``--seeds``)."""
    out = dict(grid)
    if "seed" not in out["grid"]:
        if not 1 <= n <= MAX_SEEDS:
            raise GridError(f"--seeds {n}: expected a whole number from 1 to {MAX_SEEDS}")
        runs = math.prod(len(v) for v in (*out["grid"].values(), *out["params"].values()))
        if runs * n > MAX_RUNS:
            raise GridError(f"--seeds {n}: {runs} grid points x {n} seeds is {runs * n} runs, "
                            f"more than the {MAX_RUNS} a sweep may have")
        out["grid"] = {**out["grid"], "seed": _seed_axis(n, out["base_set"])}
    return out


def expand_grid(grid: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The Cartesian product of a normalised grid, one dict per run.

    Axis order is :data:`GRID_AXES` then the ``params`` names in file order; the last axis
    varies fastest. Every point has ``run`` (0-based index), the axis values and the shared
    settings (``base_set``, ``stop_time``, ``step_size``, ``window``, ``baseline``).
    """
    axes = [(k, grid["grid"][k]) for k in GRID_AXES if k in grid["grid"]]
    axes += list(grid["params"].items())
    names = [k for k, _ in axes]
    points = []
    for i, combo in enumerate(itertools.product(*(v for _, v in axes))):
        point = {"run": i, **dict(zip(names, combo, strict=True))}
        for key in ("base_set", "stop_time", "step_size", "window", "baseline"):
            point[key] = grid[key]
        points.append(point)
    return points


def point_overrides(point: Mapping[str, Any]) -> dict[str, Any]:
    """``"instance.variable" -> value`` overrides of one grid point.

    * ``sea_state`` n → ``wave.hs`` = Hs(n) and the period T(n) of Table 2.1, as ``wave.t1``
      for the mean-period spectra (ittc, issc) or ``wave.tp`` for the peak-period ones
      (pm, bretschneider, jonswap); the spectrum defaults to the base set's.
    * ``spectrum`` → ``wave.spectrum``; ``rpm`` → ``gyro.target_spin_speed`` [rad/s];
      ``controller`` → every field of that controller parameter set; ``tm`` → ``wave.gain``;
      ``seed`` → ``wave.seed`` and ``sensor.seed`` (the sea and the sensor noise);
      ``params`` entries as given.
    """
    from gyrostab import parameters
    from gyrostab.units import rpm_to_rad_s

    out: dict[str, Any] = {}
    if "controller" in point:
        record = parameters.load("controller", str(point["controller"]))
        out.update({f"controller.{k}": v for k, v in record.to_dict().items()})
    spectrum = point.get("spectrum")
    if spectrum is None and "sea_state" in point:
        spectrum = parameters.thesis_case(point.get("base_set", "lqr_1000")).params.wave.spectrum
    if spectrum is not None:
        out["wave.spectrum"] = spectrum
    if "sea_state" in point:
        period, hs = SEA_STATES[int(point["sea_state"])]
        out["wave.hs"] = hs
        out["wave.t1" if spectrum in MEAN_PERIOD_SPECTRA else "wave.tp"] = period
    if "rpm" in point:
        out["gyro.target_spin_speed"] = float(rpm_to_rad_s(float(point["rpm"])))
    if "tm" in point:
        out["wave.gain"] = float(point["tm"])
    if "seed" in point:
        out["wave.seed"] = int(point["seed"])
        out["sensor.seed"] = int(point["seed"])
    for key, value in point.items():
        if "." in key:
            out[key] = value
    return out
