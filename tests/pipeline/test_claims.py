"""Exact duplicates skip the chain after extract, and timing never changes the result."""

from __future__ import annotations

import hashlib
import shutil

import pytest

import schemas
from animehair.build import chain
from pipeline.dataset.records import Rejected, placeholder_identity
from pipeline.run import runner
from pipeline.run.claims import Claims
from pipeline.run.io import read_report
from pipeline.run.layout import claims_dir, stage_parts
from pipeline.run.runner import run_files
from schemas import Reason
from tests.conftest import small_params
from tests.truth import load_truths


def _template(source: str) -> Rejected:
    return Rejected(placeholder_identity(source, f"{len(source):064x}"), Reason.DUPLICATE, "x", "")


def test_the_first_source_always_goes_on_and_a_late_claimant_is_resolved(tmp_path):
    (tmp_path / "claims").mkdir()  # the run makes it before its tasks start

    def claim(key, source, out):
        return Claims(tmp_path / "claims", out=out).claim(key, _template(source))

    # b claims first (its worker got there first): it goes on, then a does too
    assert claim("k", "b.vrm", "part-1")
    assert claim("k", "a.vrm", "part-0")
    assert not claim("k", "c.vrm", "part-2")  # a and b are earlier
    assert claim("other", "c.vrm", "part-2")
    rows, late = Claims(tmp_path / "claims").resolve()
    assert sorted(r["source"] for r in rows) == ["b.vrm", "c.vrm"]
    assert all(r["reason"] == Reason.DUPLICATE and "a.vrm" in r["message"] for r in rows)
    assert late == {"part-1": {"b.vrm"}}  # c stopped; b went on and must be taken out


def _digests(folder):
    files = [*stage_parts(folder), folder / "report.parquet"]
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


@pytest.fixture
def copies(corpus, tmp_path):
    """Three accepted characters and two byte copies of each, in other partitions."""
    truths = load_truths(corpus)
    accepted = sorted(s for s, t in truths.items() if t["status"] == "accepted")[:3]
    folder = tmp_path / "in"
    folder.mkdir()
    for i, src in enumerate(accepted):
        for copy in ("a", "m", "z"):
            shutil.copy(corpus / src, folder / f"{copy}_{i}.vrm")
    return folder


@pytest.mark.parametrize("order", ["sorted", "reversed"])
def test_copies_skip_the_chain_and_the_parts_do_not_depend_on_timing(
    copies, params, tmp_path, monkeypatch, order
):
    """In reverse task order every later copy claims first and goes on; the run must still
    give the parts and report of the sorted order."""
    p = params.replace(input={"dir": str(copies)}, extract={"partition_size": 2})

    def in_order(fn, tasks, **_):
        tasks = list(tasks)
        seq = tasks if order == "sorted" else tasks[::-1]
        out = {id(t): fn(t) for t in seq}
        return [out[id(t)] for t in tasks]

    ref = run_files(p, tmp_path / "ref", chain())
    monkeypatch.setattr(runner, "map_tasks", in_order)
    out = run_files(p, tmp_path / "out", chain())
    assert _digests(out) == _digests(ref)
    assert not claims_dir(out).exists()
    report = {r["source"]: r for r in read_report(out)}
    dups = {s for s in report if not s.startswith("a_")}
    assert set(report) == dups  # only the copies are rejected
    for src in dups:
        row = report[src]
        assert (row["reason"], row["stage"]) == (Reason.DUPLICATE, "extract")
        assert f"a_{src.split('_')[1]}" in row["message"]
    kept = [
        s
        for part in stage_parts(out)
        for s in schemas.read_table(part, schemas.PARAMETERIZED_SCHEMA).column("source").to_pylist()
    ]
    assert kept == ["a_0.vrm", "a_1.vrm", "a_2.vrm"]
    assert all(r["n_cards_valid"] is None for r in report.values())  # never measured


@pytest.mark.parametrize("order", ["sorted", "reversed"])
def test_a_late_claimant_rejected_further_down_has_one_row(
    copies, params, tmp_path, monkeypatch, order
):
    """A later copy that claims first goes on; when a later stage rejects it (here the
    recall gate, which every file fails), its own row must give way to its duplicate row:
    one report row per file, whichever order the tasks ran in."""
    p = params.replace(
        input={"dir": str(copies)}, extract={"partition_size": 2}, gates={"min_recall": 1.01}
    )

    def in_order(fn, tasks, **_):
        tasks = list(tasks)
        seq = tasks if order == "sorted" else tasks[::-1]
        out = {id(t): fn(t) for t in seq}
        return [out[id(t)] for t in tasks]

    monkeypatch.setattr(runner, "map_tasks", in_order)
    out = run_files(p, tmp_path / "out", chain())
    rows = read_report(out)
    sources = [r["source"] for r in rows]
    assert sorted(sources) == sorted(f.name for f in copies.iterdir())  # one row each
    for r in rows:
        expected = Reason.LOW_RECALL if r["source"].startswith("a_") else Reason.DUPLICATE
        assert r["reason"] == expected, r


def test_a_task_given_up_for_dead_cannot_change_a_run_late(tmp_path):
    """A worker the scheduler declared dead may still finish its task: its whole part is
    not read beside the sub-parts that replaced it, and once the run's folder is gone it
    writes nothing back (no claim, no part)."""
    parts = tmp_path / "stage" / "parts"
    parts.mkdir(parents=True)
    for name in (
        "part-00000.parquet",
        "part-00000-00000.parquet",
        "part-00000-00001.parquet",
        "part-00001.parquet",
    ):
        (parts / name).touch()
    assert [p.name for p in stage_parts(tmp_path / "stage")] == [
        "part-00000-00000.parquet",
        "part-00000-00001.parquet",
        "part-00001.parquet",
    ]
    gone = tmp_path / "gone"
    with pytest.raises(FileNotFoundError):
        Claims(claims_dir(gone), out="x").claim("k", _template("a.vrm"))
    late = runner.FileTask(
        str(tmp_path),
        (),
        str(gone / "parts" / "part-00000.parquet"),
        small_params(),
        chain(),
        str(claims_dir(gone)),
    )
    assert runner.file_part(late) == []
    assert not gone.exists()
