"""What each hot FMI call costs through the C shim, measured in the C test host (prints only).

    python bench/bench_shim.py [--build build] [--before OLD/build] [--steps 20000]
                               [--repeat 5] [--fmu Ship ...]
    python bench/bench_shim.py --thread-state [--steps 20000] [--repeats 5]
    python bench/bench_shim.py --against OLD_SHIM.c [--fmu build/Ship.fmu]

Default: every hot call of each of our six FMUs alone, ``--steps`` calls, on a second host
thread of ``tests/fmus/c_host.c`` (``--time``: this thread's CPU clock, read once per loop):
``fmi2DoStep``, ``fmi2GetReal`` (the outputs), ``fmi2SetReal`` (the inputs),
``fmi2Get/SetInteger`` and ``fmi2Get/SetBoolean`` (one parameter of that type, where the FMU
has one) and the cycle a master makes every step, SetReal + DoStep + GetReal. Variants, run
alternately ``--repeat`` times (best of the runs, ns per call):

* ``served``: ``--build`` as built: the shim serves the hot calls itself (fmus/shim/shim.c,
  step 9);
* ``forwarded``: the same FMUs with ``GYROSTAB_SHIM_SERVE=0``: every call through
  pythonfmu 0.7.0's binary, the path the calls took before the shim served them;
* ``before``: the FMUs of another build (``--before``, e.g. main before a change);
* ``pass``: the pass-through FMU of the same block (bench/passthrough, built here): pythonfmu's
  stock slave, every call forwarded, i.e. plain pythonfmu's cost.

The cycle summed over the six FMUs, ours ÷ pass, is the C host's ratio beside the libcosim
goal of bench/bench_fmus.py. ``--thread-state`` times the shim's persistent Python thread
state against a thread state per call (``GYROSTAB_SHIM_PERSISTENT=0``) on a trivial pythonfmu
FMU, and the ecos CLI with the shim against pythonfmu's raw binary under ``LD_PRELOAD``.
``--against`` compiles a second copy of an FMU with another shim source (e.g. ``git show
HEAD~1:fmus/shim/shim.c > old.c``) and alternates the two.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmus.shim import compile_shim, find_compiler, python_runtime  # noqa: E402

FMUS = ("Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller")
CALLS = ("DoStep", "GetReal", "SetReal", "GetInteger", "SetInteger", "GetBoolean",
         "SetBoolean", "cycle")

TRIVIAL = textwrap.dedent(
    """
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class Trivial(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.x, self.v = 1.0, 0.0
            self.register_variable(Real("x", causality=Fmi2Causality.output))
            self.register_variable(Real("v", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            self.v -= step_size * self.x
            self.x += step_size * self.v
            return True
    """
)


def load_average() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def compile_host(work: Path) -> Path:
    compiler = find_compiler()
    if compiler is None:
        sys.exit("no C compiler")
    host = work / "c_host"
    subprocess.run([compiler, "-O2", "-o", str(host), str(ROOT / "tests/fmus/c_host.c"),
                    "-ldl", "-lpthread", "-lm"], check=True)
    return host


def host_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env.update(extra)
    return env


# ---------------------------------------------------------------------------- per-call costs
class Unpacked:
    """An unzipped FMU and the value references the timing mode needs."""

    def __init__(self, fmu: Path, into: Path) -> None:
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(into)
        md = ET.parse(into / "modelDescription.xml").getroot()
        self.root, self.guid = into, md.attrib["guid"]
        self.identifier = md.find("CoSimulation").attrib["modelIdentifier"]
        variables = list(md.iter("ScalarVariable"))

        def refs(causality: str, kind: str) -> list[str]:
            return [v.attrib["valueReference"] for v in variables
                    if v.get("causality") == causality and v.find(kind) is not None]

        self.outputs, self.inputs = refs("output", "Real"), refs("input", "Real")
        self.integer = refs("parameter", "Integer")[:1]
        self.boolean = refs("parameter", "Boolean")[:1]

    def command(self, host: Path, steps: int) -> list[str]:
        flags = [f for vr in self.inputs for f in ("--in", vr)]
        flags += [f for vr in self.integer for f in ("--int", vr)]
        flags += [f for vr in self.boolean for f in ("--bool", vr)]
        return [str(host), str(self.root), self.identifier, self.guid, str(steps), "0.001",
                "--thread", "--time", *flags, *self.outputs]


def time_calls(host: Path, fmu: Unpacked, steps: int, **env: str) -> dict[str, float]:
    """ns per call of each hot call (one C host run)."""
    run = subprocess.run(fmu.command(host, steps), capture_output=True, text=True,
                         env=host_env(**env), check=False)
    line = next((ln for ln in run.stdout.splitlines() if ln.startswith("c_host_time:")), None)
    if line is None:
        raise RuntimeError(f"c_host on {fmu.identifier} failed (rc {run.returncode}): "
                           f"{run.stderr[-600:]}")
    return {key: float(value) for key, value in (item.split("=") for item in line.split()[1:])}


def per_call(args: argparse.Namespace) -> int:
    print(f"bench_shim: {time.strftime('%H:%M:%S')} {load_average()}")
    with tempfile.TemporaryDirectory(prefix="bench-shim-") as tmp:
        work = Path(tmp)
        host = compile_host(work)
        sys.path.insert(0, str(ROOT / "bench" / "passthrough"))
        import build as passthrough  # bench/passthrough/build.py

        pass_ssp = passthrough.build(work / "pass", verbose=False)
        variants: dict[str, tuple[dict[str, Unpacked], dict[str, str]]] = {}
        ours = {m: Unpacked(args.build / f"{m}.fmu", work / "served" / m) for m in args.fmu}
        variants["served"] = (ours, {})
        variants["forwarded"] = (ours, {"GYROSTAB_SHIM_SERVE": "0"})
        if args.before is not None:
            variants["before"] = ({m: Unpacked(args.before / f"{m}.fmu", work / "before" / m)
                                   for m in args.fmu}, {})
        variants["pass"] = ({m: Unpacked(pass_ssp.parent / f"Pass{m}.fmu", work / "pass" / m)
                             for m in args.fmu}, {})
        best: dict[tuple[str, str], dict[str, float]] = {}
        for _ in range(args.repeat):  # alternate: load changes hit every variant alike
            for model in args.fmu:
                for label, (fmus, env) in variants.items():
                    got = time_calls(host, fmus[model], args.steps, **env)
                    old = best.setdefault((label, model), got)
                    for call, ns in got.items():
                        old[call] = min(old[call], ns)
    print(f"after: {load_average()}")
    report(best, list(variants), args.fmu, args.steps, args.repeat)
    return 0


def report(best: dict[tuple[str, str], dict[str, float]], labels: list[str], fmus: list[str],
           steps: int, repeat: int) -> dict[str, float]:
    """Print the per-call table; returns the cycle summed over ``fmus`` [ns] per label."""
    print(f"\nC host, {steps} calls per loop on a second thread, best of {repeat}; CPU ns per "
          "call")
    first = labels[0]
    print(f"{'FMU':11s} {'call':11s} " + " ".join(f"{x:>10s}" for x in labels)
          + "".join(f" {first + '÷' + x:>16s}" for x in labels[1:]))
    for model in fmus:
        for call in CALLS:
            values = [best[(label, model)].get(call, math.nan) for label in labels]
            if math.isnan(values[0]):
                continue
            print(f"{model:11s} {call:11s} "
                  + " ".join("         -" if math.isnan(v) else f"{v:10.0f}" for v in values)
                  + "".join(f" {values[0] / v:16.2f}" if not math.isnan(v) else
                            f" {'-':>16s}" for v in values[1:]))
    cycles = {label: sum(best[(label, m)]["cycle"] for m in fmus) for label in labels}
    print(f"\ncycle (SetReal + DoStep + GetReal) summed over {len(fmus)} FMUs, µs per step: "
          + ", ".join(f"{label} {cycles[label] / 1e3:.2f}" for label in labels))
    if "pass" in cycles:
        for label in labels:
            if label != "pass":
                print(f"C host ratio [{label}] ÷ pass-through: "
                      f"{cycles[label] / cycles['pass']:.2f}")
    return cycles


# ---------------------------------------------------------------------------- thread state
def build_trivial(work: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    script = work / "Trivial.py"
    script.write_text(TRIVIAL)
    return Path(FmuBuilder.build_FMU(script, dest=work))


def unpack(fmu: Path, into: Path, shim: bool) -> tuple[Path, str, str, list[int]]:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(into)
    md = ET.parse(into / "modelDescription.xml").getroot()
    identifier = md.find("CoSimulation").attrib["modelIdentifier"]
    shimmed = (into / "binaries/linux64" / f"{identifier}_pythonfmu.so").exists()
    if shim and not shimmed:
        compile_shim(into, identifier)
    if not shim and shimmed:  # put pythonfmu's own binary back
        platform = into / "binaries/linux64"
        (platform / f"{identifier}_pythonfmu.so").replace(platform / f"{identifier}.so")
    vrs = [
        int(v.attrib["valueReference"])
        for v in md.iter("ScalarVariable")
        if v.get("causality") == "output" and v.find("Real") is not None
    ]
    return into, identifier, md.attrib["guid"], vrs


def host_run(host: Path, fmu: tuple, steps: int, flags: list[str], env: dict) -> dict[str, float]:
    """One C host run; the summary line is printed before exit, so a crash AT exit (pythonfmu's
    use-after-free, without the shim) still gives timings and is counted in ``rc``."""
    root, identifier, guid, vrs = fmu
    command = [str(host), str(root), identifier, guid, str(steps), "0.001", *flags]
    result = subprocess.run(
        command + [str(v) for v in vrs], capture_output=True, text=True, env=env, check=False
    )
    line = next((ln for ln in result.stdout.splitlines() if ln.startswith("c_host:")), None)
    if line is None:
        raise RuntimeError(f"c_host failed (rc {result.returncode}): {result.stderr[-500:]}")
    fields = dict(item.split("=", 1) for item in line.split()[2:])
    return {
        "step": float(fields["us_per_step"]),
        "get": float(fields["us_per_getreal"]),
        "crashed": float(result.returncode != 0),
    }


def median_run(host, fmu, steps, repeats, flags, **extra) -> dict[str, float]:
    env = host_env(**extra)
    runs = [host_run(host, fmu, steps, flags, env) for _ in range(repeats)]
    summary = {key: statistics.median(r[key] for r in runs) for key in ("step", "get")}
    summary["crashed"] = sum(r["crashed"] for r in runs)
    return summary


def crash_note(result: dict[str, float], repeats: int) -> str:
    crashed = int(result["crashed"])
    return f"  ({crashed}/{repeats} runs crashed at exit)" if crashed else ""


def ecos_wall(ecos: Path, fmu_archive: Path, steps: int, repeats: int, **extra) -> float:
    env = host_env(**extra)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(
            [str(ecos), "simulate", "--path", str(fmu_archive), "--stepSize", "0.001",
             "--stopTime", str(steps * 1e-3), "--noCsv"],
            capture_output=True, env=env, check=True, cwd=fmu_archive.parent,
        )
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def compare_shims(host: Path, fmu_path: Path, work: Path, other: Path, steps: int,
                  repeats: int) -> None:
    """This shim vs. ``other`` (another shim.c) on one FMU, runs alternating."""
    from fmus.shim import build as shim_build

    new = unpack(fmu_path, work / f"{fmu_path.stem}_new", shim=True)
    source = shim_build.SHIM_SOURCE
    try:
        shim_build.SHIM_SOURCE = other
        old = unpack(fmu_path, work / f"{fmu_path.stem}_old", shim=True)
    finally:
        shim_build.SHIM_SOURCE = source
    env = host_env()
    print(f"\nthis shim.c vs {other}, {fmu_path.stem}, {steps} steps, {repeats} alternating "
          f"runs; median µs per call (ratio this/other)")
    for label, flags in (("main thread", []), ("2nd thread, persistent", ["--thread"])):
        runs: dict[str, list[dict[str, float]]] = {"new": [], "old": []}
        for _ in range(repeats):
            runs["new"].append(host_run(host, new, steps, flags, env))
            runs["old"].append(host_run(host, old, steps, flags, env))
        med = {k: {c: statistics.median(r[c] for r in v) for c in ("step", "get")}
               for k, v in runs.items()}
        print(f"  {label:<24} DoStep {med['new']['step']:7.2f} vs {med['old']['step']:7.2f} "
              f"({med['new']['step'] / med['old']['step']:.3f})   GetReal "
              f"{med['new']['get']:6.2f} vs {med['old']['get']:6.2f} "
              f"({med['new']['get'] / med['old']['get']:.3f})")


def zip_dir(root: Path, archive: Path) -> Path:
    with zipfile.ZipFile(archive, "w") as out:
        for path in sorted(root.rglob("*")):
            if path.is_file():
                out.write(path, path.relative_to(root).as_posix())
    return archive


def thread_state(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="bench-shim-") as tmp:
        work = Path(tmp)
        host = compile_host(work)
        fmus = [Path(f) for f in args.fmu_path] or [build_trivial(work)]
        if args.against is not None:
            for fmu_path in fmus:
                compare_shims(host, fmu_path, work, args.against.resolve(), args.steps,
                              args.repeats)
            return 0
        print(f"C host, {args.steps} steps, median of {args.repeats}; µs per call")
        print(f"{'FMU':<12} {'thread / thread state':<34} {'DoStep':>8} {'GetReal':>8}")
        for fmu_path in fmus:
            fmu = unpack(fmu_path, work / f"{fmu_path.stem}_shim", shim=True)
            cases = [
                ("2nd thread, persistent (default)", ["--thread"], {}),
                ("2nd thread, per-call (PERSISTENT=0)", ["--thread"],
                 {"GYROSTAB_SHIM_PERSISTENT": "0"}),
                ("main thread (interpreter owner)", [], {}),
            ]
            for label, flags, extra in cases:
                r = median_run(host, fmu, args.steps, args.repeats, flags, **extra)
                print(f"{fmu_path.stem:<12} {label:<34} {r['step']:8.2f} {r['get']:8.2f}"
                      + crash_note(r, args.repeats))
            raw = unpack(fmu_path, work / f"{fmu_path.stem}_raw", shim=False)
            r = median_run(host, raw, args.steps, args.repeats, ["--thread"],
                           LD_PRELOAD=python_runtime().libpython)
            print(f"{fmu_path.stem:<12} {'raw pythonfmu + LD_PRELOAD, 2nd thr':<34} "
                  f"{r['step']:8.2f} {r['get']:8.2f}" + crash_note(r, args.repeats))

        import importlib.util

        spec = importlib.util.find_spec("ecospy")
        if spec is not None and spec.origin is not None:
            ecos = work / "ecos"
            shutil.copy(Path(spec.origin).parent / "binaries/ecos", ecos)
            ecos.chmod(0o755)
            fmu_path = fmus[0]
            shimmed = zip_dir(work / f"{fmu_path.stem}_shim", work / "shim.fmu")
            raw_fmu = zip_dir(work / f"{fmu_path.stem}_raw", work / "raw.fmu")
            print(f"\necos CLI --noCsv, {fmu_path.stem}, {args.steps} steps, wall s (median)")
            for label, archive, extra in [
                ("shim, persistent", shimmed, {}),
                ("shim, PERSISTENT=0", shimmed, {"GYROSTAB_SHIM_PERSISTENT": "0"}),
                ("raw + LD_PRELOAD", raw_fmu, {"LD_PRELOAD": python_runtime().libpython}),
            ]:
                try:
                    wall = ecos_wall(ecos, archive, args.steps, args.repeats, **extra)
                    print(f"  {label:<22} {wall:7.3f}  ({1e6 * wall / args.steps:6.1f} µs/step)")
                except subprocess.CalledProcessError as error:
                    print(f"  {label:<22} failed (rc {error.returncode})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="calls per loop / steps")
    parser.add_argument("--repeat", "--repeats", dest="repeat", type=int, default=5)
    parser.add_argument("--build", type=Path, default=ROOT / "build",
                        help="our six FMUs (default build/)")
    parser.add_argument("--before", type=Path, default=None,
                        help="another build of the six FMUs, timed beside them")
    parser.add_argument("--fmu", action="append", default=None, choices=FMUS,
                        help="only these of our FMUs (repeatable)")
    parser.add_argument("--thread-state", action="store_true",
                        help="the persistent thread state and the ecos CLI (see above)")
    parser.add_argument("--against", type=Path, metavar="OLD_SHIM.c",
                        help="only compare this shim.c with another shim source")
    parser.add_argument("--fmu-path", action="append", default=[], metavar="FMU",
                        help="--thread-state / --against: these FMU files (default: a "
                             "trivial one built here)")
    args = parser.parse_args(argv)
    args.repeats = args.repeat
    if args.thread_state or args.against is not None:
        return thread_state(args)
    args.fmu = args.fmu or list(FMUS)
    return per_call(args)


if __name__ == "__main__":
    sys.exit(main())
