"""Training from curated shards: AdamW, accumulation, bf16 autocast, clipping, DDP, DVCLive.

animehair train --config cpu_tiny --shards data/shards --pointclouds data/pointclouds \
    --out models/tiny
torchrun --nproc-per-node 8 -m model.train --config gpu_large ...     # DDP (nccl on GPUs)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import time
from pathlib import Path

import torch
from tqdm.auto import tqdm

from model import checkpoint
from model.config import TrainConfig, load_config
from model.data import ShardDataset, bucketed
from model.network import Batch, HairTransformer, LossWeights, parameter_count
from model.tokenizer import POINT
from pipeline.run.layout import default_clouds, metrics_path, model_path
from pipeline.run.params import load_params

log = logging.getLogger(__name__)


def setup_distributed() -> tuple[int, int, torch.device]:
    """Rank, world size and device; initializes torch.distributed under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if torch.cuda.is_available():
        local = int(os.environ.get("LOCAL_RANK", "0"))
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return rank, world, device


def _cpu_has_amx() -> bool:
    try:
        return "amx_bf16" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


def autocast(device: torch.device, precision: str):
    """bf16 autocast where asked for (``bf16``) or where it pays (``auto``: CUDA with bf16,
    or a CPU with AMX bf16 units)."""
    if precision == "auto":
        if device.type == "cuda":
            use = torch.cuda.is_bf16_supported()
        else:
            use = _cpu_has_amx()
    else:
        use = precision == "bf16"
    if not use:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def bound_heap() -> None:
    """Return freed activation buffers to the OS (glibc only; elsewhere nothing).

    glibc raises its mmap threshold as big blocks are freed, after which the activations of
    each batch (their sizes change with the sequence lengths) are carved from the heap and
    fragment it, and the resident memory grows step after step. A fixed 1 MiB threshold
    keeps them mmapped, and the memory bounded.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_mmap_threshold = -1, -3
    libc.mallopt(m_mmap_threshold, 1 << 20)
    libc.mallopt(m_trim_threshold, 64 << 20)


def loss_weights(cfg: TrainConfig) -> LossWeights:
    return LossWeights(cfg.mos_pos_weight, cfg.eos_pos_weight)


def lr_at(step: int, cfg: TrainConfig, progress: float | None = None) -> float:
    """Linear warm-up, then cosine decay to ``min_lr_ratio`` of the peak; ``progress``
    (0 to 1, e.g. the share of a time budget spent) overrides the step count's."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if progress is None:
        progress = (step - cfg.warmup_steps) / max(1, cfg.max_steps - cfg.warmup_steps)
    progress = min(1.0, max(0.0, progress))
    cosine = 0.5 * (1.0 + math.cos(math.pi * progress))
    return cfg.lr * (cfg.min_lr_ratio + (1.0 - cfg.min_lr_ratio) * cosine)


def batches_forever(ds: ShardDataset, cfg: TrainConfig):
    epoch = 0
    while True:
        ds.set_epoch(epoch)
        n = 0
        for b in bucketed(
            iter(ds), batch_size=cfg.batch_size, bucket_size=cfg.bucket_size, seed=cfg.seed + epoch
        ):
            n += 1
            yield b
        if n == 0:
            raise ValueError("the training split is empty")
        epoch += 1


@torch.no_grad()
def evaluate_loss(model: HairTransformer, batches: list[Batch], cfg: TrainConfig, device) -> dict:
    model.eval()
    tot, parts, n = 0.0, {}, 0
    for b in batches:
        with autocast(device, cfg.precision):
            logits, loss = model(b.to(device), loss_weights(cfg))
        tot += float(loss)
        for k, v in logits["parts"].items():
            parts[k] = parts.get(k, 0.0) + float(v)
        n += 1
    model.train()
    return {"loss": tot / max(n, 1), **{k: v / max(n, 1) for k, v in parts.items()}}


