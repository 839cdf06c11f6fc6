"""Run a system in CoFmuPy (its own interpreter); the harness ``engines.py cofmupy`` writes the
JSON this reads. Only cofmupy and numpy are imported here: never gyrostab or cosim, so the FMUs
load the gyrostab they carry in ``resources/``::

    python cofmupy_child.py CONFIG.json OUT.npz

CONFIG: ``fmus`` [{id, path, initialization}], ``connections`` [[from, output, to, input]],
``steps``, ``step_size``, ``variables`` ["instance.variable"], ``initial_inputs`` {instance:
{input: value}} (set before the first step: CoFmuPy exchanges nothing at start) and
``delay_from`` (instances whose outgoing links are fed one step late, see engines.py).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


def main(config_path: str, out_path: str) -> int:
    from cofmupy import Coordinator

    cfg = json.loads(open(config_path, encoding="utf-8").read())
    delayed = [c for c in cfg["connections"] if c[0] in cfg["delay_from"]]
    links = [{"source": {"id": a, "variable": b}, "target": [{"id": c, "variable": d}]}
             for a, b, c, d in cfg["connections"] if a not in cfg["delay_from"]]
    coordinator = Coordinator()
    t0 = time.perf_counter()
    coordinator.start(conf_path={"fmus": cfg["fmus"], "connections": links,
                                 "cosim_method": "jacobi", "data_storages": []})
    master = coordinator.master
    t1 = time.perf_counter()
    n, h = int(cfg["steps"]), float(cfg["step_size"])
    values = {v: np.full(n + 1, np.nan) for v in cfg["variables"]}
    inputs: dict = {k: dict(v) for k, v in cfg["initial_inputs"].items()}
    for k in range(n):
        out = master.do_step(h, input_dict=inputs or None, record_outputs=False)
        inputs = {}
        for a, b, c, d in delayed:  # this step's output reaches its input at the next step
            inputs.setdefault(c, {})[d] = list(out[a][b])
        for v in values:
            inst, _, var = v.partition(".")
            values[v][k + 1] = out[inst][var][0]
    t2 = time.perf_counter()
    meta = {"steps": n, "load": t1 - t0, "step": t2 - t1,
            "sequence_order": [list(group) for group in master.sequence_order]}
    np.savez(out_path, meta=json.dumps(meta), **values)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
