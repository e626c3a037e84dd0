"""The whole path on a generated corpus: shards, report and metrics against the truth."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

import schemas
from animehair.build import build
from pipeline.run.layout import shard_files
from stages.pointclouds import build_pointclouds
from tests.truth import card_errors, load_truths, read_shards

#: control points must match the truth this closely (normalized units)
TRUTH_TOL = 1e-5


def _report(out: Path) -> dict[str, dict]:
    rows = schemas.read_table(out / "report.parquet", schemas.REPORT_SCHEMA).to_pylist()
    return {r["source"]: r for r in rows}


def test_every_file_has_one_report_row(corpus, built):
    report = schemas.read_table(built / "report.parquet", schemas.REPORT_SCHEMA).to_pylist()
    inputs = sorted(p.name for p in corpus.glob("*.vrm"))
    assert sorted(r["source"] for r in report) == inputs
    metrics = json.loads((built / "metrics.json").read_text())
    assert metrics["inputs"] == len(inputs) == metrics["accepted"] + metrics["rejected"]
    assert sum(metrics["reasons"].values()) == metrics["rejected"]


def test_status_and_reason_match_truth(corpus, built):
    truths = load_truths(corpus)
    report = _report(built)
    mismatches = {
        src: (t["status"], t["reason"], report[src]["status"], report[src]["reason"])
        for src, t in truths.items()
        if (t["status"], t["reason"]) != (report[src]["status"], report[src]["reason"])
    }
    assert not mismatches
    # the corpus exercises every reject reason a file's content decides (a worker's death
    # is the run's, tests/pipeline/test_isolation.py; the license gate is off by default,
    # tests/stages/test_provenance.py)
    content = {r.value for r in schemas.Reason} - {schemas.Reason.WORKER_CRASHED, "license"}
    assert {t["reason"] for t in truths.values()} >= content


def test_accepted_cards_match_truth(corpus, built):
    truths = load_truths(corpus)
    shards = read_shards(built)
    accepted = [s for s, t in truths.items() if t["status"] == "accepted"]
    assert sorted(shards) == sorted(accepted)
    for src in accepted:
        err = card_errors(shards[src], truths[src])
        assert err["position"] < TRUTH_TOL, (src, err)
        assert err["width"] < TRUTH_TOL, (src, err)
        assert err["thickness"] < TRUTH_TOL, (src, err)
        assert err["shapes_match"] and err["apex_match"], (src, err)


def test_report_counts_match_truth(corpus, built):
    truths = load_truths(corpus)
    report = _report(built)
    for src, t in truths.items():
        if "recall" not in t or t["reason"] == "duplicate":
            continue
        row = report[src]
        assert row["recall"] == pytest.approx(t["recall"], abs=1e-12), src
        assert row["n_cards_valid"] == t["n_cards_valid"], src
        assert row["n_cards_invalid"] == sum(t["invalid_causes"].values()), src
        for cause, count in t["invalid_causes"].items():
            assert row[f"n_cards_{cause}"] == count, (src, cause)


def test_duplicates_are_reported_and_splits_do_not_leak(corpus, built):
    truths = load_truths(corpus)
    report = _report(built)
    dups = [s for s, t in truths.items() if t["reason"] == "duplicate"]
    assert dups
    for src in dups:
        assert truths[src]["duplicate_of"] in report[src]["message"]
    shards = read_shards(built)
    assert len({h.ident.hairstyle_id for h in shards.values()}) == len(shards)


def test_shards_read_back_with_dataset_and_pandas(built, params):
    dataset = ds.dataset(built / "shards", format="parquet")
    schemas.validate(dataset.schema, schemas.HAIRSTYLE_SCHEMA, where=str(built / "shards"))
    df = dataset.to_table().to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert (df["n_points"] == df["x"].map(len)).all()
    assert (df["n_cards"] == df["card_length"].map(len)).all()
    assert (df["card_length"].map(sum) == df["n_points"]).all()
    assert set(df["split"]) <= {"train", "val", "test"}
    assert (df["split"] == "test").sum() == min(params.shards.test_size, len(df))
    meta = dataset.schema.metadata
    assert meta[schemas.META_SCHEMA_VERSION] == schemas.SCHEMA_VERSION.encode()
    assert meta[schemas.META_PARAMS_HASH] == params.hash().encode()


def test_pointclouds(built, params):
    files = sorted((built / "pointclouds").glob("*.parquet"))
    assert files
    table = schemas.read_table(files[0], schemas.POINTCLOUD_SCHEMA)
    pts = np.asarray(table.column("points")[0].as_py()).reshape(-1, 3)
    nrm = np.asarray(table.column("normals")[0].as_py()).reshape(-1, 3)
    assert pts.shape == (params.pointclouds.n_points, 3)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-4)
    shard_ids = set(
        ds.dataset(built / "shards").to_table(columns=["hairstyle_id"]).column(0).to_pylist()
    )
    assert set(table.column("hairstyle_id").to_pylist()) <= shard_ids


def test_clouds_sampled_during_the_shards_pass_equal_the_pointclouds_stage(
    corpus, params, tmp_path
):
    """``build`` samples each row group's clouds as the shards pass writes it; the DVC
    stage reads the finished shards. Same files, with several shards per split and
    several row groups per shard, so that every file's shard index and group index count."""
    p = params.replace(
        shards={"hairstyles_per_shard": 5, "row_group_size": 2}, pointclouds={"n_points": 300}
    )
    out = tmp_path / "out"
    build(corpus, out, p, pointclouds=True)
    again = tmp_path / "again"
    build_pointclouds(out, again, p)

    def digests(folder: Path) -> dict[str, str]:
        return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in folder.iterdir()}

    groups = sum(pq.ParquetFile(f).num_row_groups for f in shard_files(out))
    assert len(shard_files(out)) > 3 and groups > len(shard_files(out))
    assert digests(out / "pointclouds") == digests(again)
    assert len(digests(again)) == groups  # one file per row group, nothing left pending


def _hashes(out: Path) -> dict[str, str]:
    files = [
        *sorted((out / "shards").glob("*.parquet")),
        out / "report.parquet",
        *sorted((out / "pointclouds").glob("*.parquet")),
    ]
    return {
        f.relative_to(out).as_posix(): hashlib.sha256(f.read_bytes()).hexdigest() for f in files
    }


def test_two_builds_are_byte_identical(corpus, built, params, tmp_path):
    again = tmp_path / "again"
    build(corpus, again, params)
    assert _hashes(again) == _hashes(built)


def test_dask_local_cluster_gives_identical_shards(corpus, built, params, tmp_path):
    dask_params = params.replace(execution={"workers": 2})
    out = tmp_path / "dask"
    build(corpus, out, dask_params)
    assert _hashes(out) == _hashes(built)


def test_copied_and_retextured_files_are_duplicates(corpus, params, tmp_path):
    truths = load_truths(corpus)
    src = next(s for s, t in truths.items() if t["status"] == "accepted")
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(corpus / src, folder / "a_original.vrm")
    shutil.copy(corpus / src, folder / "b_copy.vrm")
    from stages.synthesize.vrm import retexture

    (folder / "c_recoloured.vrm").write_bytes(retexture((corpus / src).read_bytes(), seed=(1, 2)))
    out = tmp_path / "out"
    build(folder, out, params, pointclouds=False)
    report = _report(out)
    assert report["a_original.vrm"]["status"] == "accepted"
    for name in ("b_copy.vrm", "c_recoloured.vrm"):
        assert report[name]["reason"] == "duplicate"
        assert "a_original.vrm" in report[name]["message"]
    assert len(read_shards(out)) == 1
