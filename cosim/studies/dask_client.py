"""The dask client of the studies that fan out over workers (``sweep``, ``tune``).

The ``LocalCluster`` it starts is the command's own:

* its workers are single-threaded processes whose BLAS is single-threaded too
  (:data:`WORKER_ENVIRON`, set before each worker process starts): the workers are the
  parallelism, and a vectorised task's matrix products spinning up threads on cores the
  other workers use would only slow both down;
* its worker processes start with SIGINT, SIGTERM and SIGHUP blocked
  (:func:`cosim.interrupt.children_immune`): a Ctrl-C to the process group reaches only the
  command, which stops them by closing the cluster (they are killed if they do not close);
* their temporary files (dask's scratch space and ``$TMPDIR``: FMU copies, spill files) lie
  in one directory of the command's (:func:`cosim.ssp.archive.temp_dir`), removed when the
  client closes and swept if the command is killed;
* they reuse the command's unpacked SSP and FMUs (:func:`cosim.ssp.archive.adopt_unpacked`),
  so the unpack limit bounds the command's total;
* the dashboard is off unless asked for, and then it listens on 127.0.0.1 only (it has no
  authentication); the scheduler listens on 127.0.0.1 as well.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from typing import Any

from ..errors import UsageError

__all__ = ["dask_client", "local_address", "WORKER_ENVIRON"]

#: Environment every LocalCluster worker process starts with (numpy sees it when it is first
#: imported there). Set in this process while the cluster starts: dask's
#: ``distributed.nanny.pre-spawn-environ`` gives way to a value the environment already has.
WORKER_ENVIRON = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Seconds to wait for a ``--scheduler`` before refusing it.
CONNECT_TIMEOUT = 20.0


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


def local_address(address: str | None) -> str | None:
    """A dashboard address bound to 127.0.0.1: ``":0"`` -> ``"127.0.0.1:0"``; an address that
    names a host keeps it only if it is a loopback one."""
    if address is None:
        return None
    host, _, port = address.rpartition(":")
    if host not in ("127.0.0.1", "localhost", "[::1]"):
        host = "127.0.0.1"
    return f"{host}:{port or '0'}"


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
        The LocalCluster's dashboard, always on 127.0.0.1 (None: no dashboard).

    Raises
    ------
    UsageError
        ``scheduler`` cannot be reached within :data:`CONNECT_TIMEOUT` seconds.
    """
    import dask.config
    from distributed import Client, LocalCluster

    from ..interrupt import children_immune
    from ..ssp.archive import remove_temp_dir, shared_unpacked, temp_dir
    from .dask_worker_setup import AdoptUnpacked

    cluster = None
    scratch = None
    settings = contextlib.ExitStack()
    try:
        if scheduler is None:
            scratch = temp_dir("dask")
            # the scheduler's and the workers' scratch space ("dask-scratch-space") in it
            settings.enter_context(dask.config.set({"temporary-directory": str(scratch)}))
            environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}),
                       **WORKER_ENVIRON}
            # the workers are spawned inside LocalCluster()
            with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}), \
                    _environ(WORKER_ENVIRON), children_immune(), warnings.catch_warnings():
                # the scheduler's HTTP server takes another port when 8787 is in use (another
                # cluster on the machine) and says so in a 4-line UserWarning on stderr
                warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
                cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    dashboard_address=local_address(dashboard_address), silence_logs=40,
                    local_directory=str(scratch), env={"TMPDIR": str(scratch)})
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f"--scheduler {scheduler}: cannot connect "
                                 f"({' '.join(str(exc).split()) or type(exc).__name__})"
                                 ) from None
        try:
            with contextlib.suppress(Exception):  # a worker without the plugin unpacks itself
                client.register_plugin(AdoptUnpacked(shared_unpacked()))
            yield client
        finally:
            client.close()
    finally:
        try:
            if cluster is not None:
                cluster.close()
        finally:
            settings.close()
            if scratch is not None:
                remove_temp_dir(scratch)
