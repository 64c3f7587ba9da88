"""Run independent tasks (a sweep, many recordings) through Dask.

Local processes by default (a ``distributed.LocalCluster``), or any Dask scheduler by address.
Tasks must be pure functions of their arguments (seeded simulations, file paths), so the results
are identical whichever workers run them; they come back in task order.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from typing import Any

from .errors import UsageError
from .progress import Progress

__all__ = ["run_tasks"]


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[Any],
    scheduler: str | None = None,
    workers: int | None = None,
    serial: bool = False,
    progress: Progress | None = None,
) -> list[Any]:
    """``[fn(task) for task in tasks]``, computed on a Dask cluster.

    Parameters
    ----------
    fn : callable
        A picklable (module-level) function of one task.
    tasks : sequence
        Its arguments.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``). Default: a local cluster of
        worker processes, started and stopped here.
    workers : int, optional
        Local worker processes (default: one per core), one thread each (the estimators are
        single-threaded Python, and threads would share the GIL).
    serial : bool
        Run in this process instead (debugging, or where no cluster is wanted).
    progress : Progress, optional
        Told of each task as it finishes (:mod:`~pcc_estimation.progress`), in any order.

    Returns
    -------
    list
        Results in task order.
    """
    with progress or contextlib.nullcontext():
        if serial:
            return [fn(t) for t in (progress.wrap(tasks) if progress else tasks)]
        return _on_dask(fn, tasks, scheduler, workers, progress)


def _on_dask(fn, tasks, scheduler, workers, progress) -> list[Any]:
    """:func:`run_tasks` on a Dask scheduler (or a local cluster started here)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise UsageError(
            "Dask is not installed: pip install 'pcc-estimation[dask]' (or use serial=True)"
        ) from e
    if scheduler is not None:
        with Client(scheduler) as client:
            return _gather(client, fn, tasks, progress)
    import os

    n = workers or max(1, os.cpu_count() or 1)
    with (
        LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        return _gather(client, fn, tasks, progress)


def _gather(client, fn, tasks, progress) -> list[Any]:
    """The results of ``fn`` on every task, in task order, counting them as they finish."""
    # The tasks go to the workers as data (scatter), not inside the task graph: a long
    # recording's chunks are tens of MB, which Dask warns of and ships slower in the graph.
    futures = client.map(fn, client.scatter(list(tasks)), pure=False)
    if progress is not None:
        from distributed import as_completed

        for _ in as_completed(futures):
            progress.update()
    return client.gather(futures)
