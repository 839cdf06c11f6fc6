"""The thesis studies: commands that run many simulations and write their findings.

* :mod:`~cosim.studies.report` — ``python -m cosim report``: every thesis case, the
  thesis's tables beside ours (docs/report.md). Its cases and runs are
  :mod:`~cosim.studies.report.cases`, the document :mod:`~cosim.studies.report.document`,
  the sections :mod:`~cosim.studies.report.linear` (linear design),
  :mod:`~cosim.studies.report.runs` (co-simulations) and :mod:`~cosim.studies.report.seeds`
  (seed statistics).
* :mod:`~cosim.studies.sweep` — ``python -m cosim sweep``: parameter grids (dask workers);
  :mod:`~cosim.studies.sweep.grid` (grid file, product, overrides),
  :mod:`~cosim.studies.sweep.runner` (dask tasks, one CSV row per run),
  :mod:`~cosim.studies.sweep.table` (CSV cells, statistics over seeds).
* :mod:`~cosim.studies.tune` (+ :mod:`~cosim.studies.tune.report`) — ``python -m cosim tune``:
  controller gains over sea states.
* :mod:`~cosim.studies.size` — ``python -m cosim size``: gyro sizing for a boat.

They use the master (:func:`cosim.run.simulate`), the run figures (:mod:`cosim.studies.summary`) and
the pure models (:mod:`gyrostab`); nothing in the master imports them.

The run figures of ``python -m cosim run`` from Python: :func:`summarize` (``result``,
``baseline=`` the same run with ``params={"controller.mode": "off"}``, ``window=(t0, t1)``)
and :func:`format_summary` (the CLI's table), re-exported here from
:mod:`cosim.studies.summary`.
:mod:`~cosim.studies.run_errors` gives the one-line text of a failed run and
:mod:`~cosim.studies.dask_client` the dask client of ``sweep`` and ``tune``. A study that
runs the FMUs takes ``--ssp`` or, from the command line, its ``default_ssp`` (the project's
system, found or built through the builder: the studies never import the builder or the
command line); :func:`system_to_run` picks between them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from .summary import format_summary, summarize

__all__ = ["format_summary", "summarize", "DefaultSystem", "system_to_run"]

#: How a study command finds the project's system when given no ``--ssp``: the command line
#: passes its gate to the builder (:func:`cosim.cli.default_system.ensure_default_system`).
DefaultSystem = Callable[[], Path]


def system_to_run(ssp: str | Path | None, default_ssp: DefaultSystem | None) -> Path:
    """The SSP a study runs: ``ssp`` when given, else ``default_ssp()``.

    Raises
    ------
    cosim.errors.UsageError
        Neither is there (a study called without the command line and without ``--ssp``).
    """
    from ..errors import UsageError

    if ssp is not None:
        return Path(ssp)
    if default_ssp is None:
        raise UsageError("--ssp SSP is required here (python -m cosim finds or builds the "
                         "project's own)")
    return Path(default_ssp())
