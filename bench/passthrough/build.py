"""Build the pass-through benchmark fixture: ``python bench/passthrough/build.py [--out DIR]``.

Six pythonfmu FMUs ``PassWave`` ... ``PassController`` with exactly the inputs and outputs
(Real, same names) of our six block FMUs and a ``do_step`` that only returns True, plus
``PassThrough.ssp`` wiring them with the 16 connections of ``gyrostab.wiring.CONNECTIONS``
under the same instance names (``wave``, ``ship``, ...) and the same OSP annotations
(``osp:FixedStepAlgorithm`` base step 1 ms, inline; ``osp:StepSizeHint`` where our SSP has
one). Every component has an empty parameter set ``default`` so harnesses that pass
``--set default`` work unchanged.

The FMUs go through the same pipeline as ours (``pythonfmu`` ``FmuBuilder`` with the same
capability flags, then the C shim ``fmus/shim`` compiled in, then zipped), so against
``build/GyroStabilizer.ssp`` the only difference is the code inside the Python slave.
The slaves use pythonfmu's stock ``get_real``/``set_real``/``Real`` getters; they do not
register with the shim, which therefore forwards every call to pythonfmu's binary: the
per-step cost of this system is pythonfmu's + the engine's for our wiring. ``--plain``
(``build(..., shim=False)``) leaves pythonfmu's own binary in place instead (Python hosts
only: libcosimpy, ecospy, fmpy, our master; the goal of ``bench/bench_fmus.py`` compares with
it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fmus import builder  # noqa: E402  (the project's FMU builder: shim, zip, SSD parts)

#: Prefix of the pass-through model names (``PassShip``): distinct from ours, so both kinds
#: can be loaded in one process without pythonfmu's module cache mixing them up.
PREFIX = "Pass"
SSP_NAME = "PassThrough.ssp"

_SCRIPT = '''"""Pass-through benchmark FMU with the variables of block {block!r} (generated)."""

import sys

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String

# pythonfmu 0.7.0 steals one reference to this module's globals per instantiation
# (PythonFMU #213): park one per execution, as fmus/gyrostab_slave.fresh_base does.
sys.__dict__.setdefault("_passthrough_fmu_namespaces", []).append(globals())

INPUTS = {inputs!r}
OUTPUTS = {outputs!r}
#: (name, kind, start) of the parameters and (name,) of the locals, with --with-parameters
PARAMETERS = {parameters!r}
LOCALS = {locals!r}
_TYPES = {{"real": Real, "integer": Integer, "boolean": Boolean, "string": String}}


class {model}(Fmi2Slave):
    """Inputs and outputs of block {block!r}; do_step does nothing."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in OUTPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        self.values = {{}}
        for name, kind, start in PARAMETERS:
            self.values[name] = start
            self.register_variable(_TYPES[kind](
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                getter=lambda name=name: self.values[name],
                setter=lambda value, name=name: self.values.__setitem__(name, value)),
                nested=False)
        for name in LOCALS:
            self.register_variable(Real(name, causality=Fmi2Causality.local,
                                        getter=lambda: 0.0), nested=False)

    def do_step(self, current_time, step_size):
        return True


