"""Soak: one long run through the six FMUs; memory over time and temporary files at the end.

Runs ``cosim.simulate`` on ``build/GyroStabilizer.ssp`` (thesis default set) for ``--hours``
simulated hours (default 1) in a child process with a private ``$TMPDIR``, recording
``ship.roll`` and ``motor.precession`` every ``--record-every`` steps and streaming them to
``results.csv`` (so the streaming writer soaks too). An observer samples the child's resident
memory (VmRSS) every ``--sample`` simulated seconds. Printed at the end: wall time (with the
load average), RSS at the start of stepping, at the end and its peak, the growth per simulated
hour from a least-squares line through the samples after the first 10 %, the temporary
directories during the run (one cached SSP copy is expected) and after the child exited (none
expected), and the rows written.

Usage::

    python bench/bench_soak.py [--hours 1] [--record-every 10] [--sample 60] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SSP = ROOT / "build" / "GyroStabilizer.ssp"


def rss_bytes() -> int:
    """Resident set size of this process [B] (Linux /proc)."""
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def child(args: argparse.Namespace) -> None:
    """The run itself; prints one JSON line."""
    import cosim
    from cosim.observers import Observer

    class MemoryProbe(Observer):
        def __init__(self, every_s: float) -> None:
            self.every_s, self.samples = every_s, []

        def start(self, execution) -> None:
            self.every = max(1, round(self.every_s / execution.step_size))
            self.samples.append((execution.current_time, rss_bytes(), time.perf_counter()))

        def next_call_step(self, step: int) -> int:
            return -(-step // self.every) * self.every

        def step_complete(self, step: int, t: float) -> None:
            if step % self.every == 0:
                self.samples.append((t, rss_bytes(), time.perf_counter()))

    probe = MemoryProbe(args.sample)
    tmp = os.environ["TMPDIR"]
    seen: set[str] = set()

    class TempCensus(Observer):
        def next_call_step(self, step: int) -> int:
            return probe.next_call_step(step)

        def step_complete(self, step: int, t: float) -> None:
            if step % probe.every == 0:
                seen.update(os.listdir(tmp))

    stop = 3600.0 * args.hours
    t0 = time.perf_counter()
    result = _simulate_with(cosim, args, stop, probe, TempCensus())
    wall = time.perf_counter() - t0
    print(json.dumps({
        "stop_time": stop, "wall_s": wall, "steps": result.steps,
        "stepping": result.meta.get("stepping"), "rows": len(result.time),
        "samples": probe.samples, "temp_seen": sorted(seen),
        "temp_after_run": sorted(os.listdir(tmp)),
        "maxrss_bytes": _maxrss(),
    }))


def _simulate_with(cosim, args, stop, *observers):
    """``cosim.simulate`` with extra observers, through :class:`cosim.Execution`."""
    from cosim.observers import RecorderStream

    with cosim.Execution(SSP, parameter_set="default", stop_time=stop) as ex:
        rec = ex.add_observer(cosim.Recorder(("ship.roll", "motor.precession"),
                                             every=args.record_every))
        ex.add_observer(RecorderStream(rec, Path(args.out) / "results.csv"))
        for o in observers:
            ex.add_observer(o)
        ex.initialize()
        ex.simulate_until()
        ex.close()
        return ex.result()


def _maxrss() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _slope(samples: list) -> float:
    """Least-squares RSS growth [B per simulated s] over the samples after the first 10 %."""
    if len(samples) < 4:
        return float("nan")
    rest = samples[len(samples) // 10:]
    ts = [s[0] for s in rest]
    rs = [s[1] for s in rest]
    mt, mr = sum(ts) / len(ts), sum(rs) / len(rs)
    den = sum((t - mt) ** 2 for t in ts)
    return sum((t - mt) * (r - mr) for t, r in zip(ts, rs, strict=True)) / den if den else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0, help="simulated hours (default 1)")
    parser.add_argument("--record-every", type=int, default=10)
    parser.add_argument("--sample", type=float, default=60.0,
                        help="simulated seconds between memory samples")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    if not SSP.exists():
        sys.exit(f"{SSP} missing: run `make fmus` first")
    with tempfile.TemporaryDirectory(prefix="bench-soak-") as work:
        tmp, out = Path(work) / "tmp", Path(work) / "out"
        tmp.mkdir()
        load = os.getloadavg()
        proc = subprocess.run(
            [sys.executable, __file__, "--child", "--hours", str(args.hours), "--record-every",
             str(args.record_every), "--sample", str(args.sample), "--out", str(out)],
            capture_output=True, text=True, env={**os.environ, "TMPDIR": str(tmp)}, cwd=ROOT)
        if proc.returncode != 0:
            sys.exit(f"soak run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        data = json.loads(proc.stdout.strip().splitlines()[-1])
        data["temp_after_exit"] = sorted(os.listdir(tmp))
        data["results_rows"] = max(0, (out / "results.csv").read_text().count("\n") - 1)
        data["load_before"] = load
        data["load_after"] = os.getloadavg()
    samples = data["samples"]
    mib = 1024**2
    first, last = samples[0][1], samples[-1][1]
    peak = max(s[1] for s in samples)
    slope = _slope(samples)
    data["rss_start_mib"], data["rss_end_mib"] = first / mib, last / mib
    data["rss_peak_mib"], data["maxrss_mib"] = peak / mib, data["maxrss_bytes"] / mib
    data["rss_growth_mib_per_sim_hour"] = slope * 3600 / mib
    print(f"soak: {data['stop_time']:g} s simulated in {data['wall_s']:.0f} s wall "
          f"({data['stepping']} stepping; load average {data['load_before'][0]:.1f} before, "
          f"{data['load_after'][0]:.1f} after), {data['steps']} steps")
    print(f"  RSS at start of stepping {first / mib:.1f} MiB, at the end {last / mib:.1f} MiB, "
          f"peak sampled {peak / mib:.1f} MiB, ru_maxrss {data['maxrss_mib']:.1f} MiB")
    print(f"  RSS growth after the first 10 %: {data['rss_growth_mib_per_sim_hour']:+.2f} MiB "
          f"per simulated hour ({len(samples)} samples)")
    print(f"  temporary entries seen during the run: {data['temp_seen']}")
    print(f"  left after the run returned: {data['temp_after_run']}; after the process exited: "
          f"{data['temp_after_exit']}")
    print(f"  results.csv rows: {data['results_rows']} (recorded {data['rows']})")
    if args.json:
        args.json.write_text(json.dumps(data, indent=2))


if __name__ == "__main__":
    main()
