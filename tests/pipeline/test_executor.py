"""One Dask cluster per build, its workers warmed before the first task."""

from __future__ import annotations

import dataclasses
import hashlib
import sys

import dask.distributed

from pipeline import executor
from pipeline.build import build, warm_worker
from pipeline.layout import cloud_files, shard_files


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
