"""Training on the shards of a real build: CLI, checkpoints, resume, DVCLive, DDP."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from animehair.cli import main
from model import checkpoint
from tests.conftest import REPO


def test_train_cli_resume_and_live(built, tmp_path):
    out, live = tmp_path / "m", tmp_path / "live"
    args = [
        "train",
        "--config",
        "cpu_tiny",
        "--shards",
        str(built / "shards"),
        "--out",
        str(out),
        "--live",
        str(live),
        "--steps",
        "6",
    ]
    assert main(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 6 and metrics["val_loss"] < metrics["val_loss_first"]
    _, cfg, step = checkpoint.load(out / "model.safetensors")
    assert step == 6 and cfg.max_steps == 6
    assert (out / "model.optim.pt").exists()
    assert (live / "metrics.json").exists() and (
        live / "plots" / "metrics" / "train" / "loss.tsv"
    ).exists()
    # resume to step 9: the history continues from the checkpoint
    assert main([*args[:-1], "9", "--resume", str(out / "model.safetensors")]) == 0
    hist = json.loads((out / "history.json").read_text())
    assert [h["step"] for h in hist] == [7, 8, 9]


def test_ddp_two_cpu_processes(built, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc-per-node",
        "2",
        "--master-port",
        "29533",
        "-m",
        "model.train",
        "--config",
        "cpu_tiny",
        "--shards",
        str(built / "shards"),
        "--out",
        str(out),
        "--steps",
        "3",
    ]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((out / "metrics.json").read_text())["steps"] == 3
    _, _, step = checkpoint.load(out / "model.safetensors")
    assert step == 3
