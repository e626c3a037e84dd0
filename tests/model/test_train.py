"""Training on the shards of a real build: CLI, checkpoints, resume, DVCLive, DDP."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from model import checkpoint
from pipeline.cli import main
from tests.conftest import REPO


def test_train_cli_resume_and_live(built, tmp_path):
    out, live = tmp_path / "m", tmp_path / "live"
    args = [
        "train",
        "--config",
        "tiny",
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
        "tiny",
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


def test_saved_weights_are_the_moving_average_of_the_trained_ones(built, tmp_path):
    """With ``ema_decay`` d, two steps save d * w1 + (1 - d) * w2, where w1 and w2 are the
    weights a run without averaging has after one and after two steps."""
    import torch

    from model.config import load_config
    from model.train import train
    from pipeline.layout import default_clouds

    shards = built / "shards"
    clouds = default_clouds(shards)
    # warm-up longer than the run: the learning rate of a step does not depend on max_steps
    over = {"warmup_steps": 10, "eval_every": 100, "checkpoint_every": 100}

    def weights(steps, decay):
        cfg = load_config("tiny", {**over, "max_steps": steps, "ema_decay": decay})
        out = tmp_path / f"s{steps}-d{decay}"
        train(cfg, shards, clouds, out, progress=False)
        return checkpoint.load(out / "model.safetensors")[0].state_dict()

    w1, w2, avg = weights(1, 0.0), weights(2, 0.0), weights(2, 0.75)
    moved = 0
    for k, v in avg.items():
        torch.testing.assert_close(v, 0.75 * w1[k] + 0.25 * w2[k], rtol=1e-5, atol=1e-6)
        moved += not torch.equal(w1[k], w2[k])
    assert moved > 10  # the second step changed the weights, so the average is not trivial
