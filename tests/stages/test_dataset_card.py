"""DATASET.md beside the shards, and the shards as other tools read them: the Hugging Face
``datasets`` library (by the card's own ``configs``) and DuckDB."""

from __future__ import annotations

import json

import yaml

import schemas
from pipeline.dataset.dataset_card import CARD_FILE, HF_SPLITS


def _front_matter(card: str) -> dict:
    assert card.startswith("---\n")
    return yaml.safe_load(card.split("---\n")[1])


def test_the_card_says_what_the_dataset_is(built):
    card = (built / CARD_FILE).read_text()
    front = _front_matter(card)
    metrics = json.loads((built / "metrics.json").read_text())
    assert front["size_categories"] == ["n<1K"] and front["task_categories"]
    assert front["license"] == "other"  # the generated corpus mixes licenses
    files = {f["split"]: f["path"] for f in front["configs"][0]["data_files"]}
    assert set(files) == {HF_SPLITS[s] for s in ("train", "val", "test")}
    for name in schemas.HAIRSTYLE_SCHEMA.names:
        assert f"| `{name}` |" in card, name
    for reason, n in metrics["reasons"].items():
        if n:
            assert f"| {reason} | {n} |" in card
    assert f"| train | {metrics['shards']['train']} |" in card
    assert "params hash `" in card and "schema version" in card
    rows = schemas.read_table(built / "report.parquet", schemas.REPORT_SCHEMA).to_pylist()
    credited = [r for r in rows if r["status"] == "accepted" and r["credit_required"]]
    for r in credited:
        assert f"`{r['source']}`" in card.split("## Attribution")[1]
    assert len(card.split("## Attribution")[1].strip().splitlines()) == len(credited) or not (
        credited
    )


def test_hugging_face_datasets_loads_the_splits(built, tmp_path, monkeypatch):
    import datasets  # a dev dependency (pyproject), installed by make test

    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    front = _front_matter((built / CARD_FILE).read_text())
    files = {f["split"]: str(built / f["path"]) for f in front["configs"][0]["data_files"]}
    ds = datasets.load_dataset("parquet", data_files=files, cache_dir=str(tmp_path / "hf"))
    metrics = json.loads((built / "metrics.json").read_text())
    for split, hf in HF_SPLITS.items():
        assert ds[hf].num_rows == metrics["shards"][split], split
    row = ds["train"][0]
    assert len(row["x"]) == row["n_points"] == sum(row["card_length"])
    assert set(ds["test"]["split"]) == {"test"}


def test_duckdb_reads_the_shards(built):
    import duckdb  # a dev dependency

    got = dict(
        duckdb.sql(
            f"select split, count(*) from read_parquet('{built}/shards/*.parquet') group by split"
        ).fetchall()
    )
    metrics = json.loads((built / "metrics.json").read_text())
    assert got == {s: metrics["shards"][s] for s in ("train", "val", "test")}
    ((n_points,),) = duckdb.sql(
        f"select sum(len(x)) from read_parquet('{built}/shards/*.parquet')"
    ).fetchall()
    assert n_points == metrics["shards"]["control_points"]
