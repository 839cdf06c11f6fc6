"""The one loader of the thesis's parameter sets and thesis cases (``gyrostab/data/*.toml``).

One topic (reading, resolving and validating the data files), hence the length.

Data files
----------
* ``wave.toml``, ``ship.toml``, ``gyro.toml``, ``motor.toml``, ``sensor.toml``,
  ``controller.toml``: one file per block, each a table of named parameter sets
  (``[default]``, ``[rpm1000]``, ...). Values are SI (rad, rad/s, N.m, kg.m2, ...).

  - A set may say ``base = "other_set"`` and then override only some keys; chains are followed
    and cycles rejected. ``description = "..."`` documents a set and is not a parameter.
  - A value may be ``{ derive = "<function>" }``: it is computed by
    ``gyrostab.<block>.<function>(rig())`` from ``rig.toml`` (e.g. the ship's theoretical
    inertia and stiffness, thesis eqs 4.11 / 4.13). The function must be in the module's
    ``__all__``.
* ``rig.toml``: the rig's design data (thesis Tables 3.1 / 3.2), see
  :class:`gyrostab.schema.RigGeometry`.
* ``thesis_cases.toml``: the thesis's test cases (:class:`ThesisCase`), each a set name per block
  plus overrides (``"controller.enable_time" = 40.0``), stop time, RMS/MAX window and the
  thesis's own figures.

Which class a block's set builds is the block's ``BLOCK.params`` (the block registry,
:func:`gyrostab.block_descriptor`).

Every error is a :class:`~gyrostab.errors.ParameterError` (a ``ValueError``) naming the block,
the parameter (or the set / file) and the offending value.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib
import tomllib
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any, Literal, overload

from . import BLOCK_NAMES, block_descriptor, block_module
from .errors import ParameterError
from .schema import BlockParams, RigGeometry

if TYPE_CHECKING:  # the block modules import only schema/errors/units, never this module
    from .controller import ControllerParams
    from .gyro import GyroParams
    from .motor import MotorParams
    from .sensor import SensorParams
    from .ship import ShipParams
    from .wave import WaveParams

__all__ = [
    "BLOCK_NAMES",
    "DATA_DIR",
    "SystemParams",
    "ThesisCase",
    "load",
    "available_sets",
    "set_description",
    "params_class",
    "rig",
    "system",
    "thesis_case",
    "thesis_case_names",
]

# BLOCK_NAMES (the six blocks in signal-flow order, the field order of SystemParams) is the
# registry's, gyrostab.BLOCK_NAMES, re-exported here.
#: Directory holding the packaged data files.
DATA_DIR = pathlib.Path(__file__).resolve().with_name("data")

_SET_META_KEYS = frozenset({"base", "description"})
_CASE_KEYS = frozenset(
    {"base", "description", "stop_time", "step_size", "window", "sets", "overrides", "thesis",
     "thesis_source"}
)


# ---------------------------------------------------------------------------- file access
_Dir = str | pathlib.Path | None


def _data_dir(data_dir: str | pathlib.Path | None) -> pathlib.Path:
    return DATA_DIR if data_dir is None else pathlib.Path(data_dir)


@functools.lru_cache(maxsize=64)
def _parse_toml(path: pathlib.Path, mtime_ns: int, owner: str) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(owner, path.name, str(path), f"malformed TOML: {exc}") from None


def _read_toml(filename: str, owner: str, data_dir: str | pathlib.Path | None) -> dict[str, Any]:
    """Parse one data file (cached while its modification time is unchanged)."""
    path = _data_dir(data_dir) / filename
    try:
        mtime = path.stat().st_mtime_ns
    except FileNotFoundError:
        raise ParameterError(owner, filename, str(path), "data file not found") from None
    return _parse_toml(path, mtime, owner)


# ---------------------------------------------------------------------------- block sets
def params_class(block: str) -> type[BlockParams]:
    """The :class:`BlockParams` subclass of ``block`` (``gyrostab.block_descriptor(block).params``).

    Raises
    ------
    ParameterError
        If ``block`` is not one of :data:`BLOCK_NAMES`.
    """
    if block not in BLOCK_NAMES:
        raise ParameterError(
            "parameters", "block", block, f"unknown block; expected one of {', '.join(BLOCK_NAMES)}"
        )
    params: type[BlockParams] = block_descriptor(block).params
    return params


def _block_table(block: str, data_dir: str | pathlib.Path | None) -> dict[str, Any]:
    if block not in BLOCK_NAMES:
        raise ParameterError(
            "parameters", "block", block, f"unknown block; expected one of {', '.join(BLOCK_NAMES)}"
        )
    table = _read_toml(f"{block}.toml", block, data_dir)
    for name, entry in table.items():
        if not isinstance(entry, dict):
            raise ParameterError(
                block, name, entry, f"top-level entries of {block}.toml must be [set] tables"
            )
    return table


def _ordered(names: list[str]) -> tuple[str, ...]:
    return tuple(["default"] + [n for n in names if n != "default"]) if "default" in names else (
        tuple(names)
    )


def available_sets(block: str, *, data_dir: str | pathlib.Path | None = None) -> tuple[str, ...]:
    """Names of the parameter sets of ``block``, ``"default"`` first."""
    return _ordered(list(_block_table(block, data_dir)))


def set_description(
    block: str, set_name: str = "default", *, data_dir: str | pathlib.Path | None = None
) -> str:
    """The ``description`` string of one set (``""`` if it has none)."""
    table = _block_table(block, data_dir)
    if set_name not in table:
        raise _unknown_set(block, set_name, table)
    return str(table[set_name].get("description", ""))


def _unknown_set(block: str, set_name: object, table: Mapping[str, Any]) -> ParameterError:
    return ParameterError(
        block, "set", set_name,
        f"unknown parameter set; available: {', '.join(_ordered(list(table)))}",
    )


def _resolve_set(
    block: str, table: Mapping[str, Any], set_name: str, chain: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Merge a set with its ``base`` chain (the derived set's keys win)."""
    if not isinstance(set_name, str) or set_name not in table:
        if chain:
            raise ParameterError(
                block, "base", set_name,
                f"set {chain[-1]!r} names an unknown base; available: "
                f"{', '.join(_ordered(list(table)))}",
            )
        raise _unknown_set(block, set_name, table)
    if set_name in chain:
        raise ParameterError(
            block, "base", set_name, "circular base chain " + " -> ".join((*chain, set_name))
        )
    entry = table[set_name]
    values: dict[str, Any] = {}
    if "base" in entry:
        values = _resolve_set(block, table, entry["base"], (*chain, set_name))
    values.update({k: v for k, v in entry.items() if k not in _SET_META_KEYS})
    return values


