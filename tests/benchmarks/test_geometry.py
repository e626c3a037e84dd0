"""The per-stage benchmark runs end to end and prints its tables and baselines."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REAL_VROID = ROOT.parent / "shared" / "real-vroid"


@pytest.mark.skipif(not REAL_VROID.exists(), reason="../shared/real-vroid is absent")
def test_the_tables_and_baselines():
    run = subprocess.run(
        [sys.executable, "-m", "benchmarks.geometry", "--n", "2", "--runs", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    out = run.stdout
    for label in ("real VRoid files", "generated"):
        assert label in out, out
    stages = ("extract", "merge", "split", "units", "gates", "standardize", "parameterize")
    for stage in stages:
        assert len(re.findall(rf"^  {stage} +[0-9.]+ ms", out, re.M)) == 2, out
    faults = [int(f) for f in re.findall(r"page faults ([0-9]+) per hairstyle", out)]
    assert len(faults) == 2, out
    assert re.search(r"merge: ours [0-9.]+ ms; pymeshlab [0-9.]+ ms", out), out
    assert re.search(r"the official preprocessing: 0.85 s per real file -> [0-9]+x", out), out
