"""The start-up benchmark runs, with its in-run baseline (the libraries' imports alone), and
an in-process build reads its file before importing torch, open3d, matplotlib or dask
(issue 12: import lazily what a command doesn't use)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_first_read_comes_before_the_heavy_imports():
    run = subprocess.run(
        [sys.executable, "-m", "benchmarks.startup", "--launches", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    launch = re.search(
        r"launch 0: first read ([0-9.]+) s, done ([0-9.]+) s; imported by then: (.*)", run.stdout
    )
    assert launch, run.stdout
    first, done = float(launch.group(1)), float(launch.group(2))
    assert 0 < first < done
    imported = launch.group(3)
    for heavy in ("torch", "open3d", "matplotlib", "dask", "distributed"):
        assert heavy not in imported.split(", "), imported
    assert "median of 1: first read" in run.stdout
    # the in-run baseline: the same launch count of the libraries' imports alone, timed to
    # their end, and of a bare interpreter, which cannot take longer than those imports
    floor = re.search(
        r"launch 0: .*; the libraries alone ([0-9.]+) s, a bare interpreter ([0-9.]+) s",
        run.stdout,
    )
    assert floor, run.stdout
    assert 0 < float(floor.group(2)) < float(floor.group(1))
    assert "the first read comes" in run.stdout and "after the libraries' floor" in run.stdout
