"""A file that kills its worker process stays with that file: a real death, not an exception.

The hog is a valid GLB carrying 250 MB of unused binary data; extract reads the file
whole, so a worker limited to 350 MB is killed by its nanny while it holds it. The
partition is retried, split into one task per file, and the hog alone is reported as
``worker_crashed``; every other file is built as usual, byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
from dask import config as dask_config

import schemas
from animehair.build import build
from pipeline.formats.glb import GlbWriter
from pipeline.run.layout import shard_files
from stages.synthesize import synthesize
from tests.conftest import small_params

HOG_BYTES = 250 * 2**20


def _hog(path):
    w = GlbWriter()
    pos = w.add_accessor(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), "VEC3")
    idx = w.add_accessor(np.array([[0], [1], [2]], np.uint32), "SCALAR")
    w.add_view(bytes(HOG_BYTES))  # an unused buffer view: only its size matters
    doc = {
        "asset": {"version": "2.0"},
        "materials": [{"name": "Hair"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": pos}, "indices": idx}]}],
        "nodes": [{"name": "Hair", "mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    path.write_bytes(w.finish(doc))


def _digests(out):
    files = [*shard_files(out)]
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def test_a_worker_killed_by_a_file_costs_only_that_file(tmp_path):
    params = small_params(n=6, seed=2).replace(extract={"partition_size": 4})
    corpus = tmp_path / "corpus"
    synthesize(corpus, params.synthesize)
    for truth in corpus.glob("*.truth.json"):
        truth.unlink()
    alone = tmp_path / "good"
    shutil.copytree(corpus, alone)
    _hog(corpus / "vroid_00002_hog.vrm")  # sorts into the first partition

    reference = build(alone, tmp_path / "ref", params)  # in this process, no hog
    dask = params.replace(execution={"workers": 2, "memory_limit": "350MB"})
    # a nanny samples its worker's memory every 100 ms by default: alone in its task, the
    # hog can be read and dropped between two samples, and the worker then lives
    with dask_config.set({"distributed.worker.memory.monitor-interval": "5ms"}):
        metrics = build(corpus, tmp_path / "out", dask)

    rows = schemas.read_table(tmp_path / "out" / "report.parquet", schemas.REPORT_SCHEMA)
    by_source = {r["source"]: r for r in rows.to_pylist()}
    hog = by_source.pop("vroid_00002_hog.vrm")
    assert hog["reason"] == "worker_crashed" and hog["stage"] == "extract..parameterize"
    assert "KilledWorker" in hog["message"]
    assert metrics["reasons"]["worker_crashed"] == 1
    assert metrics["inputs"] == reference["inputs"] + 1
    ref_rows = schemas.read_table(tmp_path / "ref" / "report.parquet", schemas.REPORT_SCHEMA)
    assert by_source == {r["source"]: r for r in ref_rows.to_pylist()}
    assert _digests(tmp_path / "out") == _digests(tmp_path / "ref")
    assert (
        json.loads((tmp_path / "out" / "metrics.json").read_text())["accepted"]
        == (reference["accepted"])
    )
