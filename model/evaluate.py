"""Evaluation on the test split: generate from each point cloud, score the geometry.

For every test hairstyle:
- the prediction: sampled from the model conditioned on the hairstyle's point cloud,
  rebuilt as a mesh, 10,000 surface points;
- the ground truth: 10,000 surface points of the original hair mesh (its valid cards,
  re-read from the source file under ``input_dir``), or of the stored point cloud when the
  source is not available;
- the representation's own loss: ground truth -> tokens -> mesh against the same points;
- the metrics of :mod:`model.metrics`, global and card-level; cards predicted vs true.
Writes ``metrics.json`` (means, medians, failure counts, timing), ``per_hairstyle.parquet``
and ``contact_sheet.png`` (ground truth beside prediction, each card its own colour).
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

from model import checkpoint
from model.metrics import all_metrics, card_metrics
from model.sample import SampleConfig, generate, to_hairstyle
from model.tokenizer import decode_points, encode_points
from pipeline import records as rec
from pipeline.cards import build_mesh
from pipeline.io import write_json, write_table
from pipeline.layout import default_clouds, model_path
from pipeline.params import EvaluateParams, load_params
from pipeline.readers import find_cloud, iter_hairstyles
from pipeline.surface import sample_points, seed_of

log = logging.getLogger(__name__)

#: reference(hairstyle, n, seed) -> (points (n, 3), triangles of the original) or None
Reference = Callable[[rec.Hairstyle, int, int], "tuple[np.ndarray, int] | None"]

N_EVAL_POINTS = 10_000
CARD_POINTS = 256


@dataclass(frozen=True)
class EvalConfig:
    max_hairstyles: int
    split: str
    seed: int
    sample: SampleConfig

    @classmethod
    def from_params(cls, e: EvaluateParams, *, split: str = "test") -> EvalConfig:
        sample = SampleConfig(temperature=e.temperature, max_tokens=e.max_tokens, seed=e.seed)
        return cls(max_hairstyles=e.max_hairstyles, split=split, seed=e.seed, sample=sample)


def _card_clouds(h: rec.Hairstyle, seed: int) -> list[np.ndarray]:
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    out = []
    for c in range(len(h.card_length)):
        f = mesh.faces[mesh.face_card == c]
        used, inv = np.unique(f, return_inverse=True)
        if len(f) == 0:
            continue
        out.append(sample_points(mesh.vertices[used], inv.reshape(-1, 3), CARD_POINTS, seed + c))
    return out


def quantized(h: rec.Hairstyle, tok) -> rec.Hairstyle:
    """Ground truth through the tokenizer and back."""
    v = decode_points(encode_points(h.points, h.width, h.thickness, tok), tok)
    return replace(h, points=v[:, :3], width=v[:, 3], thickness=v[:, 4])


def evaluate(
    ckpt: str | Path,
    shard_dir: str | Path,
    cloud_dir: str | Path,
    out: str | Path,
    *,
    cfg: EvalConfig,
    reference: Reference | None = None,
) -> dict:
    """Score the model on ``cfg.split`` of a shards root; ``reference(h, n, seed)`` gives
    ``(points, n_triangles)`` of the original mesh, or None (then the stored cloud)."""
    from pipeline.render import render_sheet

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model, tcfg, _ = checkpoint.load(ckpt)
    tok = tcfg.model.tokenizer
    tests = list(itertools.islice(iter_hairstyles(shard_dir, split=cfg.split), cfg.max_hairstyles))
    rows, sheet, failures = [], [], {"no_cards": 0, "max_tokens": 0, "no_source": 0}
    t_total = 0.0
    for h in tests:
        t0 = time.perf_counter()
        seed = seed_of(h.ident.hairstyle_id, cfg.seed)
        cloud = find_cloud(cloud_dir, h.ident.hairstyle_id)
        rng = np.random.default_rng(seed)
        pick = rng.choice(
            len(cloud), size=min(tcfg.model.condition.n_points, len(cloud)), replace=False
        )
        cond = torch.from_numpy(cloud[pick].astype(np.float32))[None]
        g = generate(model, cond, replace(cfg.sample, seed=seed), input_points=[cloud[:, :3]])[0]
        elapsed = time.perf_counter() - t0
        t_total += elapsed
        orig = reference(h, N_EVAL_POINTS, seed) if reference is not None else None
        if orig is None:
            failures["no_source"] += 1
            gt_pts, n_tris = cloud[:, :3], None
        else:
            gt_pts, n_tris = orig
        q = quantized(h, tok)
        qm = build_mesh(q.points, q.width, q.thickness, q.card_length)
        row = {
            "hairstyle_id": h.ident.hairstyle_id,
            "source": h.ident.source,
            "cards_true": len(h.card_length),
            "cards_pred": len(g.card_length),
            "points_true": len(h.points),
            "points_pred": len(g.points),
            "tokens": g.n_tokens,
            "seconds": elapsed,
            **{
                f"repr_{k}": v
                for k, v in all_metrics(
                    sample_points(qm.vertices, qm.faces, N_EVAL_POINTS, seed), gt_pts, seed=seed
                ).items()
            },
            "repr_tokens_per_triangle": (len(h.points) + len(h.card_length) + 1) / n_tris
            if n_tris
            else None,
        }
        if g.n_tokens >= cfg.sample.max_tokens:
            failures["max_tokens"] += 1
        if len(g.card_length) == 0:
            failures["no_cards"] += 1
            rows.append(row)
            continue
        pred = to_hairstyle(g, hairstyle_id=h.ident.hairstyle_id)
        pm = build_mesh(pred.points, pred.width, pred.thickness, pred.card_length)
        pred_pts = sample_points(pm.vertices, pm.faces, N_EVAL_POINTS, seed + 1)
        row.update(all_metrics(pred_pts, gt_pts, seed=seed))
        row.update(card_metrics(_card_clouds(pred, seed), _card_clouds(h, seed), seed=seed))
        rows.append(row)
        gm = build_mesh(h.points, h.width, h.thickness, h.card_length)
        sheet.append(
            (
                f"{h.ident.source}: truth ({len(h.card_length)} cards)",
                gm.vertices,
                gm.faces,
                gm.face_card,
            )
        )
        sheet.append(
            (f"prediction ({len(g.card_length)} cards)", pm.vertices, pm.faces, pm.face_card)
        )
    table = (
        pa.Table.from_pylist(rows)
        if rows
        else pa.table({"hairstyle_id": pa.array([], pa.string())})
    )
    write_table(table, out / "per_hairstyle.parquet")
    metrics = summarize(rows, failures, t_total)
    write_json(metrics, out / "metrics.json")
    if sheet:
        render_sheet(
            sheet, out / "contact_sheet.png", views=("front", "side", "back", "top"), dpi=70
        )
    return metrics


METRIC_KEYS = (
    "chamfer",
    "emd",
    "hausdorff",
    "voxel_iou",
    "card_chamfer",
    "card_emd",
    "card_hausdorff",
    "card_voxel_iou",
    "repr_chamfer",
    "repr_emd",
    "repr_hausdorff",
    "repr_voxel_iou",
    "repr_tokens_per_triangle",
    "cards_true",
    "cards_pred",
    "tokens",
    "seconds",
)


def summarize(rows: list[dict], failures: dict, seconds: float) -> dict:
    out: dict = {
        "hairstyles": len(rows),
        "failures": failures,
        "seconds_per_hairstyle": seconds / max(len(rows), 1),
    }
    for k in METRIC_KEYS:
        vals = np.array([r[k] for r in rows if r.get(k) is not None], dtype=np.float64)
        vals = vals[np.isfinite(vals)]
        if len(vals):
            out[k] = {"mean": float(vals.mean()), "median": float(np.median(vals))}
    return out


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
    )
    write_json(metrics, p.evaluate.metrics)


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
    args = ap.parse_args(argv)
    clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(args.shards)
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
    )
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