def _derive_values(
    block: str, set_name: str, values: dict[str, Any], data_dir: str | pathlib.Path | None
) -> dict[str, Any]:
    """Replace ``{derive = "function"}`` values by ``gyrostab.<block>.function(rig())``."""
    out = dict(values)
    for key, value in values.items():
        if not isinstance(value, dict):
            continue
        if set(value) != {"derive"} or not isinstance(value["derive"], str):
            raise ParameterError(
                block, key, value,
                f"a table value must be {{ derive = \"<function>\" }} (set {set_name!r})",
            )
        module = block_module(block)
        function_name = value["derive"]
        if function_name not in getattr(module, "__all__", ()):
            raise ParameterError(
                block, key, value,
                f"gyrostab.{block} has no public function {function_name!r} (set {set_name!r})",
            )
        out[key] = float(getattr(module, function_name)(rig(data_dir=data_dir)))
    return out


@overload
def load(
    block: Literal["wave"], set_name: str = ..., *, data_dir: _Dir = ...
) -> WaveParams: ...
@overload
def load(
    block: Literal["ship"], set_name: str = ..., *, data_dir: _Dir = ...
) -> ShipParams: ...
@overload
def load(
    block: Literal["gyro"], set_name: str = ..., *, data_dir: _Dir = ...
) -> GyroParams: ...
@overload
def load(
    block: Literal["motor"], set_name: str = ..., *, data_dir: _Dir = ...
) -> MotorParams: ...
@overload
def load(
    block: Literal["sensor"], set_name: str = ..., *, data_dir: _Dir = ...
) -> SensorParams: ...
@overload
def load(
    block: Literal["controller"], set_name: str = ..., *, data_dir: _Dir = ...
) -> ControllerParams: ...
@overload
def load(
    block: str, set_name: str = ..., *, data_dir: _Dir = ...
) -> BlockParams: ...


