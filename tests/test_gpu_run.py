"""The prepared GPU run, in its CPU smoke mode: every step runs and reports."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from tests.conftest import REPO


def test_gpu_run_smoke(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "OUT": str(out), "PYTHON": sys.executable}
    res = subprocess.run(
        ["bash", str(REPO / "benchmarks" / "gpu_run.sh"), "--smoke"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    report = json.loads((out / "gpu_run.json").read_text())
    assert report["tokens_per_s"] > 0 and report["flops_per_step"] > 0
    assert report["achieved_tflops"] > 0
    ev = report["evaluation"]
    assert ev["hairstyles"] == 2
    for method in ("model", "random_train", "retrieval", "floor"):
        assert ev[method]["chamfer"]["median"] > 0, method  # a failed sample scores worst
    assert sum(ev["failures"].values()) <= ev["hairstyles"]
    steps = [json.loads(line)["step"] for line in (out / "history.jsonl").open()]
    assert steps == list(range(1, report["train"]["steps"] + 1))
    rows = (out / "eval" / "rows.jsonl").read_text().splitlines()
    assert len(rows) == 2 and (out / "eval" / "contact_sheet.png").exists()
