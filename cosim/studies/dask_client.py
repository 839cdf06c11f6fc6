"""The dask client of the studies that fan out over workers (``sweep``, ``tune``).

The workers of the ``LocalCluster`` it starts are single-threaded processes whose BLAS is
single-threaded too (:data:`WORKER_ENVIRON`, set before each worker process starts): the
workers are the parallelism, and a vectorised task's matrix products spinning up threads on
cores the other workers use would only slow both down.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

__all__ = ["dask_client", "WORKER_ENVIRON"]

#: Environment every LocalCluster worker process starts with (numpy sees it when it is first
#: imported there). Set in this process while the cluster starts: dask's
#: ``distributed.nanny.pre-spawn-environ`` gives way to a value the environment already has.
WORKER_ENVIRON = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` updated with ``values`` inside the block, as it was after it."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in before.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None = None, *,
                dashboard_address: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``, closed on exit with the cluster it started.

    Parameters
    ----------
    workers : int
        Single-threaded worker processes (BLAS single-threaded: :data:`WORKER_ENVIRON`) of
        the ``LocalCluster`` started when ``scheduler`` is None.
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``) to use instead.
    dashboard_address : str, optional
        The LocalCluster's dashboard (None: no dashboard).
    """
    import dask.config
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}),
                   **WORKER_ENVIRON}
        with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}), \
                _environ(WORKER_ENVIRON):  # the workers are spawned inside LocalCluster()
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=dashboard_address, silence_logs=40)
    client = Client(cluster if cluster is not None else scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