def load(
    block: str, set_name: str = "default", *, data_dir: str | pathlib.Path | None = None
) -> BlockParams:
    """Build one named parameter set of one block.

    Parameters
    ----------
    block : str
        One of :data:`BLOCK_NAMES`.
    set_name : str
        A set of ``data/<block>.toml`` (see :func:`available_sets`).
    data_dir : path, optional
        Alternative data directory (tests); default the packaged ``gyrostab/data``.

    Returns
    -------
    BlockParams
        The validated record, e.g. :class:`gyrostab.ship.ShipParams`.

    Raises
    ------
    ParameterError
        Unknown block or set, unknown or missing parameter, invalid value, malformed TOML
        (naming the file), or a missing block module.
    """
    cls = params_class(block)
    table = _block_table(block, data_dir)
    values = _resolve_set(block, table, set_name)
    values = _derive_values(block, set_name, values, data_dir)
    try:
        return cls.from_dict(values)
    except ParameterError as exc:
        raise ParameterError(
            exc.block, exc.name, exc.value, f"{exc.reason} (set {set_name!r} of {block}.toml)"
        ) from None
    except TypeError as exc:  # a record whose constructor rejects the mapping
        raise ParameterError(
            block, "set", set_name, f"cannot build {cls.__name__}: {exc}"
        ) from None


# ---------------------------------------------------------------------------- rig geometry
def rig(*, data_dir: str | pathlib.Path | None = None) -> RigGeometry:
    """The rig's design data from ``rig.toml`` (thesis Tables 3.1 / 3.2)."""
    return RigGeometry.from_dict(_read_toml("rig.toml", "rig", data_dir))


# ---------------------------------------------------------------------------- system
def _split_key(key: str) -> tuple[str, str]:
    """``"ship.inertia"`` or ``"ship__inertia"`` -> ``("ship", "inertia")``."""
    if "." in key:
        block, _, name = key.partition(".")
    elif "__" in key:
        block, _, name = key.partition("__")
    else:
        raise ParameterError(
            "parameters", key, None, "override keys must be 'block.name' (or block__name)"
        )
    if block not in BLOCK_NAMES:
        raise ParameterError(
            "parameters", key, None, f"unknown block {block!r}; expected one of "
            f"{', '.join(BLOCK_NAMES)}"
        )
    return block, name


