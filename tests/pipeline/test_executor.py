"""One Dask cluster per build, its workers warmed before the first task."""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import time

import dask.distributed

from animehair.build import build, warm_worker
from pipeline.run import executor
from pipeline.run.layout import cloud_files, shard_files


def _stage_modules_loaded() -> bool:
    return all(m in sys.modules for m in ("stages.extract", "stages.units", "stages.pointclouds"))


def _digests(out) -> dict[str, str]:
    files = [*shard_files(out), out / "report.parquet", *cloud_files(out / "pointclouds")]
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def test_shared_cluster_names_one_scheduler_and_warms_its_workers(params):
    one = dataclasses.replace(params.execution, workers=1)
    with executor.shared_cluster(one, warm=warm_worker) as execution:
        assert execution.scheduler and execution.workers == 1
        with dask.distributed.Client(execution.scheduler) as client:
            # warm_worker's doing: a fresh worker process has imported none of them
            assert all(client.run(_stage_modules_loaded).values())
    # in this process: nothing is started, the execution comes back as it was
    with executor.shared_cluster(params.execution, warm=warm_worker) as execution:
        assert execution == params.execution


def test_a_build_starts_one_cluster_for_all_its_stages(
    corpus, built, params, tmp_path, monkeypatch
):
    started = []

    class Counted(dask.distributed.LocalCluster):
        def __init__(self, *args, **kwargs):
            started.append(kwargs.get("n_workers"))
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(dask.distributed, "LocalCluster", Counted)
    p = dataclasses.replace(params, execution=dataclasses.replace(params.execution, workers=1))
    build(corpus, tmp_path / "out", p)
    # the chain's parts and the point clouds ran on the one cluster
    assert started == [1]
    assert _digests(tmp_path / "out") == _digests(built)


def _started(task: int) -> tuple[int, int]:
    return task, time.monotonic_ns()


def test_costliest_tasks_start_first_and_results_stay_in_task_order(params):
    one = dataclasses.replace(params.execution, workers=1)
    cost = [3.0, 9.0, 1.0, 9.0, 5.0]
    with executor.shared_cluster(one) as execution:
        results = executor.map_tasks(
            _started, range(len(cost)), execution=execution, desc="t", cost=cost
        )
    assert [task for task, _ in results] == list(range(len(cost)))
    # one single-threaded worker runs them one at a time, the costliest first (ties in
    # task order)
    started = sorted(range(len(cost)), key=lambda i: results[i][1])
    assert started == [1, 3, 4, 0, 2]


def test_a_task_stream_gives_its_results_in_submission_order(params):
    one = dataclasses.replace(params.execution, workers=1)
    for execution in (params.execution, one):  # in this process, on a cluster
        with executor.shared_cluster(execution) as ex:
            with executor.task_stream(_started, execution=ex, desc="t") as stream:
                for t in (4, 2, 7):
                    stream.submit(t)
        assert [task for task, _ in stream.results] == [4, 2, 7]


def _slow(task: int) -> int:
    time.sleep(0.2)
    return task


def test_a_task_stream_holds_few_tasks_however_many_are_submitted(params):
    """The driver may write row groups faster than the workers sample them: past
    ``STREAM_DEPTH`` tasks per worker, a submit waits for one to finish."""
    one = dataclasses.replace(params.execution, workers=1)
    with executor.shared_cluster(one) as ex:
        with executor.task_stream(_slow, execution=ex, desc="t") as stream:
            t0 = time.monotonic()
            for t in range(5):
                stream.submit(t)
                assert len(stream.pending) <= executor.STREAM_DEPTH
            waited = time.monotonic() - t0
    assert stream.results == list(range(5))
    # the 3rd to 5th submits each waited for one more task of 0.2 s to end
    assert waited >= 3 * 0.2 * 0.9
