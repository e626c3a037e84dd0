"""Training from curated shards: AdamW, accumulation, bf16 autocast, clipping, DDP.

Either family trains here: this project's network and the official CHARM network (its
batches, its loss, its Michelangelo encoder frozen as the official training freezes it).

animehair train --config cpu_tiny --shards data/shards --pointclouds data/pointclouds \
    --out models/tiny
torchrun --nproc-per-node 8 -m model.train --config charm_large ...   # DDP (nccl on GPUs)
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import torch
from tqdm.auto import tqdm

from model import checkpoint
from model.charm_data import CharmBatch, charm_loss
from model.config import PRESETS, TrainConfig, load_config, without_clock
from model.data import ShardDataset, bucket_groups, collate_for
from model.history import History
from model.network import LossWeights, parameter_count
from pipeline.run.errors import existing_dir
from pipeline.run.layout import default_clouds, metrics_path, model_path, require_shards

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
    """Linear warm-up, then cosine decay to ``min_lr_ratio`` of the peak.

    ``progress`` (0 to 1: the share of a time budget spent) replaces the step count: the
    warm-up then takes the same share of the budget as ``warmup_steps`` of ``max_steps``,
    so a short run reaches its peak rate as a long one does."""
    if progress is None:
        if step < cfg.warmup_steps:
            return cfg.lr * (step + 1) / cfg.warmup_steps
        progress = (step - cfg.warmup_steps) / max(1, cfg.max_steps - cfg.warmup_steps)
    else:
        warm = min(1.0, cfg.warmup_steps / max(1, cfg.max_steps))
        if progress < warm:
            return cfg.lr * max(progress / warm, 1.0 / max(1, cfg.warmup_steps))
        progress = (progress - warm) / max(1e-9, 1.0 - warm)
    progress = min(1.0, max(0.0, progress))
    cosine = 0.5 * (1.0 + math.cos(math.pi * progress))
    return cfg.lr * (cfg.min_lr_ratio + (1.0 - cfg.min_lr_ratio) * cosine)


def micro_batches(ds: ShardDataset, cfg: TrainConfig) -> Iterator[list]:
    """The training stream: micro-batches (their samples) of epoch after epoch."""
    epoch = 0
    while True:
        ds.set_epoch(epoch)
        n = 0
        for group in bucket_groups(
            iter(ds), batch_size=cfg.batch_size, bucket_size=cfg.bucket_size, seed=cfg.seed + epoch
        ):
            n += 1
            yield group
        if n == 0:
            raise ValueError("the training split is empty")
        epoch += 1


def rank_batches(
    groups: Iterator[list], rank: int, world: int, skip: int = 0, *, collate
) -> Iterator:
    """This rank's share of the stream: micro-batch ``i`` goes to rank ``i % world``, after
    the first ``skip`` (those a resumed run has trained on). One process with
    ``grad_accum`` k*w and w processes with k each train on the same micro-batches per
    step, so they learn the same."""
    for i, group in enumerate(groups):
        if i >= skip and i % world == rank:
            yield collate(group)


def objective(model, batch, cfg: TrainConfig) -> tuple[torch.Tensor, dict]:
    """A batch's loss and its parts (``ce`` among them), for either family; ``model`` may
    be wrapped in DDP."""
    if isinstance(batch, CharmBatch):
        return charm_loss(model, batch)
    logits, loss = model(batch, loss_weights(cfg))
    return loss, logits["parts"]


def condition_parameters(model: torch.nn.Module) -> list[torch.nn.Parameter]:
    """The trainable parameters that carry the point cloud in (its gradient's norm is
    logged: is the cloud used at all?)."""
    from model.charm import CharmNetwork

    if isinstance(model, CharmNetwork):  # the encoder is frozen, its projections train
        return [*model.to_cond_dim.parameters(), *model.to_cond_dim_head.parameters()]
    return list(model.condition.parameters())


@torch.no_grad()
def evaluate_loss(model: torch.nn.Module, batches: list, cfg: TrainConfig, device) -> dict:
    model.eval()
    tot, parts, n = 0.0, {}, 0
    for b in batches:
        with autocast(device, cfg.precision):
            loss, got = objective(model, b.to(device), cfg)
        tot += float(loss)
        for k, v in got.items():
            parts[k] = parts.get(k, 0.0) + float(v)
        n += 1
    model.train()
    return {"loss": tot / max(n, 1), **{k: v / max(n, 1) for k, v in parts.items()}}


def _all_mean(values: list[float], world: int) -> list[float]:
    """The sum over ranks of each value (DDP), divided by the ranks for all but the last
    (the token count, a sum)."""
    if world == 1:
        return values
    t = torch.tensor(values, dtype=torch.float64)
    torch.distributed.all_reduce(t)
    *means, total = t.tolist()
    return [m / world for m in means] + [total]


def train(
    cfg: TrainConfig,
    shards: str | Path,
    pointclouds: str | Path,
    out: str | Path,
    *,
    resume: str | Path | None = None,
    log: Callable[[dict], None] | None = None,
    progress: bool = True,
    minutes: float | None = None,
    until: int | None = None,
    clock: str | Path | None = None,
) -> dict:
    """Train ``cfg`` on the train split; returns the final metrics (also ``out/metrics.json``).

    Writes as it goes: ``out/history.jsonl`` a row per step, a checkpoint every
    ``checkpoint_every`` steps or ``checkpoint_minutes``. ``minutes``: a wall-clock budget
    instead of ``max_steps``, over which the learning rate warms up and decays. ``until``:
    stop after that step, as a run cut short would, leaving a checkpoint to ``resume``
    from: the resumed run goes on with the same rates and micro-batches. ``log``: called
    with each row (rank 0), e.g. DVCLive's. ``clock``: a folder for the rows and metrics
    as they are, while ``out`` gets them without the clock's keys (:data:`CLOCK_KEYS`), so
    that the same training writes the same bytes there."""
    rank, world, device = setup_distributed()
    bound_heap()
    torch.manual_seed(cfg.seed + rank)
    out = Path(out)
    model = checkpoint.build(cfg.model)
    if cfg.shape_vae:
        from model.charm_io import load_shape_vae

        load_shape_vae(model, cfg.shape_vae)
    model = model.to(device)
    trainable = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(trainable, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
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
    train_ds = ShardDataset.of_model(shards, pointclouds, cfg.model, "train", seed=cfg.seed)
    val_ds = ShardDataset.of_model(
        shards, pointclouds, cfg.model, "val", seed=cfg.seed + 1, shuffle=False
    )
    collate = collate_for(cfg.model)
    groups = bucket_groups(
        iter(val_ds), batch_size=cfg.batch_size, bucket_size=cfg.bucket_size, seed=0
    )
    val = [collate(g) for g in itertools.islice(groups, cfg.eval_batches)]
    per_step = cfg.grad_accum * world
    it = rank_batches(
        micro_batches(train_ds, cfg), rank, world, skip=start * per_step, collate=collate
    )
    budget = None if minutes is None else 60.0 * minutes
    n_steps = cfg.max_steps if budget is None else 10**9
    if until is not None:
        n_steps = min(n_steps, until)
    history = History(out, start) if rank == 0 else None
    timed = History(Path(clock), start) if rank == 0 and clock is not None else None
    bar = tqdm(range(start, n_steps), disable=not progress or rank != 0, desc="train", unit="step")
    t0, tokens, saved = time.perf_counter(), 0, time.perf_counter()
    cond_params = condition_parameters(model)
    row: dict = {}
    elapsed = 0.0  # the same on every rank (reduced each step): rates and the stop agree
    for step in bar:
        lr = lr_at(step, cfg, None if budget is None else elapsed / budget)
        for g in opt.param_groups:
            g["lr"] = lr
        loss_acc, ce_acc, step_tokens = 0.0, 0.0, 0
        for micro in range(cfg.grad_accum):
            batch = next(it).to(device)
            sync = (
                contextlib.nullcontext()
                if (world == 1 or micro == cfg.grad_accum - 1)
                else ddp.no_sync()
            )
            with sync, autocast(device, cfg.precision):
                loss, parts = objective(ddp, batch, cfg)
                (loss / cfg.grad_accum).backward()
            loss_acc += float(loss.detach()) / cfg.grad_accum
            ce_acc += float(parts["ce"]) / cfg.grad_accum
            step_tokens += batch.n_points
        loss_acc, ce_acc, elapsed, step_tokens = _all_mean(
            [loss_acc, ce_acc, time.perf_counter() - t0, step_tokens], world
        )
        tokens += step_tokens
        # the condition encoder's share of the gradient: is the point cloud used at all?
        cond_grad = float(
            torch.norm(torch.stack([p.grad.norm() for p in cond_params if p.grad is not None]))
        )
        grad_norm = float(torch.nn.utils.clip_grad_norm_(trainable, cfg.grad_clip))
        opt.step()
        opt.zero_grad(set_to_none=True)
        rate = tokens / max(elapsed, 1e-9)
        bar.set_postfix(loss=f"{loss_acc:.3f}", tok_s=f"{rate:.0f}")
        row = {
            "step": step + 1,
            "train_loss": loss_acc,
            "train_ce": ce_acc,
            "lr": lr,
            "grad_norm": grad_norm,
            "cond_grad_norm": cond_grad,
            "tokens": int(tokens),
            "tokens_per_s": rate,
            "seconds": elapsed,
        }
        last = step + 1 == n_steps or (budget is not None and elapsed >= budget)
        if val and ((step + 1) % cfg.eval_every == 0 or last or step == start):
            row.update({f"val_{k}": v for k, v in evaluate_loss(model, val, cfg, device).items()})
        if history is not None:
            history.add(row if timed is None else without_clock(row))
            if timed is not None:
                timed.add(row)
            if log is not None:
                log(row)
        due = (step + 1) % cfg.checkpoint_every == 0
        due = due or time.perf_counter() - saved >= 60.0 * cfg.checkpoint_minutes
        if rank == 0 and (due or last):
            checkpoint.save(model_path(out), model, cfg, step=step + 1, optimizer=opt)
            saved = time.perf_counter()
        if last:
            break
    metrics: dict = {}
    if history is not None:
        history.close()
        rows = history.rows
        if timed is not None:
            timed.close()
            rows = timed.rows
        metrics = _summary(rows, parameter_count(model))
        if metrics:
            kept = metrics if timed is None else without_clock(metrics)
            metrics_path(out).write_text(json.dumps(kept, indent=2))
            if timed is not None:
                metrics_path(clock).write_text(json.dumps(metrics, indent=2))
    if world > 1:
        torch.distributed.destroy_process_group()
    return metrics


def _summary(rows: list[dict], parameters: int) -> dict:
    """The final metrics of a run from the rows it logged."""
    if not rows:
        return {}
    last = rows[-1]
    metrics = {
        "steps": last["step"],
        **{k: last[k] for k in ("train_loss", "train_ce", "tokens_per_s", "seconds")},
        "parameters": parameters,
    }
    vals = [r for r in rows if "val_loss" in r]
    if vals:
        metrics.update(
            {
                "val_loss_first": vals[0]["val_loss"],
                "val_loss": vals[-1]["val_loss"],
                "val_ce": vals[-1]["val_ce"],
            }
        )
    return metrics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="animehair train", description=__doc__)
    ap.add_argument(
        "--config",
        default="cpu_tiny",
        help=f"preset ({', '.join(PRESETS)}) or a YAML/JSON file",
    )
    ap.add_argument("--shards", required=True, help="shards folder (OUT or OUT/shards)")
    ap.add_argument("--pointclouds", help="point-cloud folder (default: beside the shards)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--resume", help="checkpoint to resume from")
    ap.add_argument("--steps", type=int, help="override max_steps")
    ap.add_argument("--minutes", type=float, help="a wall-clock budget instead of max_steps")
    ap.add_argument(
        "--until", type=int, help="stop after this step (a checkpoint to --resume from)"
    )
    ap.add_argument("--precision", choices=["auto", "bf16", "fp32"])
    args = ap.parse_args(argv)
    over = {}
    if args.steps:
        over["max_steps"] = args.steps
    if args.precision:
        over["precision"] = args.precision
    cfg = load_config(args.config, over)
    shards = require_shards(args.shards)
    clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(shards)
    existing_dir(clouds, "point-cloud folder")
    logging.basicConfig(level=logging.INFO)
    metrics = train(
        cfg, shards, clouds, args.out, resume=args.resume, minutes=args.minutes, until=args.until
    )
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