globals()[{model}.__name__] = {model}
'''


def block_signals(block_name: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(inputs, outputs)`` of one of our blocks, from its descriptor ``gyrostab.<b>.BLOCK``."""
    import gyrostab

    block = gyrostab.block_descriptor(block_name)
    return tuple(getattr(block, "input_names", ())), tuple(block.output_names)


def block_extras(model: str) -> tuple[list[tuple[str, str, object]], list[str]]:
    """``(parameters as (name, kind, start), local names)`` of our FMU ``model``."""
    slave = builder.slave_class(model)(instance_name="passthrough")
    parameters = [(v.name, v.kind, v.start) for v in slave.variable_info
                  if v.causality == "parameter"]
    return parameters, [v.name for v in slave.variable_info if v.causality == "local"]


def _build_one(model: str, block_name: str, work: Path, with_parameters: bool = False) -> Path:
    inputs, outputs = block_signals(block_name)
    parameters, local_names = block_extras(model) if with_parameters else ([], [])
    script = work / f"{PREFIX}{model}.py"
    script.write_text(
        _SCRIPT.format(model=PREFIX + model, block=block_name, inputs=inputs, outputs=outputs,
                       parameters=parameters, locals=local_names)
    )
    return builder.pythonfmu_build(script, work)


def ssd_document(fmu_files: dict[str, Path]) -> bytes:
    """``SystemStructure.ssd`` of the pass-through system (see the module docstring)."""
    from gyrostab import parameters

    default = parameters.thesis_case(parameters.thesis_case_names()[0]).params
    root = builder.ssd_root("PassThrough", "gyrostab bench/passthrough/build.py")
    system = ET.SubElement(root, "ssd:System", {"name": "PassThrough"})
    elements = ET.SubElement(system, "ssd:Elements")
    for model, block_name in builder.FMUS:
        component = builder.add_component(elements, block_name, fmu_files[model])
        connectors = ET.SubElement(component, "ssd:Connectors")
        inputs, outputs = block_signals(block_name)
        for kind, names in (("input", inputs), ("output", outputs)):
            for name in names:
                connector = ET.SubElement(
                    connectors, "ssd:Connector", {"name": name, "kind": kind}
                )
                ET.SubElement(connector, "ssc:Real")
        bindings = ET.SubElement(component, "ssd:ParameterBindings")
        binding = ET.SubElement(bindings, "ssd:ParameterBinding")
        values = ET.SubElement(binding, "ssd:ParameterValues")
        pset = ET.SubElement(values, "ssv:ParameterSet", {"version": "1.0", "name": "default"})
        ET.SubElement(pset, "ssv:Parameters")
        builder.add_step_size_hint(
            component, builder.sample_period(block_name, getattr(default, block_name))
        )
    builder.add_connections(system)
    builder.add_default_experiment(root)
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def build(out: Path, *, verbose: bool = True, with_parameters: bool = False,
          shim: bool = True) -> Path:
    """Build the six pass-through FMUs and ``PassThrough.ssp`` into ``out``; returns the SSP.

    ``with_parameters``: the FMUs also declare our FMUs' parameters (same names, kinds and
    start values) and locals, so that a host reading every variable each step (libcosim)
    reads as many as from ours. ``shim=False``: pythonfmu's plain binary (no C shim).
    """
    import zipfile

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    files: dict[str, Path] = {}
    with tempfile.TemporaryDirectory(prefix="passthrough_build_") as tmp:
        unpacked: dict[str, Path] = {}
        for model, block_name in builder.FMUS:  # pythonfmu's builder: keep it sequential
            work = Path(tmp) / model
            work.mkdir()
            unpacked[model] = _build_one(model, block_name, work, with_parameters)

        def finish(model: str) -> tuple[str, str]:
            note = (builder.install_shim(unpacked[model], PREFIX + model) if shim
                    else builder.annotate_binary(unpacked[model], builder.NO_SHIM))
            target = out / f"{PREFIX}{model}.fmu"
            builder.zip_dir(unpacked[model], target)
            files[model] = target
            return model, note

        with ThreadPoolExecutor(max_workers=2) as pool:
            notes = dict(pool.map(finish, [m for m, _ in builder.FMUS]))
    ssp = out / SSP_NAME
    tmp_ssp = ssp.with_suffix(".ssp.tmp")
    with zipfile.ZipFile(tmp_ssp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd_document(files))
        for model, _ in builder.FMUS:
            zf.write(files[model], f"resources/{files[model].name}")
    tmp_ssp.replace(ssp)
    if verbose:
        for model, _ in builder.FMUS:
            print(f"  {files[model].name:<22} {notes[model]}")
        print(f"built {ssp} in {time.perf_counter() - started:.1f} s")
    return ssp


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python bench/passthrough/build.py [--out DIR]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "passthrough")
    parser.add_argument("--with-parameters", action="store_true",
                        help="also declare our FMUs' parameters and locals (see build())")
    parser.add_argument("--plain", action="store_true",
                        help="pythonfmu's plain binary, no C shim (Python hosts only)")
    args = parser.parse_args(argv)
    build(args.out, with_parameters=args.with_parameters, shim=not args.plain)
    return 0


if __name__ == "__main__":
    sys.exit(main())
