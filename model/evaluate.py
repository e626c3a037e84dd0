"""Evaluation on the test split: generate from each point cloud, score against baselines.

For every test hairstyle (the first ``max_hairstyles`` of the split, in shard order):
- the reference: 10,000 surface points of the original hair mesh's valid cards when the
  caller can read the source files (``reference``), else the stored point cloud (the mesh
  rebuilt from the control points);
- ``model``: greedy (or sampled) generation conditioned on the hairstyle's cloud, rebuilt
  as a mesh, 10,000 surface points; batches of test hairstyles are generated together;
- ``random_train`` and ``retrieval`` (:mod:`model.baselines`): random training
  hairstyles (each metric the mean over ``random_draws`` of them; the first is the one
  drawn on the contact sheet and named in ``random_train_id``), and the training
  hairstyle nearest to the input cloud;
- ``floor``: the hairstyle itself through the tokenizer and back (the representation's
  own loss);
- the metrics of :mod:`model.metrics` of each against the reference, the card-level
  variants for the model, cards predicted vs true and how each sequence ended.
Every test hairstyle counts: a failed sample (no card, or the token limit hit) is scored
as :data:`model.metrics.WORST` and counted in ``failures``.
Writes ``rows.jsonl`` (each hairstyle's row as it is scored), ``metrics.json`` (means,
medians and the medians' 95% bootstrap intervals per method, the EOS rate, the median
ratio of predicted to true cards, failure counts, the sampling settings, timing),
``per_hairstyle.parquet`` and
``contact_sheet.png`` (truth, model, retrieval, random, each card its own colour) and
``roots.png`` (where the truth's and the model's cards start, seen from above, in
sequence order).
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch

from model.baselines import train_pool
from model.config import without_clock
from model.generation import chunks_for, scored_network
from model.metrics import NAMES, WORST, all_metrics, card_metrics
from model.sample import SampleConfig, mesh_points, to_hairstyle
from model.summary import summarize
from pipeline.dataset import records as rec
from pipeline.dataset.readers import find_clouds, find_hairstyle, iter_hairstyles
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import sample_points, seed_of
from pipeline.run.io import write_json, write_table
from pipeline.run.layout import default_clouds, model_path
from pipeline.run.params import EvaluateParams, load_params

log = logging.getLogger(__name__)

#: reference(hairstyle, n, seed) -> (points (n, 3), triangles of the original) or None
Reference = Callable[[rec.Hairstyle, int, int], "tuple[np.ndarray, int] | None"]

N_EVAL_POINTS = 10_000
CARD_POINTS = 256
#: the random baseline's draws per test hairstyle: one draw's median swings with the draws'
#: seeds alone, the mean of 8 estimates what chance scores
RANDOM_DRAWS = 8
#: test hairstyles drawn on the contact sheet
SHEET_ROWS = 6


@dataclass(frozen=True)
class EvalConfig:
    max_hairstyles: int
    split: str
    seed: int
    sample: SampleConfig
    #: test hairstyles generated together
    batch: int = 8
    #: random training hairstyles scored per test hairstyle, ``random_train`` their mean
    random_draws: int = RANDOM_DRAWS
    #: each test hairstyle's first true cards are given (teacher-forced), the model goes
    #: on from there: how much of the error is in how a hairstyle starts (0: none given)
    prefix_cards: int = 0
    #: the metrics scored (all by default), and whether the card-level variants are: the
    #: EMD's exact assignments cost most of an evaluation's time on a CPU
    metrics: tuple[str, ...] = NAMES
    card_level: bool = True

    @classmethod
    def from_params(cls, e: EvaluateParams, *, split: str = "test") -> EvalConfig:
        sample = SampleConfig(temperature=e.temperature, max_tokens=e.max_tokens, seed=e.seed)
        return cls(max_hairstyles=e.max_hairstyles, split=split, seed=e.seed, sample=sample)


def _card_clouds(h: rec.Hairstyle, seed: int) -> list[np.ndarray]:
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    out = []
    for c in range(len(h.card_length)):
        f = mesh.faces[mesh.face_card == c]
        if len(f) == 0:
            continue
        used, inv = np.unique(f, return_inverse=True)
        out.append(sample_points(mesh.vertices[used], inv.reshape(-1, 3), CARD_POINTS, seed + c))
    return out


def failure_of(g) -> str | None:
    """Why a generated hairstyle failed (scored :data:`model.metrics.WORST`), or None."""
    if not len(g.card_length):
        return "no_cards"
    if g.ended != "eos":
        return "max_tokens"
    return None


#: each scored row, appended as it is scored (an evaluation cut short keeps its rows)
ROWS_FILE = "rows.jsonl"


def evaluate(
    ckpt: str | Path,
    shard_dir: str | Path,
    cloud_dir: str | Path,
    out: str | Path,
    *,
    cfg: EvalConfig,
    reference: Reference | None = None,
    device: torch.device | str = "cpu",
    train_from: tuple[str | Path, str | Path] | None = None,
    clock: str | Path | None = None,
    official: dict | None = None,
) -> dict:
    """Score the model and the baselines on ``cfg.split`` of a shards root.

    ``clock``: a folder for the metrics as they are; ``out`` then gets them without the
    clock's keys, so that the same evaluation writes the same bytes there.

    ``train_from``: the (shards, point clouds) of another build whose train split the
    baselines draw from, for test hairstyles the model never saw the like of (the real
    VRoid files against a model trained on generated characters); default: this build.

    ``ckpt`` may be an official CHARM checkpoint: ``official`` then holds the
    ``shape_vae`` and ``config`` paths of :func:`model.charm_io.load_network`.
    """
    pool_shards, pool_clouds = train_from if train_from is not None else (shard_dir, cloud_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model, floor = scored_network(ckpt, official, device)
    tests = list(itertools.islice(iter_hairstyles(shard_dir, split=cfg.split), cfg.max_hairstyles))
    by_id = find_clouds(cloud_dir, [h.ident.hairstyle_id for h in tests])
    clouds = [by_id[h.ident.hairstyle_id] for h in tests]
    pool = train_pool(pool_clouds, seed=cfg.seed)
    seeds = [seed_of(h.ident.hairstyle_id, cfg.seed) for h in tests]
    draws_of = [pool.randoms(seed, cfg.random_draws) for seed in seeds]
    picks_of = [
        {"random_train": draws[0], "retrieval": pool.nearest(cloud[:, :3], seed)}
        for draws, cloud, seed in zip(draws_of, clouds, seeds, strict=True)
    ]
    # every baseline cloud of every test hairstyle in one pass over the cloud files
    wanted = {i for draws in draws_of for i in draws} | {p["retrieval"] for p in picks_of}
    baseline = {k: v[:, :3].copy() for k, v in find_clouds(pool_clouds, wanted).items()}
    rows, sheet, roots = [], [], []
    seconds = 0.0
    rows_file = (out / ROWS_FILE).open("w")
    t0 = time.perf_counter()
    for chunk, generated in chunks_for(model)(model, tests, clouds, cfg):
        seconds += time.perf_counter() - t0
        for j, g in zip(chunk, generated, strict=True):
            h, cloud, seed, picks = tests[j], clouds[j], seeds[j], picks_of[j]
            orig = reference(h, N_EVAL_POINTS, seed) if reference is not None else None
            gt, n_tris = (cloud[:, :3], None) if orig is None else orig
            pred = to_hairstyle(g, hairstyle_id=h.ident.hairstyle_id)
            row = _score(h, g, pred, gt, n_tris, seed, picks, floor, baseline, draws_of[j], cfg)
            row["reference"] = "cloud" if orig is None else "source"
            rows.append(row)
            rows_file.write(json.dumps(row, default=lambda x: x.item()) + "\n")
            rows_file.flush()
            if len(sheet) < SHEET_ROWS:
                picked = {k: find_hairstyle(pool_shards, v) for k, v in picks.items()}
                sheet.append(_sheet_row(h, pred, picked))
                drawn = [
                    ("truth", h.points, h.card_length),
                    ("model", pred.points, pred.card_length),
                ]
                roots.append((_source_name(h), cloud[:, :3], drawn))
        t0 = time.perf_counter()
    rows_file.close()
    table = (
        pa.Table.from_pylist(rows)
        if rows
        else pa.table({"hairstyle_id": pa.array([], pa.string())})
    )
    write_table(table, out / "per_hairstyle.parquet")
    metrics = summarize(rows, seconds, cfg.sample)
    write_json(metrics if clock is None else without_clock(metrics), out / "metrics.json")
    if clock is not None:  # the clock's figures, outside the (reproducible) output
        Path(clock).mkdir(parents=True, exist_ok=True)
        write_json(metrics, Path(clock) / "metrics.json")
    if sheet:
        from pipeline.dataset.render import render_grid, render_roots

        render_grid(sheet, out / "contact_sheet.png")
        render_roots(roots, out / "roots.png")
    return metrics


def _score(h, g, pred, gt, n_tris, seed, picks, floor, baseline, draws, cfg: EvalConfig) -> dict:
    """One test hairstyle's row: the model (a failed sample scored worst) and the
    baselines against the reference points ``gt``."""
    failed = failure_of(g)
    row = {
        "hairstyle_id": h.ident.hairstyle_id,
        "source": h.ident.source,
        "cards_true": len(h.card_length),
        "cards_pred": len(g.card_length),
        "points_true": len(h.points),
        "points_pred": len(g.points),
        "tokens": g.n_tokens,
        "ended": g.ended,
        "failed": failed,
        # cards the copy rule cut and left out (SampleConfig.copy_points)
        "copies": g.events["copy"],
        **{f"{k}_id": v for k, v in picks.items()},
        "tokens_per_triangle": (len(h.points) + len(h.card_length) + 1) / n_tris
        if n_tris
        else None,
    }
    scored = {
        "floor": mesh_points(floor(h), N_EVAL_POINTS, seed),
        "retrieval": baseline[picks["retrieval"]],
    }
    names = cfg.metrics
    if failed is None:
        scored["model"] = mesh_points(pred, N_EVAL_POINTS, seed + 1)
        if cfg.card_level:
            cards = card_metrics(_card_clouds(pred, seed), _card_clouds(h, seed), seed=seed)
            row.update({f"model_{k}": v for k, v in cards.items()})
    else:
        row.update({f"model_{k}": WORST[k] for k in names})
        if cfg.card_level:
            row.update({f"model_card_{k}": v for k, v in WORST.items()})
    for method, pts in scored.items():
        m = all_metrics(pts, gt, seed=seed, names=names)
        row.update({f"{method}_{k}": v for k, v in m.items()})
    chance = [all_metrics(baseline[d], gt, seed=seed, names=names) for d in draws]
    row.update({f"random_train_{k}": float(np.mean([m[k] for m in chance])) for k in names})
    return row


def _source_name(h: rec.Hairstyle) -> str:
    """The file name of a hairstyle's source character."""
    return h.ident.source.rsplit("/", 1)[-1]


