"""Run independent tasks in this process, on a Dask LocalCluster, or on a Dask cluster.

Tasks are partitions (a few dozen files or one part file each); every task writes its
own output file and returns only small report rows, so nothing large is gathered.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from contextlib import contextmanager

from tqdm.auto import tqdm

from pipeline.params import ExecutionParams

log = logging.getLogger(__name__)

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: Workers of our own LocalCluster: Dask's default MALLOC_TRIM_THRESHOLD_ of 64 KiB hands
#: every freed array back to the OS, and the geometry stages allocate many medium arrays
#: per hairstyle; measured 1.3x slower per task than in-process. A 256 MiB threshold
#: (bounded, still far under a worker's budget) and no statistical profiler thread.
LOCAL_WORKER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 256 * 2**20,
    "distributed.worker.profile.enabled": False,
}


def resolve_scheduler(execution: ExecutionParams) -> str | None:
    return execution.scheduler or os.environ.get(SCHEDULER_ENV) or None


@contextmanager
def dask_client(execution: ExecutionParams):
    """A client on the configured scheduler, or on a new LocalCluster of single-threaded
    worker processes (one per core unless ``execution.workers`` says otherwise)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise RuntimeError("dask[distributed] is required for parallel stages") from exc
    address = resolve_scheduler(execution)
    if address:
        with Client(address) as client:
            yield client
        return
    import dask

    n = execution.workers or os.cpu_count() or 1
    with (
        dask.config.set(LOCAL_WORKER_CONFIG),
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.WARNING,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def map_tasks(fn: Callable, tasks: Sequence, *, execution: ExecutionParams, desc: str) -> list:
    """``[fn(t) for t in tasks]``, in task order, with a progress bar.

    In this process when ``execution.workers == -1`` (and no scheduler is named) or when
    there is at most one task; otherwise on Dask.
    """
    tasks = list(tasks)
    in_process = execution.workers < 0 and not resolve_scheduler(execution)
    if in_process or len(tasks) <= 1:
        return [fn(t) for t in tqdm(tasks, desc=desc, unit="part", leave=False)]
    from dask.distributed import as_completed

    with dask_client(execution) as client:
        futures = client.map(fn, tasks, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list = [None] * len(tasks)
        for fut in tqdm(
            as_completed(futures), total=len(futures), desc=desc, unit="part", leave=False
        ):
            results[index[fut.key]] = fut.result()
        return results