@dataclasses.dataclass(frozen=True)
class SystemParams:
    """The parameter records of all six blocks (one simulation's complete parameterisation).

    Attributes
    ----------
    wave, ship, gyro, motor, sensor, controller : BlockParams
        Validated records of the respective blocks (``WaveParams``, ``ShipParams``, ...).
    """

    wave: WaveParams
    ship: ShipParams
    gyro: GyroParams
    motor: MotorParams
    sensor: SensorParams
    controller: ControllerParams

    def __post_init__(self) -> None:
        # The controller's design plant follows the ship and the gyro unless set on purpose
        # (ControllerParams.design_plant_from_ship): one source of truth for I44, B44, C44, L.
        object.__setattr__(self, "controller", self.controller.following(self.ship, self.gyro))

    def block(self, name: str) -> BlockParams:
        """The record of block ``name``."""
        if name not in BLOCK_NAMES:
            raise ParameterError(
                "parameters", "block", name, f"unknown block; expected one of "
                f"{', '.join(BLOCK_NAMES)}"
            )
        return getattr(self, name)

    def items(self) -> Iterator[tuple[str, BlockParams]]:
        """``(block name, record)`` pairs in :data:`BLOCK_NAMES` order."""
        for name in BLOCK_NAMES:
            yield name, getattr(self, name)

    def replace(self, block: str | None = None, **changes: Any) -> SystemParams:
        """Return a copy with some parameters changed.

        ``replace("controller", mode="off")`` (or ``replace(block="controller", mode="off")``)
        changes fields of one block; ``replace(ship=other_ship_params)`` swaps whole records.
        """
        if block is not None:
            new = self.block(block).replace(**changes)
            return dataclasses.replace(self, **{block: new})  # type: ignore[arg-type]  # same class
        for name, value in changes.items():
            if name not in BLOCK_NAMES:
                raise ParameterError(
                    "parameters", name, value, f"unknown block; expected one of "
                    f"{', '.join(BLOCK_NAMES)}"
                )
            if not isinstance(value, BlockParams) or value.block != name:
                raise ParameterError(
                    "parameters", name, value, f"must be a {name} parameter record"
                )
        return dataclasses.replace(self, **changes)

    def with_overrides(self, overrides: Mapping[str, Any]) -> SystemParams:
        """Apply ``{"block.name": value}`` overrides (all validated together per block)."""
        grouped: dict[str, dict[str, Any]] = {}
        for key, value in overrides.items():
            block, name = _split_key(key)
            grouped.setdefault(block, {})[name] = value
        result = self
        for block, changes in grouped.items():
            result = result.replace(block, **changes)
        return result

    def to_dict(self) -> dict[str, Any]:
        """Flat ``{"block.name": value}`` of every parameter (SSP / FMU start values)."""
        out: dict[str, Any] = {}
        for name, record in self.items():
            for key, value in record.to_dict().items():
                out[f"{name}.{key}"] = value
        return out

    def differences(self, base: SystemParams) -> dict[str, Any]:
        """``{"block.name": value}`` of every parameter whose value differs from ``base``'s.

        The FMU-level overrides that turn a run of ``base`` (an SSP parameter set) into a run
        of these parameters, derived values included (the controller's design plant after a
        ship override): ``case.params.with_overrides(o).differences(case.params)``.
        """
        mine, theirs = self.to_dict(), base.to_dict()
        return {k: v for k, v in mine.items() if theirs.get(k) != v}


# ---------------------------------------------------------------------------- thesis cases
@dataclasses.dataclass(frozen=True, eq=False)
class ThesisCase:
    """One test case of the thesis (or a derived one).

    Attributes
    ----------
    name : str
        Case name (a table of ``thesis_cases.toml``; also the SSP parameter-set name).
    description : str
        One paragraph: what is simulated and where the thesis reports it.
    params : SystemParams
        All six blocks' parameters.
    stop_time : float
        End of the simulation [s].
    window : tuple of float
        ``(t0, t1)`` operation window for RMS/MAX statistics [s] (thesis Tables 6.2-6.6).
    thesis : dict
        The thesis's own figures for this case (degrees for angles; power areas
        dimensionless as printed), e.g. ``roll_rms_deg``, ``precession_max_deg``,
        ``exp_roll_rms_deg`` (experimental column), ``power_area``, ``power_area_undamped``.
    thesis_source : str
        Where in the thesis the figures come from.
    step_size : float
        Suggested communication step [s].
    sets : dict
        The set name used for each block.
    overrides : dict
        ``{"block.name": value}`` applied on top of the sets.
    """

    name: str
    description: str
    params: SystemParams
    stop_time: float
    window: tuple[float, float]
    thesis: dict[str, float]
    thesis_source: str = ""
    step_size: float = 1e-3
    sets: dict[str, str] = dataclasses.field(default_factory=dict)
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)


def _case_table(data_dir: str | pathlib.Path | None) -> dict[str, Any]:
    table = _read_toml("thesis_cases.toml", "thesis_case", data_dir)
    for name, entry in table.items():
        if not isinstance(entry, dict):
            raise ParameterError("thesis_case", name, entry, "entries must be tables")
    return table


def thesis_case_names(*, data_dir: str | pathlib.Path | None = None) -> tuple[str, ...]:
    """All thesis case names, ``"default"`` first."""
    return _ordered(list(_case_table(data_dir)))


