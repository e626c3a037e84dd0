"""Point clouds: surface samples with normals of each accepted hairstyle.

The surface is the mesh rebuilt from the control points (DESIGN section 5), so the
model is conditioned on exactly what the representation can express.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from pipeline import records as rec
from pipeline.cards import build_mesh
from pipeline.executor import map_tasks
from pipeline.io import atomic_path, parquet_options, reset_dir
from pipeline.layout import cloud_path, shard_files
from pipeline.params import Params, PointcloudsParams, load_params
from pipeline.surface import sample_surface, seed_of

log = logging.getLogger(__name__)

STAGE = "pointclouds"


def hairstyle_pointcloud(h: rec.Hairstyle, p: PointcloudsParams):
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    return sample_surface(
        mesh.vertices, mesh.faces, p.n_points, seed_of(h.ident.hairstyle_id, p.seed)
    )


#: hairstyles sampled and written together (bounds a worker's memory)
CLOUD_BATCH = 16


@dataclass(frozen=True)
class CloudTask:
    """The point clouds of one row group of one shard (one output file)."""

    src: str
    row_group: int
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
    """Point clouds of one shard row group, sampled in small batches, written as one
    row group in the shard's row order."""
    src = schemas.open_parquet(task.src, schemas.HAIRSTYLE_SCHEMA)
    group = schemas.read_row_group(src, task.row_group, schemas.HAIRSTYLE_SCHEMA, where=task.src)
    rows = rec.hairstyles_from_table(group.cast(schemas.HAIRSTYLE_SCHEMA))
    batches = [
        _cloud_table(rows[i : i + CLOUD_BATCH], task.params)
        for i in range(0, len(rows), CLOUD_BATCH)
    ]
    table = pa.concat_tables(batches) if batches else _cloud_table([], task.params)
    out = Path(task.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(out)
    with pq.ParquetWriter(
        tmp, schemas.POINTCLOUD_SCHEMA, **parquet_options(schemas.POINTCLOUD_SCHEMA)
    ) as writer:
        writer.write_table(table)
    tmp.replace(out)
    return len(rows)


def build_pointclouds(shards_root: str | Path, out_dir: str | Path, params: Params) -> int:
    """One task (and one output file) per row group of every shard, in shard order."""
    out_dir = reset_dir(out_dir)
    tasks = [
        CloudTask(str(shard), g, str(cloud_path(out_dir, si, g)), params.pointclouds)
        for si, shard in enumerate(shard_files(Path(shards_root).resolve()))
        for g in range(pq.ParquetFile(shard).num_row_groups)
    ]
    return sum(map_tasks(cloud_part, tasks, execution=params.execution, desc="pointclouds"))


def main() -> None:
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    build_pointclouds(params.shards.out, params.pointclouds.out, params)


if __name__ == "__main__":
    main()
