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
import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch

import schemas
from model import checkpoint
from model.metrics import all_metrics, card_metrics
from model.sample import SampleConfig, generate, to_hairstyle
from model.tokenizer import decode_points, encode_points
from pipeline import records as rec
from pipeline.cards import build_mesh
from pipeline.io import write_json, write_table
from stages.pointclouds import find_cloud, sample_surface, seed_of

log = logging.getLogger(__name__)

N_EVAL_POINTS = 10_000
CARD_POINTS = 256


@dataclass(frozen=True)
class EvalConfig:
    max_hairstyles: int = 4
    split: str = "test"
    seed: int = 0
    sample: SampleConfig = SampleConfig(temperature=0.0, max_tokens=3000)


def _surface(vertices, faces, n, seed):
    return sample_surface(vertices, faces, n, seed)[0]


def _card_clouds(h: rec.Hairstyle, seed: int) -> list[np.ndarray]:
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    out = []
    for c in range(len(h.card_length)):
        f = mesh.faces[mesh.face_card == c]
        used, inv = np.unique(f, return_inverse=True)
        if len(f) == 0:
            continue
        out.append(_surface(mesh.vertices[used], inv.reshape(-1, 3), CARD_POINTS, seed + c))
    return out


def original_mesh(source: Path, params):
    """Valid-card triangles of the source file (through extract -> units), or None."""
    from stages.extract import extract_file
    from stages.merge import merge_mesh
    from stages.split import split_components
    from stages.units import valid_card_faces

    if not source.exists():
        return None
    mesh = extract_file(source, source.name, params.extract)
    if not hasattr(mesh, "faces"):
        return None
    comps = split_components(merge_mesh(mesh, params.merge))
    return (
        comps.vertices,
        valid_card_faces(comps, min_rings=params.units.min_rings),
        len(mesh.faces),
    )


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
    input_dir: str | Path | None = None,
    cfg: EvalConfig = EvalConfig(),
    params=None,
) -> dict:
    from pipeline.params import Params
    from pipeline.render import render_sheet

    params = params or Params()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model, tcfg, _ = checkpoint.load(ckpt)
    tok = tcfg.model.tokenizer
    shard_dir = Path(shard_dir)
    files = sorted(shard_dir.glob("shard-*.parquet")) or sorted(
        (shard_dir / "shards").glob("shard-*.parquet")
    )
    tests = []
    for f in files:
        for h in rec.hairstyles_from_table(schemas.read_table(f, schemas.HAIRSTYLE_SCHEMA)):
            if h.split == cfg.split and len(tests) < cfg.max_hairstyles:
                tests.append(h)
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
        orig = original_mesh(Path(input_dir) / h.ident.source, params) if input_dir else None
        if orig is None:
            failures["no_source"] += 1
            gt_pts, n_tris = cloud[:, :3], None
        else:
            gt_pts = _surface(orig[0], orig[1], N_EVAL_POINTS, seed)
            n_tris = orig[2]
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
                    _surface(qm.vertices, qm.faces, N_EVAL_POINTS, seed), gt_pts, seed=seed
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
        pred_pts = _surface(pm.vertices, pm.faces, N_EVAL_POINTS, seed + 1)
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
    from pipeline.params import load_params

    logging.basicConfig(level=logging.INFO)
    p = load_params()
    e = p.evaluate
    cfg = EvalConfig(
        max_hairstyles=e.max_hairstyles,
        sample=SampleConfig(temperature=e.temperature, max_tokens=e.max_tokens, seed=e.seed),
    )
    metrics = evaluate(
        Path(p.train.out) / "model.safetensors",
        Path(p.shards.out) / "shards",
        p.pointclouds.out,
        e.out,
        input_dir=p.input.dir,
        cfg=cfg,
        params=p,
    )
    write_json(metrics, Path("metrics") / "evaluate.json")


def main(argv: list[str] | None = None) -> int:
    """animehair evaluate --checkpoint CKPT --shards DIR --out DIR [--input-dir DIR]"""
    from model.train import default_clouds

    ap = argparse.ArgumentParser(prog="animehair evaluate", description=__doc__)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--shards", required=True)
    ap.add_argument("--pointclouds")
    ap.add_argument("--input-dir", help="folder of the source characters (for the original meshes)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-hairstyles", type=int, default=EvalConfig.max_hairstyles)
    ap.add_argument("--max-tokens", type=int, default=3000)
    ap.add_argument("--temperature", type=float, default=0.0)
    ap.add_argument("--split", default="test")
    args = ap.parse_args(argv)
    clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(Path(args.shards))
    cfg = EvalConfig(
        max_hairstyles=args.max_hairstyles,
        split=args.split,
        sample=SampleConfig(temperature=args.temperature, max_tokens=args.max_tokens),
    )
    metrics = evaluate(
        args.checkpoint, args.shards, clouds, args.out, input_dir=args.input_dir, cfg=cfg
    )
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