def _resolve_case(
    table: Mapping[str, Any], name: str, chain: tuple[str, ...] = ()
) -> dict[str, Any]:
    if not isinstance(name, str) or name not in table:
        what = "base" if chain else "name"
        raise ParameterError(
            "thesis_case", what, name, f"unknown thesis case; available: "
            f"{', '.join(_ordered(list(table)))}"
        )
    if name in chain:
        raise ParameterError(
            "thesis_case", "base", name, "circular base chain " + " -> ".join((*chain, name))
        )
    entry = table[name]
    for key in entry:
        if key not in _CASE_KEYS:
            raise ParameterError(
                "thesis_case", f"{name}.{key}", entry[key],
                f"unknown thesis case key; expected one of {', '.join(sorted(_CASE_KEYS))}",
            )
    merged: dict[str, Any] = {"sets": {}, "overrides": {}}
    if "base" in entry:
        merged = _resolve_case(table, entry["base"], (*chain, name))
        merged = {**merged, "sets": dict(merged["sets"]), "overrides": dict(merged["overrides"])}
    for key, value in entry.items():
        if key == "base":
            continue
        if key in ("sets", "overrides"):
            if not isinstance(value, dict):
                raise ParameterError("thesis_case", f"{name}.{key}", value, "must be a table")
            merged[key].update(value)
        else:  # scalars and the thesis table replace the base's wholesale
            merged[key] = value
    return merged


def _real(name: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError("thesis_case", f"{name}.{key}", value, "must be a finite number")
    return float(value)


def thesis_case(
    name: str = "default", *, data_dir: str | pathlib.Path | None = None
) -> ThesisCase:
    """Build a thesis test case of ``thesis_cases.toml`` (see :func:`thesis_case_names`).

    Raises
    ------
    ParameterError
        Unknown thesis case, base or key; a set name that a block does not have; an invalid
        override; stop time / window out of range.
    """
    table = _case_table(data_dir)
    spec = _resolve_case(table, name)
    sets = spec["sets"]
    for block, set_name in sets.items():
        if block not in BLOCK_NAMES:
            raise ParameterError(
                "thesis_case", f"{name}.sets.{block}", set_name,
                f"unknown block; expected one of {', '.join(BLOCK_NAMES)}",
            )
    full_sets = {block: str(sets.get(block, "default")) for block in BLOCK_NAMES}
    records = {block: load(block, full_sets[block], data_dir=data_dir) for block in BLOCK_NAMES}
    # load(block, ...) builds BLOCK.params of that block, the class each field declares
    params = SystemParams(**records).with_overrides(spec["overrides"])  # type: ignore[arg-type]

    stop_time = _real(name, "stop_time", spec.get("stop_time", 180.0))
    if not stop_time > 0:
        raise ParameterError("thesis_case", f"{name}.stop_time", stop_time, "must be > 0")
    step_size = _real(name, "step_size", spec.get("step_size", 1e-3))
    if not 0 < step_size <= stop_time:
        raise ParameterError(
            "thesis_case", f"{name}.step_size", step_size, "must be in (0, stop_time]"
        )
    window_raw = spec.get("window", [0.0, stop_time])
    if not isinstance(window_raw, list) or len(window_raw) != 2:
        raise ParameterError("thesis_case", f"{name}.window", window_raw, "must be [t0, t1]")
    t0, t1 = (_real(name, "window", v) for v in window_raw)
    if not 0 <= t0 < t1 <= stop_time:
        raise ParameterError(
            "thesis_case", f"{name}.window", window_raw, "must satisfy 0 <= t0 < t1 <= stop_time"
        )
    thesis_raw = spec.get("thesis", {})
    if not isinstance(thesis_raw, dict):
        raise ParameterError("thesis_case", f"{name}.thesis", thesis_raw, "must be a table")
    thesis = {str(k): _real(name, f"thesis.{k}", v) for k, v in thesis_raw.items()}
    return ThesisCase(
        name=name,
        description=str(spec.get("description", "")),
        params=params,
        stop_time=stop_time,
        window=(t0, t1),
        thesis=thesis,
        thesis_source=str(spec.get("thesis_source", "")),
        step_size=step_size,
        sets=full_sets,
        overrides=dict(spec["overrides"]),
    )


def system(
    case: str = "default",
    *,
    data_dir: str | pathlib.Path | None = None,
    **overrides: Any,
) -> SystemParams:
    """Parameters of a thesis case with optional overrides.

    ``system("lqr_2000", controller__mode="off")``, ``system(case="pvpi_1000")`` or
    ``system("default", **{"ship.model": "rig"})``.
    """
    return thesis_case(case, data_dir=data_dir).params.with_overrides(overrides)
