"""A real external Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on
loopback, started with the ordinary CLI. Builds on it equal the in-process build byte for
byte: through ``animehair build --scheduler``, through ``dvc repro`` with
``execution.scheduler`` set, and after one worker is SIGKILLed mid-build.

The workers share this machine's filesystem: they read the inputs and write the parts
at the same paths the client names (see the README on clusters).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from animehair.build import build
from benchmarks.common import copy_project
from pipeline.run.layout import cloud_files, shard_files, stage_parts
from stages.synthesize import synthesize
from tests.conftest import REPO, small_params

BIN = Path(sys.executable).parent


def _env():
    return {**os.environ, "PYTHONPATH": str(REPO), "PATH": f"{BIN}:{os.environ['PATH']}"}


def _wait(predicate, timeout=60.0, what="condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise TimeoutError(what)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    from dask.distributed import Client

    d = tmp_path_factory.mktemp("cluster")
    sched_file = d / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    sched = subprocess.Popen(
        [BIN / "dask", "scheduler", "--scheduler-file", sched_file, "--host", "127.0.0.1",
         "--port", "0", "--no-dashboard"],
        env=_env(), cwd=REPO, **quiet,
    )  # fmt: skip
    _wait(sched_file.exists, what="the scheduler file")
    address = json.loads(sched_file.read_text())["address"]
    workers = [
        subprocess.Popen(
            [
                BIN / "dask",
                "worker",
                address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--name",
                f"w{i}",
                "--memory-limit",
                "2GiB",
            ],
            env=_env(),
            cwd=REPO,
            **quiet,
        )  # fmt: skip
        for i in range(2)
    ]
    with Client(address) as client:
        _wait(lambda: len(client.scheduler_info()["workers"]) == 2, what="two workers")
    yield address, workers
    for p in (*workers, sched):
        p.kill()
        p.wait()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    params = small_params(n=12, seed=4).replace(extract={"partition_size": 2})
    corpus = tmp_path_factory.mktemp("cluster_corpus")
    synthesize(corpus, params.synthesize)
    reference = tmp_path_factory.mktemp("cluster_ref")
    build(corpus, reference, params)
    return corpus, reference, params


def _digests(out: Path) -> dict[str, str]:
    files = [*shard_files(out), out / "report.parquet", *cloud_files(out / "pointclouds")]
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def _cli_build(corpus, out, address, params_file):
    return subprocess.Popen(
        [BIN / "animehair", "--params", params_file, "build", corpus, "--out", out,
         "--scheduler", address],
        env=_env(), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _params_file(tmp_path, params) -> Path:
    import dataclasses

    path = tmp_path / "params.yaml"
    raw = json.loads(json.dumps(dataclasses.asdict(params)))  # tuples as lists
    del raw["input"]
    path.write_text(yaml.safe_dump(raw))
    return path


def test_build_on_the_cluster_equals_the_in_process_build(cluster, inputs, tmp_path):
    address, _ = cluster
    corpus, reference, params = inputs
    proc = _cli_build(corpus, tmp_path / "out", address, _params_file(tmp_path, params))
    assert proc.wait(timeout=600) == 0, proc.stderr.read()
    assert _digests(tmp_path / "out") == _digests(reference)


def test_dvc_repro_on_the_cluster_equals_the_in_process_build(cluster, tmp_path):
    address, _ = cluster
    project = copy_project(tmp_path / "project")
    raw = yaml.safe_load((project / "params.yaml").read_text())
    raw["synthesize"]["n"] = 12
    raw["extract"]["partition_size"] = 3
    raw["execution"]["scheduler"] = address
    (project / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    env = {**_env(), "PYTHONPATH": str(project)}
    for cmd in (["git", "init", "-q"], ["dvc", "repro", "pointclouds"]):
        res = subprocess.run(cmd, cwd=project, env=env, capture_output=True, text=True)
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    from pipeline.run.params import load_params

    p = load_params(project / "params.yaml").replace(execution={"scheduler": None, "workers": -1})
    out = tmp_path / "in_process"
    build(project / "data" / "corpus", out, p)
    dvc_out = project / "data" / "shards"
    got = {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in shard_files(dvc_out)}
    got["report.parquet"] = hashlib.sha256((dvc_out / "report.parquet").read_bytes()).hexdigest()
    for f in cloud_files(project / "data" / "pointclouds"):
        got[f.name] = hashlib.sha256(f.read_bytes()).hexdigest()
    assert got == _digests(out)


def test_a_worker_killed_mid_build_changes_nothing(cluster, inputs, tmp_path):
    address, workers = cluster
    corpus, reference, params = inputs
    out = tmp_path / "out"
    proc = _cli_build(corpus, out, address, _params_file(tmp_path, params))
    parts = out / "work" / "parameterized"
    _wait(lambda: len(stage_parts(parts)) >= 1, timeout=300, what="the first part")
    workers[0].send_signal(signal.SIGKILL)
    workers[0].wait()
    assert proc.wait(timeout=600) == 0, proc.stderr.read()
    assert _digests(out) == _digests(reference)
