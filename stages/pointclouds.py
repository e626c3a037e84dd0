"""Point clouds: surface samples with normals of each accepted hairstyle (open3d).

The surface is the mesh rebuilt from the control points (DESIGN section 5), so the
model is conditioned on exactly what the representation can express.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

import schemas
from pipeline import records as rec
from pipeline.cards import build_mesh
from pipeline.executor import map_tasks
from pipeline.io import reset_dir, write_table
from pipeline.params import Params, PointcloudsParams

log = logging.getLogger(__name__)

STAGE = "pointclouds"


def seed_of(hairstyle_id: str, seed: int) -> int:
    """A per-hairstyle seed, stable across runs and partitions."""
    return (int(hairstyle_id[1:9], 16) ^ seed) & 0x7FFFFFFF


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int):
    """``n`` points uniformly on the surface, with the faces' normals.

    Returns
    -------
    points, normals : (n, 3) float64 each
    """
    try:
        import open3d as o3d
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise RuntimeError("open3d is required to sample point clouds") from exc
    o3d.utility.random.seed(seed)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces.astype(np.int32))
    )
    mesh.compute_triangle_normals()
    pcd = mesh.sample_points_uniformly(number_of_points=n, use_triangle_normal=True)
    return np.asarray(pcd.points), np.asarray(pcd.normals)


def hairstyle_pointcloud(h: rec.Hairstyle, p: PointcloudsParams):
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    return sample_surface(
        mesh.vertices, mesh.faces, p.n_points, seed_of(h.ident.hairstyle_id, p.seed)
    )


@dataclass(frozen=True)
class CloudTask:
    src: str
    out: str
    params: PointcloudsParams


def cloud_part(task: CloudTask) -> int:
    table = schemas.read_table(task.src, schemas.HAIRSTYLE_SCHEMA)
    rows = rec.hairstyles_from_table(table)
    ids, splits, pts, nrm = [], [], [], []
    for h in rows:
        p, n = hairstyle_pointcloud(h, task.params)
        ids.append(h.ident.hairstyle_id)
        splits.append(h.split)
        pts.append(p)
        nrm.append(n)
    out = pa.Table.from_arrays(
        [
            pa.array(ids, pa.string()),
            pa.array(splits, pa.string()),
            rec.list_array(pts, pa.float32()),
            rec.list_array(nrm, pa.float32()),
        ],
        schema=schemas.POINTCLOUD_SCHEMA,
    )
    write_table(out, task.out)
    return len(rows)


def build_pointclouds(shard_dir: str | Path, out_dir: str | Path, params: Params) -> int:
    shards = sorted(Path(shard_dir).glob("shard-*.parquet"))
    out_dir = reset_dir(out_dir)
    tasks = [
        CloudTask(str(s), str(out_dir / s.name.replace("shard-", "cloud-")), params.pointclouds)
        for s in shards
    ]
    return sum(map_tasks(cloud_part, tasks, execution=params.execution, desc="pointclouds"))


def main() -> None:
    from pipeline.params import load_params
    from stages.shards import SHARDS_DIR

    logging.basicConfig(level=logging.INFO)
    params = load_params()
    build_pointclouds(Path(params.shards.out) / SHARDS_DIR, params.pointclouds.out, params)


if __name__ == "__main__":
    main()
