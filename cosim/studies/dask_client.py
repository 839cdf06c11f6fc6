"""The dask client of the studies that fan out over workers (``sweep``, ``tune``)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

__all__ = ["dask_client"]


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None = None, *,
                dashboard_address: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``, closed on exit with the cluster it started.

    Parameters
    ----------
    workers : int
        Single-threaded worker processes of the ``LocalCluster`` started when ``scheduler``
        is None.
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``) to use instead.
    dashboard_address : str, optional
        The LocalCluster's dashboard (None: no dashboard).
    """
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard_address, silence_logs=40)
    client = Client(cluster if cluster is not None else scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
