"""What a dask worker of a study does when it starts: reuse the command's unpacked archives.

A separate module from :mod:`cosim.studies.dask_client` because a worker plugin must subclass
``distributed.WorkerPlugin`` (imported here at module level, so only where a cluster runs).
"""

from __future__ import annotations

from typing import Any

from distributed import WorkerPlugin

__all__ = ["AdoptUnpacked"]


class AdoptUnpacked(WorkerPlugin):
    """The worker process reuses the command's unpacked SSP and FMUs
    (:func:`cosim.ssp.archive.adopt_unpacked`): the unpack limit then bounds the command."""

    name = "cosim-adopt-unpacked"

    def __init__(self, shared: dict[str, Any]) -> None:
        self.shared = shared

    def setup(self, worker: Any) -> None:
        from ..ssp.archive import adopt_unpacked

        adopt_unpacked(self.shared)
