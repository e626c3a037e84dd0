"""``animehair sample``: one hairstyle generated from a point cloud, as a mesh and its
control points. The sampler is :mod:`model.sample`; this is its command line, with the
readers of point-cloud files (open3d for .ply)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from model.sample import SampleConfig, generate, quantize_int8, to_hairstyle


def main(argv: list[str] | None = None) -> int:
    """animehair sample --checkpoint CKPT (--pointcloud F | --shards DIR --id ID) --out OUT.glb"""
    from model import checkpoint
    from pipeline.dataset.export import export_mesh, hairstyle_mesh

    ap = argparse.ArgumentParser(prog="animehair sample", description=main.__doc__)
    ap.add_argument("--checkpoint", required=True)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--pointcloud", help=".npy/.npz/.ply of points (+ normals) in normalized units"
    )
    src.add_argument(
        "--shards", help="shards folder; with --id, condition on that hairstyle's cloud"
    )
    ap.add_argument("--id", help="hairstyle id (with --shards)")
    ap.add_argument("--pointclouds", help="point-cloud folder (default: beside the shards)")
    ap.add_argument(
        "--out", required=True, help="mesh file (.glb/.obj/.ply); control points go beside it"
    )
    ap.add_argument(
        "--temperature", type=float, help="0: greedy (default: the sampler's; official: 0)"
    )
    ap.add_argument("--top-k", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-cache", action="store_true")
    ap.add_argument("--int8", action="store_true", help="int8 linear weights (faster on a CPU)")
    ap.add_argument("--max-tokens", type=int, help="token limit (default: the network's)")
    official = ap.add_argument_group("the official CHARM network (a released checkpoint)")
    official.add_argument("--shape-vae", help="shapevae-256.ckpt, where CKPT lacks the encoder")
    official.add_argument(
        "--config", help="the official model config: infer.yml, or a JSON of its kwargs"
    )
    args = ap.parse_args(argv)
    if args.config or args.shape_vae or not checkpoint.is_project_checkpoint(args.checkpoint):
        return sample_official(args)
    args.max_tokens = args.max_tokens or SampleConfig.max_tokens
    if args.temperature is None:
        args.temperature = SampleConfig.temperature
    model, tcfg, _ = checkpoint.load(args.checkpoint)
    if args.int8:
        model = quantize_int8(model)
    cloud = _load_cloud(args, tcfg.model.condition.n_points)
    scfg = dataclasses.replace(
        SampleConfig(),
        temperature=args.temperature,
        top_k=args.top_k,
        seed=args.seed,
        use_cache=not args.no_cache,
        max_tokens=args.max_tokens,
    )
    g = generate(model, torch.from_numpy(cloud)[None], scfg)[0]
    h = to_hairstyle(g)
    out = Path(args.out)
    export_mesh(hairstyle_mesh(h), out)
    write_control_points(h, out.with_suffix(".parquet"))
    print(  # noqa: T201
        json.dumps(
            {
                "cards": len(g.card_length),
                "points": len(g.points),
                "tokens": g.n_tokens,  # noqa: T201
                "events": g.events,
                "mesh": str(out),
            }
        )
    )
    return 0


def sample_official(args) -> int:
    """The released CHARM checkpoint through the official network and rules: greedy by
    default, a ``hair_reform.ply`` in, the official ``hair.json`` (or a mesh) out."""
    from model.charm_generate import generate as generate_official
    from model.charm_io import hair_json, load_network
    from model.charm_ply import read_cloud

    if not args.pointcloud or Path(args.pointcloud).suffix.lower() != ".ply":
        raise SystemExit("animehair sample: the official network reads --pointcloud FILE.ply")
    net = load_network(args.checkpoint, shape_vae=args.shape_vae, config=args.config)
    g = generate_official(
        net,
        read_cloud(args.pointcloud),
        max_seq_len=args.max_tokens,
        temperature=args.temperature or 0.0,  # greedy by default, as the official infer.py
        seed=args.seed,
    )
    strands = g.strands()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".json":
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(json.dumps(hair_json(strands)))
        tmp.replace(out)
    else:
        from pipeline.dataset.export import export_mesh
        from pipeline.geometry.cards import build_mesh

        rows = np.concatenate(strands) if strands else np.zeros((0, 5))
        mesh = build_mesh(rows[:, :3], rows[:, 3], rows[:, 4], [len(s) for s in strands])
        export_mesh(mesh, out)
    ended = "eos" if not g.not_eos.all() else "limit"
    summary = {"strands": len(strands), "points": int(sum(map(len, strands))), "steps": len(g.mos)}
    print(json.dumps({**summary, "ended": ended, "out": str(out)}))  # noqa: T201
    return 0


def write_control_points(h, path: Path) -> Path:
    """The sample as one HAIRSTYLE_SCHEMA row (same schema as the shards)."""
    from pipeline.dataset.records import hairstyles_to_table
    from pipeline.run.io import write_table

    return write_table(hairstyles_to_table([h]), path)


def _load_cloud(args, n_points: int) -> np.ndarray:
    rng = np.random.default_rng(args.seed)
    if args.pointcloud:
        path = Path(args.pointcloud)
        if path.suffix == ".ply":
            import open3d as o3d

            pcd = o3d.io.read_point_cloud(str(path))
            pts, nrm = np.asarray(pcd.points), np.asarray(pcd.normals)
            if len(nrm) != len(pts):
                pcd.estimate_normals()
                nrm = np.asarray(pcd.normals)
            arr = np.concatenate([pts, nrm], axis=1)
        else:
            data = np.load(path)
            arr = data[data.files[0]] if hasattr(data, "files") else data
            if arr.shape[1] == 3:
                arr = np.concatenate([arr, np.zeros_like(arr)], axis=1)
    else:
        from pipeline.dataset.readers import find_cloud
        from pipeline.run.layout import default_clouds

        clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(Path(args.shards))
        arr = find_cloud(clouds, args.id)
    pick = rng.choice(len(arr), size=min(n_points, len(arr)), replace=False)
    return arr[pick].astype(np.float32)


if __name__ == "__main__":
    raise SystemExit(main())