def train(
    cfg: TrainConfig,
    shards: str | Path,
    pointclouds: str | Path,
    out: str | Path,
    *,
    resume: str | Path | None = None,
    live_dir: str | Path | None = None,
    progress: bool = True,
    minutes: float | None = None,
) -> dict:
    """Train ``cfg`` on the train split; returns the final metrics (also ``out/metrics.json``).

    ``minutes``: a wall-clock budget instead of ``max_steps``; the learning rate then
    decays over the time spent."""
    rank, world, device = setup_distributed()
    bound_heap()
    torch.manual_seed(cfg.seed + rank)
    out = Path(out)
    model = HairTransformer(cfg.model).to(device)
    opt = torch.optim.AdamW(
        model.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay
    )
    start = 0
    if resume:
        loaded, _, start = checkpoint.load(resume, device=device)
        model.load_state_dict(loaded.state_dict())
        opt_state = checkpoint.optimizer_path(resume)
        if opt_state.exists():
            opt.load_state_dict(torch.load(opt_state, map_location=device)["optimizer"])
    ddp = model
    if world > 1:
        ddp = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device] if device.type == "cuda" else None
        )

    train_ds = ShardDataset.of_model(
        shards,
        pointclouds,
        cfg.model,
        "train",
        seed=cfg.seed,
        rank=rank,
        world=world,
    )
    val_ds = ShardDataset.of_model(
        shards, pointclouds, cfg.model, "val", seed=cfg.seed + 1, shuffle=False
    )
    val = []
    for b in bucketed(iter(val_ds), batch_size=cfg.batch_size, bucket_size=cfg.bucket_size, seed=0):
        val.append(b)
        if len(val) >= cfg.eval_batches:
            break
    live = None
    if live_dir is not None and rank == 0:
        from dvclive import Live

        live = Live(
            dir=str(live_dir), save_dvc_exp=False, dvcyaml=False, report=None, resume=bool(resume)
        )
        live.log_params({"config": json.dumps(cfg.to_dict()), "parameters": parameter_count(model)})
    it = batches_forever(train_ds, cfg)
    budget = None if minutes is None else 60.0 * minutes
    n_steps = cfg.max_steps if budget is None else 10**9
    bar = tqdm(range(start, n_steps), disable=not progress or rank != 0, desc="train", unit="step")
    history = []
    t0, tokens = time.perf_counter(), 0
    metrics: dict = {}
    cond_params = list(model.condition.parameters())
    for step in bar:
        elapsed = time.perf_counter() - t0
        lr = lr_at(step, cfg, None if budget is None else elapsed / budget)
        for g in opt.param_groups:
            g["lr"] = lr
        loss_acc, ce_acc = 0.0, 0.0
        for micro in range(cfg.grad_accum):
            batch = next(it).to(device)
            sync = (
                contextlib.nullcontext()
                if (world == 1 or micro == cfg.grad_accum - 1)
                else ddp.no_sync()
            )
            with sync, autocast(device, cfg.precision):
                logits, loss = ddp(batch, loss_weights(cfg))
                (loss / cfg.grad_accum).backward()
            loss_acc += float(loss.detach()) / cfg.grad_accum
            ce_acc += float(logits["parts"]["ce"]) / cfg.grad_accum
            tokens += int((batch.kind == POINT).sum())
        # the condition encoder's share of the gradient: is the point cloud used at all?
        cond_grad = float(
            torch.norm(torch.stack([p.grad.norm() for p in cond_params if p.grad is not None]))
        )
        grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip))
        opt.step()
        opt.zero_grad(set_to_none=True)
        rate = tokens / (time.perf_counter() - t0)
        bar.set_postfix(loss=f"{loss_acc:.3f}", tok_s=f"{rate:.0f}")
        row = {
            "step": step + 1,
            "train_loss": loss_acc,
            "train_ce": ce_acc,
            "lr": lr,
            "grad_norm": grad_norm,
            "cond_grad_norm": cond_grad,
            "tokens_per_s": rate,
            "seconds": time.perf_counter() - t0,
        }
        last = step + 1 == n_steps or (budget is not None and row["seconds"] >= budget)
        if val and ((step + 1) % cfg.eval_every == 0 or last or step == start):
            row.update({f"val_{k}": v for k, v in evaluate_loss(model, val, cfg, device).items()})
        history.append(row)
        if live is not None:
            for k, v in row.items():
                if k != "step":
                    live.log_metric(
                        k.replace("_", "/", 1) if k.startswith(("train_", "val_")) else k, v
                    )
            live.next_step()
        if rank == 0 and ((step + 1) % cfg.checkpoint_every == 0 or last):
            checkpoint.save(model_path(out), model, cfg, step=step + 1, optimizer=opt)
        if last:
            break
    if rank == 0 and history:
        vals = [h for h in history if "val_loss" in h]
        metrics = {
            "steps": history[-1]["step"],
            "train_loss": history[-1]["train_loss"],
            "train_ce": history[-1]["train_ce"],
            "tokens_per_s": history[-1]["tokens_per_s"],
            "seconds": history[-1]["seconds"],
            "parameters": parameter_count(model),
        }
        if vals:
            metrics.update(
                {
                    "val_loss_first": vals[0]["val_loss"],
                    "val_loss": vals[-1]["val_loss"],
                    "val_ce": vals[-1]["val_ce"],
                }
            )
        out.mkdir(parents=True, exist_ok=True)
        metrics_path(out).write_text(json.dumps(metrics, indent=2))
        (out / "history.json").write_text(json.dumps(history))
        if live is not None:
            for k, v in metrics.items():
                live.summary[k] = v
            live.end()
    if world > 1:
        torch.distributed.destroy_process_group()
    return metrics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="animehair train", description=__doc__)
    ap.add_argument(
        "--config",
        default="cpu_tiny",
        help="preset (cpu_tiny, cpu_small, gpu_large) or a YAML/JSON file",
    )
    ap.add_argument("--shards", required=True, help="shards folder (OUT or OUT/shards)")
    ap.add_argument("--pointclouds", help="point-cloud folder (default: beside the shards)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--resume", help="checkpoint to resume from")
    ap.add_argument("--live", help="DVCLive folder for metrics and plots")
    ap.add_argument("--steps", type=int, help="override max_steps")
    ap.add_argument("--precision", choices=["auto", "bf16", "fp32"])
    args = ap.parse_args(argv)
    over = {}
    if args.steps:
        over["max_steps"] = args.steps
    if args.precision:
        over["precision"] = args.precision
    cfg = load_config(args.config, over)
    shards = Path(args.shards)
    clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(shards)
    logging.basicConfig(level=logging.INFO)
    metrics = train(cfg, shards, clouds, args.out, resume=args.resume, live_dir=args.live)
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


def stage_main() -> None:
    """The DVC ``train`` stage: the configured preset on the shards, curves through DVCLive."""
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    over = {} if params.train.max_steps is None else {"max_steps": params.train.max_steps}
    cfg = load_config(params.train.config, over)
    train(
        cfg, params.shards.out, params.pointclouds.out, params.train.out, live_dir=params.train.live
    )


if __name__ == "__main__":
    raise SystemExit(main())
