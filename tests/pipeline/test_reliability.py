"""Atomic writes: a stage killed with SIGKILL and run again gives correct outputs."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time

import yaml

import schemas
from pipeline.run.layout import stage_parts
from tests.conftest import REPO


def _params(tmp_path, corpus, out):
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["input"]["dir"] = str(corpus)
    params["extract"]["out"] = str(out)
    params["extract"]["partition_size"] = 1  # many small parts: the kill lands mid-run
    params["execution"]["workers"] = -1
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))


def _digests(out):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in stage_parts(out)}


def _run_stage(cwd):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-m", "stages.extract"],
        cwd=cwd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def test_sigkill_mid_stage_then_rerun(tmp_path, corpus):
    ref_dir, out = tmp_path / "ref", tmp_path / "out"
    ref_dir.mkdir()
    _params(ref_dir, corpus, ref_dir / "extract")
    assert _run_stage(ref_dir).wait(timeout=300) == 0
    reference = _digests(ref_dir / "extract")

    work = tmp_path / "work"
    work.mkdir()
    _params(work, corpus, out)
    proc = _run_stage(work)
    deadline = time.time() + 120
    while time.time() < deadline and len(stage_parts(out)) < 3:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    parts = stage_parts(out)
    assert 3 <= len(parts) < len(reference), "the kill should land mid-run"
    for p in parts:  # whatever is under a final name is complete
        schemas.read_table(p, schemas.HAIR_MESH_SCHEMA)
    assert not (out / "report.parquet").exists()

    assert _run_stage(work).wait(timeout=300) == 0
    assert _digests(out) == reference
    assert (out / "report.parquet").read_bytes() == (
        ref_dir / "extract" / "report.parquet"
    ).read_bytes()
