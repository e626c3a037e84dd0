"""Training on the shards of a real build: the CLI, checkpoints, a run cut short and
resumed, and DDP on CPU processes learning what one process learns."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from animehair.cli import main
from model import checkpoint
from model.history import read_history
from tests.conftest import REPO


def _args(built, out, steps, *more):
    return [
        "train",
        "--config",
        "cpu_tiny",
        "--shards",
        str(built / "shards"),
        "--out",
        str(out),
        "--steps",
        str(steps),
        "--precision",
        "fp32",
        *more,
    ]


def _losses(out) -> np.ndarray:
    return np.array([r["train_loss"] for r in read_history(out)])


def test_a_run_cut_short_and_resumed_continues_its_curve(built, tmp_path):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main(_args(built, whole, 6)) == 0
    metrics = json.loads((whole / "metrics.json").read_text())
    assert metrics["steps"] == 6 and metrics["val_loss"] < metrics["val_loss_first"]
    _, cfg, step = checkpoint.load(whole / "model.safetensors")
    assert step == 6 and cfg.max_steps == 6
    assert (whole / "model.optim.pt").exists()

    assert main(_args(built, cut, 6, "--until", "3")) == 0
    assert [r["step"] for r in read_history(cut)] == [1, 2, 3]  # written as it went
    assert checkpoint.load(cut / "model.safetensors")[2] == 3
    assert main(_args(built, cut, 6, "--resume", str(cut / "model.safetensors"))) == 0
    assert [r["step"] for r in read_history(cut)] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(_losses(cut), _losses(whole), rtol=1e-5)
    lrs = [[r["lr"] for r in read_history(d)] for d in (cut, whole)]
    assert lrs[0] == lrs[1]


@pytest.mark.parametrize("preset", ["cpu_tiny", "charm_tiny"])
def test_two_ddp_processes_learn_what_one_does(built, tmp_path, preset):
    """The same global batch (2 micro-batches a step): one process accumulating two, or
    two gloo processes with one each, give the same loss curve; for either family."""
    one, two = tmp_path / "one", tmp_path / "two"
    config = tmp_path / "accum2.json"
    config.write_text(json.dumps({"preset": preset, "grad_accum": 2}))
    common = [
        "--shards",
        str(built / "shards"),
        "--steps",
        "5",
        "--precision",
        "fp32",
    ]
    assert main(["train", "--config", str(config), "--out", str(one), *common]) == 0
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
        preset,
        "--out",
        str(two),
        *common,
    ]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert checkpoint.load(two / "model.safetensors")[2] == 5
    np.testing.assert_allclose(_losses(two), _losses(one), rtol=1e-4)
    tokens = [[r["tokens"] for r in read_history(d)] for d in (one, two)]
    assert tokens[0] == tokens[1]  # both ranks' tokens are counted


def test_a_time_budget_warms_up_over_the_presets_share_of_it():
    from model.config import gpu_large
    from model.train import lr_at

    cfg = gpu_large()  # 2,000 warm-up steps of 200,000: the first 1% of the budget
    assert lr_at(0, cfg, progress=0.005) == cfg.lr * 0.5
    assert lr_at(0, cfg, progress=0.01) == cfg.lr  # the peak, however few steps were made
    assert lr_at(0, cfg, progress=1.0) == cfg.lr * cfg.min_lr_ratio
    assert lr_at(0, cfg, progress=0.0) == cfg.lr / cfg.warmup_steps  # never zero
    # by steps, as before: the peak after warmup_steps
    assert lr_at(cfg.warmup_steps - 1, cfg) == cfg.lr
