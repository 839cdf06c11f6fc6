"""The master's Jacobi equals libcosim's and ecos' on the same SSP (LinearTransformation,
parameter sets, a decimated slave): libcosim shows a slow slave's outputs at the end of its
macro step (our default), ecos at its start (``visibility="start"``)."""

from __future__ import annotations

import pytest

from cosim import simulate

pytestmark = pytest.mark.interop

NAMES = ("x", "v", "F")


def ours(path, **kw):
    r = simulate(path, stop_time=1.0, record=tuple(f"plant.{n}" for n in NAMES), **kw)
    return [r[f"plant.{n}"][-1] for n in NAMES]


def test_same_as_libcosim(plant_pd_dir):
    lc = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = lc.CosimExecution.from_ssp_file(str(plant_pd_dir))  # numWorkerThreads="0" in the SSD
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    ex.simulate_until(int(1e9))
    i = ex.slave_index_from_instance_name("plant")
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
    theirs = obs.last_real_values(i, [refs[n] for n in NAMES])
    # same scheme, same initial exchange: equal up to the order of float operations
    # (measured 1e-15 relative)
    assert ours(plant_pd_dir) == pytest.approx(theirs, rel=1e-12, abs=1e-15)


def test_same_as_ecos_with_start_visibility(plant_pd_dir, ecos_engine):
    ecospy = pytest.importorskip("ecospy")
    ecospy.EcosLib.set_log_level("err")
    with ecospy.EcosSimulation(ssp_path=str(plant_pd_dir), step_size=1e-3) as sim:
        sim.init(parameter_set="initialValues")
        sim.step(1000)
        theirs = [sim.get_real(f"plant::{n}") for n in NAMES]
        sim.terminate()
    mine = ours(plant_pd_dir, visibility="start", parameter_set="initialValues")
    # measured bit-identical; 1e-12 allows a different summation order in a future version
    assert mine == pytest.approx(theirs, rel=1e-12, abs=1e-15)
    # and libcosim's visibility gives a visibly different trajectory (the option matters)
    assert ours(plant_pd_dir, parameter_set="initialValues") != pytest.approx(theirs,
                                                                              rel=1e-6)
