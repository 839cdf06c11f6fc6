"""Fast tests of ``build_fmus.py``'s pure parts: unit parsing and the SSD writer (no FMU build)."""

from __future__ import annotations

import importlib.util
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def builder():
    spec = importlib.util.spec_from_file_location("build_fmus_under_test", ROOT / "build_fmus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("unit", "exponents"),
    [
        ("N.m", {"kg": 1, "m": 2, "s": -2}),
        ("N.m.s", {"kg": 1, "m": 2, "s": -1}),  # angular momentum
        ("N.m.s/rad", {"kg": 1, "m": 2, "s": -1, "rad": -1}),
        ("kg.m2", {"kg": 1, "m": 2}),
        ("rad/s2", {"rad": 1, "s": -2}),
        ("V.s/rad", {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}),
        ("N.m/A", {"kg": 1, "m": 2, "s": -2, "A": -1}),
        ("Ohm", {"kg": 1, "m": 2, "s": -3, "A": -2}),
        ("H", {"kg": 1, "m": 2, "s": -2, "A": -2}),
        ("Hz", {"s": -1}),
        ("1", {}),
    ],
)
def test_unit_exponents(builder, unit, exponents):
    assert builder.unit_exponents(unit) == (exponents, 1.0)


def test_units_without_integer_exponents_are_recognised(builder):
    # a noise density: rad/s/sqrt(Hz) = rad s^-1/2, not expressible as FMI/SSP BaseUnit
    assert builder.unit_exponents("rad/s/Hz0.5") is None
    assert builder.unit_exponents("furlong") is None


def test_step_size_hint_only_for_components_slower_than_the_base_step(builder, tmp_path):
    from fmpy.ssp.ssd import read_ssd

    files = {model: tmp_path / f"{model}.fmu" for model, _ in builder.FMUS}
    default_ssd = builder.ssd_document(files).decode()
    assert "osp:StepSizeHint" not in default_ssd  # sensor and controller sample at 1 ms
    # a base step of 0.5 ms: now both sampled blocks are slower than the base step
    ssd = builder.ssd_document(files, base_step=0.0005).decode()
    for name in ("sensor", "controller"):
        component = ssd.split(f'<ssd:Component name="{name}"')[1].split("</ssd:Component>")[0]
        assert '<osp:StepSizeHint value="0.001" />' in component
    for name in ("wave", "ship", "gyro", "motor"):
        component = ssd.split(f'<ssd:Component name="{name}"')[1].split("</ssd:Component>")[0]
        assert "StepSizeHint" not in component
    assert 'baseStepSize="0.0005"' in ssd
    archive = tmp_path / "hinted.ssp"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd)
    read_ssd(str(archive))  # still valid SSP 1.0 (raises otherwise)


@pytest.mark.fmu
def test_fmu_without_shim_still_runs_in_python_and_reports_errors(builder, tmp_path):
    # the fallback when no C compiler exists: pythonfmu's plain binary, Python hosts only
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    import gyrostab.ship  # noqa: F401 - the FMU then reuses the installed modules
    from fmus.builder import NO_SHIM
    from fmus.shim import binary_note

    path, note = builder.build_fmu("Ship", tmp_path, shim=False)
    assert note == NO_SHIM
    assert binary_note(path) == NO_SHIM  # the FMU says which binary it carries
    with zipfile.ZipFile(path) as zf:
        assert not any(n.endswith("_pythonfmu.so") for n in zf.namelist())
    assert validate_fmu(str(path)) == []
    result = simulate_fmu(
        str(path), stop_time=0.01, step_size=1e-3, start_values={"initial_roll": 0.2}
    )
    assert result["roll"][0] == 0.2
    messages = []
    refused = simulate_fmu(
        str(path),
        stop_time=0.01,
        step_size=1e-3,
        start_values={"inertia": -1.0},
        debug_logging=True,
        logger=lambda *args: messages.append(args),
    )
    # pythonfmu alone: fmi2OK at initialisation, fmi2Discard at the first step (fmpy then
    # stops at t = 0), and the named error still reaches the host's logger
    assert refused["time"].max() == 0.0  # never advanced
    assert [m[-1] for m in messages if m[2] == 3][0] == b"ship.inertia = -1.0: must be > 0"


@pytest.mark.fmu
def test_fmu_built_without_a_c_compiler_runs_and_says_which_binary_it_carries(
        builder, tmp_path, monkeypatch):
    # no cc/gcc/clang on PATH and no $CC at build time: the builder keeps pythonfmu's binary,
    # says so in the build note and in the model description, and the FMU runs in fmpy
    from fmpy import read_model_description, simulate_fmu

    import gyrostab.ship  # noqa: F401 - the FMU then reuses the installed modules
    from fmus.shim import binary_note, find_compiler

    empty = tmp_path / "no-compilers"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CC", raising=False)
    assert find_compiler() is None
    with pytest.warns(RuntimeWarning, match="Ship: shim not installed: no C compiler"):
        path, note = builder.build_fmu("Ship", tmp_path, shim=True)
    monkeypatch.undo()
    assert note == "plain pythonfmu binary (no C compiler)"
    assert binary_note(path) == note
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        description = zf.read("modelDescription.xml").decode()
    assert "binaries/linux64/Ship.so" in names
    assert not any(n.endswith("_pythonfmu.so") for n in names)  # not the shim
    assert 'shim="no"' in description
    assert read_model_description(str(path)).guid  # still a valid model description
    result = simulate_fmu(str(path), stop_time=0.01, step_size=1e-3,
                          start_values={"initial_roll": 0.2})
    assert result["roll"][0] == 0.2 and result["time"][-1] == pytest.approx(0.01)
    assert result["roll"][-1] != 0.2  # it stepped


def test_default_system_is_built_only_when_missing_or_stale(builder, tmp_path, monkeypatch):
    """fmus.builder.default_system: the project's SSP, (re)built when missing or older than
    any of its sources (what a command given no SSP runs)."""
    import io
    import os

    from fmus.builder import system

    calls: list[Path] = []

    def fake_build_all(out: Path) -> list[Path]:
        calls.append(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / system.SSP_NAME).write_bytes(b"PK")
        return [out / system.SSP_NAME]

    assert system.sources_mtime() > 0.0  # the repository's sources are found
    sources_time = 1_000_000.0
    monkeypatch.setattr(system, "build_all", fake_build_all)
    monkeypatch.setattr(system, "sources_mtime", lambda root=system.ROOT: sources_time)
    log = io.StringIO()
    ssp = system.default_system(tmp_path, stream=log)  # missing -> build
    assert calls == [tmp_path] and ssp == tmp_path / system.SSP_NAME
    assert "missing" in log.getvalue()
    os.utime(ssp, (sources_time + 10, sources_time + 10))
    system.default_system(tmp_path, stream=log)  # newer than the sources -> no build
    assert len(calls) == 1
    os.utime(ssp, (sources_time - 10, sources_time - 10))
    system.default_system(tmp_path, stream=log)  # older -> rebuild
    assert len(calls) == 2 and "older than its sources" in log.getvalue()
    monkeypatch.setattr(system, "build_all", lambda out: [])  # a build that makes nothing
    with pytest.raises(system.BuildError, match="did not produce"):
        system.default_system(tmp_path / "empty", stream=log)