def _sheet_row(truth: rec.Hairstyle, pred: rec.Hairstyle, picks: dict) -> list:
    """Truth (front, side), model (front, side), retrieval and random (front)."""

    def cell(label, h, view):
        if h is None:
            return None
        m = build_mesh(h.points, h.width, h.thickness, h.card_length)
        return (f"{label} ({len(h.card_length)} cards)", m.vertices, m.faces, m.face_card, view)

    name = _source_name(truth)
    return [
        cell(f"{name}: truth", truth, "front"),
        cell("truth", truth, "side"),
        cell("model", pred, "front"),
        cell("model", pred, "side"),
        cell("retrieval", picks["retrieval"], "front"),
        cell("random train", picks["random_train"], "front"),
    ]


def stage_main() -> None:
    """The DVC ``evaluate`` stage (no source files: the stored clouds are the reference)."""
    logging.basicConfig(level=logging.INFO)
    p = load_params()
    metrics = evaluate(
        model_path(p.train.out),
        p.shards.out,
        p.pointclouds.out,
        p.evaluate.out,
        cfg=EvalConfig.from_params(p.evaluate),
        clock=p.evaluate.clock,
    )
    write_json(without_clock(metrics), p.evaluate.metrics)


def main(argv: list[str] | None = None, *, reference_for=None) -> int:
    """animehair evaluate --checkpoint CKPT --shards DIR --out DIR [--input-dir DIR]

    ``reference_for(input_dir, params)`` makes the reference of ``--input-dir`` (the
    entry point that composes the data path passes it)."""
    defaults = load_params().evaluate
    ap = argparse.ArgumentParser(prog="animehair evaluate", description=__doc__)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--shards", required=True)
    ap.add_argument("--pointclouds")
    ap.add_argument("--input-dir", help="folder of the source characters (for the original meshes)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-hairstyles", type=int, default=defaults.max_hairstyles)
    ap.add_argument("--max-tokens", type=int, default=defaults.max_tokens)
    ap.add_argument("--temperature", type=float, default=defaults.temperature)
    ap.add_argument("--split", default="test")
    ap.add_argument(
        "--train-shards",
        help="the build whose train split the baselines draw from (default: --shards)",
    )
    ap.add_argument("--train-pointclouds", help="its point clouds (default: beside it)")
    official = ap.add_argument_group("the official CHARM network (a released checkpoint)")
    official.add_argument("--shape-vae", help="shapevae-256.ckpt, where CKPT lacks the encoder")
    official.add_argument(
        "--config", help="the official model config: infer.yml, or a JSON of its kwargs"
    )
    args = ap.parse_args(argv)
    clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(args.shards)
    train_from = None
    if args.train_shards:
        train_clouds = args.train_pointclouds or default_clouds(args.train_shards)
        train_from = (Path(args.train_shards), Path(train_clouds))
    e = replace(
        defaults,
        max_hairstyles=args.max_hairstyles,
        max_tokens=args.max_tokens,
        temperature=args.temperature,
    )
    reference = None
    if args.input_dir:
        if reference_for is None:
            raise SystemExit("--input-dir needs the animehair command (it reads the sources)")
        reference = reference_for(args.input_dir, load_params())
    metrics = evaluate(
        args.checkpoint,
        args.shards,
        clouds,
        args.out,
        cfg=EvalConfig.from_params(e, split=args.split),
        reference=reference,
        train_from=train_from,
        official={"shape_vae": args.shape_vae, "config": args.config}
        if args.shape_vae or args.config
        else None,
    )
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
