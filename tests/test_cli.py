"""The `animehair` command line on real artifacts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import trimesh

from animehair.cli import main
from pipeline.run.io import read_report
from pipeline.run.layout import stage_parts

BIN = Path(sys.executable).parent


def test_synth_then_extract_accounts_for_every_file(tmp_path):
    corpus, extracted = tmp_path / "corpus", tmp_path / "extracted"
    res = subprocess.run(
        [BIN / "animehair", "synth", "--out", corpus, "--n", "20", "--seed", "1"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    # plain words: counts by kind, no enum reprs
    assert "wrote 20 characters" in res.stdout and "<" not in res.stdout, res.stdout
    assert main(["extract", str(corpus), "--out", str(extracted), "--workers", "-1"]) == 0
    n_meshes = sum(pq.ParquetFile(p).metadata.num_rows for p in stage_parts(extracted))
    assert n_meshes + len(read_report(extracted)) == len(list(corpus.glob("*.vrm"))) == 20


def test_help_lists_every_subcommand():
    res = subprocess.run([BIN / "animehair", "--help"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    for name in ("synth", "extract", "build", "mesh", "stats", "report", "train", "sample"):
        assert f"    {name} " in res.stdout, res.stdout
    assert "    evaluate" in res.stdout, res.stdout
    for name in ("train", "sample", "evaluate"):  # their own parsers answer --help
        sub = subprocess.run([BIN / "animehair", name, "--help"], capture_output=True, text=True)
        assert sub.returncode == 0 and f"animehair {name}" in sub.stdout, sub.stdout + sub.stderr


def test_mesh_exports_reload(built, tmp_path):
    hid = pq.read_table(
        next((built / "shards").glob("*.parquet")), columns=["hairstyle_id"]
    ).column(0)[0]
    n_cards = pq.read_table(next((built / "shards").glob("*.parquet")), columns=["n_cards"]).column(
        0
    )[0]
    for suffix in ("glb", "obj", "ply"):
        out = tmp_path / f"h.{suffix}"
        assert main(["mesh", str(built / "shards"), "--id", str(hid), "--out", str(out)]) == 0
        loaded = trimesh.load(out, force="scene" if suffix == "glb" else None)
        if suffix == "glb":
            assert len(loaded.geometry) == n_cards.as_py()  # one node per card
        else:
            assert len(loaded.vertices) > 0
    tri = tmp_path / "tri.glb"
    assert main(["mesh", str(built), "--id", str(hid), "--out", str(tri), "--triangles"]) == 0
    assert len(trimesh.load(tri, force="scene").geometry) == n_cards.as_py()


def test_stats_prints_and_plots(built, tmp_path, capsys):
    assert main(["stats", str(built / "shards"), "--plots", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "hairstyles:" in out and "hair length:" in out and "accepted" in out
    png = tmp_path / "histograms.png"
    assert png.read_bytes()[:4] == b"\x89PNG"
    counts = np.loadtxt(tmp_path / "hist_cards.csv", delimiter=",", skiprows=1)
    n = sum(pq.read_metadata(f).num_rows for f in (built / "shards").glob("*.parquet"))
    assert counts[:, 1].sum() == n


def test_truncated_shard_is_named_on_read(built, tmp_path):
    import shutil

    import pytest

    from schemas import SchemaError

    bad = tmp_path / "shards"
    shutil.copytree(built / "shards", bad)
    shard = next(bad.glob("*.parquet"))
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    with pytest.raises(SchemaError, match=shard.name):
        main(["stats", str(bad)])
