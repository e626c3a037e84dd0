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
from pipeline.io import reset_dir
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


#: hairstyles sampled and written together (bounds a worker's memory)
CLOUD_BATCH = 16


@dataclass(frozen=True)
class CloudTask:
    src: str
    row_groups: tuple[int, ...]
    out: str
    params: PointcloudsParams


def _cloud_table(rows: list[rec.Hairstyle], p: PointcloudsParams) -> pa.Table:
    clouds = [hairstyle_pointcloud(h, p) for h in rows]
    return pa.Table.from_arrays(
        [
            pa.array([h.ident.hairstyle_id for h in rows], pa.string()),
            pa.array([h.split for h in rows], pa.string()),
            rec.list_array([c[0] for c in clouds], pa.float32()),
            rec.list_array([c[1] for c in clouds], pa.float32()),
        ],
        schema=schemas.POINTCLOUD_SCHEMA,
    )


def cloud_part(task: CloudTask) -> int:
    """Point clouds of some row groups of one shard, written in small batches."""
    import pyarrow.parquet as pq

    from pipeline.io import atomic_path, parquet_options

    src = schemas.open_parquet(task.src, schemas.HAIRSTYLE_SCHEMA)
    out = Path(task.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(out)
    n = 0
    with pq.ParquetWriter(
        tmp, schemas.POINTCLOUD_SCHEMA, **parquet_options(schemas.POINTCLOUD_SCHEMA)
    ) as writer:
        for g in task.row_groups:
            group = schemas.read_row_group(src, g, schemas.HAIRSTYLE_SCHEMA, where=task.src)
            rows = rec.hairstyles_from_table(group.cast(schemas.HAIRSTYLE_SCHEMA))
            # sampled in batches, written as one row group per shard row group
            batches = [
                _cloud_table(rows[i : i + CLOUD_BATCH], task.params)
                for i in range(0, len(rows), CLOUD_BATCH)
            ]
            writer.write_table(
                pa.concat_tables(batches) if batches else _cloud_table([], task.params)
            )
            n += len(rows)
    tmp.replace(out)
    return n


#: row groups of a shard per point-cloud task (one output file each)
GROUPS_PER_TASK = 1


def cloud_name(shard_index: int, row_group: int) -> str:
    """File of the point clouds of one shard row group (readers pair them by this name)."""
    return f"cloud-{shard_index:05d}-{row_group // GROUPS_PER_TASK:05d}.parquet"


def build_pointclouds(shard_dir: str | Path, out_dir: str | Path, params: Params) -> int:
    """One task (and one output file) per row group of every shard, in shard order."""
    import pyarrow.parquet as pq

    shards = sorted(Path(shard_dir).glob("shard-*.parquet"))
    out_dir = reset_dir(out_dir)
    tasks = []
    for si, shard in enumerate(shards):
        groups = list(range(pq.ParquetFile(shard).num_row_groups))
        for ci in range(0, len(groups), GROUPS_PER_TASK):
            out = out_dir / cloud_name(si, ci)
            tasks.append(
                CloudTask(
                    str(shard),
                    tuple(groups[ci : ci + GROUPS_PER_TASK]),
                    str(out),
                    params.pointclouds,
                )
            )
    return sum(map_tasks(cloud_part, tasks, execution=params.execution, desc="pointclouds"))


def main() -> None:
    from pipeline.params import load_params
    from stages.shards import SHARDS_DIR

    logging.basicConfig(level=logging.INFO)
    params = load_params()
    build_pointclouds(Path(params.shards.out) / SHARDS_DIR, params.pointclouds.out, params)


if __name__ == "__main__":
    main()


def find_cloud(cloud_dir: str | Path, hairstyle_id: str) -> np.ndarray:
    """(n, 6) points and normals of one hairstyle from a point-cloud folder."""
    import pyarrow.compute as pc

    for path in sorted(Path(cloud_dir).glob("cloud-*.parquet")):
        table = schemas.read_table(path, schemas.POINTCLOUD_SCHEMA)
        hit = table.filter(pc.equal(table.column("hairstyle_id"), hairstyle_id))
        if hit.num_rows:
            pts = np.asarray(hit.column("points")[0].values).reshape(-1, 3)
            nrm = np.asarray(hit.column("normals")[0].values).reshape(-1, 3)
            return np.concatenate([pts, nrm], axis=1)
    raise KeyError(f"no point cloud for {hairstyle_id!r} in {cloud_dir}")
