"""Point clouds: surface samples with normals of each accepted hairstyle.

The surface is the mesh rebuilt from the control points (docs/architecture.md), so the
model is conditioned on exactly what the representation can express.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from pipeline.dataset import arrow
from pipeline.dataset import records as rec
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import sample_surface, seed_of
from pipeline.run.errors import stage_entry
from pipeline.run.executor import map_tasks, task_stream
from pipeline.run.io import atomic_path, parquet_options, reset_dir
from pipeline.run.layout import cloud_path, shard_files
from pipeline.run.params import Params, PointcloudsParams, load_params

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
    """The point clouds of one row group of one shard (one output file): the group read
    from the shard file (``src``, ``row_group``), or its rows as they were written
    (``rows``, :func:`cloud_stream`)."""

    out: str
    params: PointcloudsParams
    src: str = ""
    row_group: int = 0
    rows: pa.Table | None = None


def _cloud_table(rows: list[rec.Hairstyle], p: PointcloudsParams) -> pa.Table:
    clouds = [hairstyle_pointcloud(h, p) for h in rows]
    return pa.Table.from_arrays(
        [
            arrow.array([h.ident.hairstyle_id for h in rows], pa.string()),
            arrow.array([h.split for h in rows], pa.string()),
            rec.list_array([c[0] for c in clouds], pa.float32()),
            rec.list_array([c[1] for c in clouds], pa.float32()),
        ],
        schema=schemas.POINTCLOUD_SCHEMA,
    )


def cloud_part(task: CloudTask) -> int:
    """Point clouds of one shard row group, sampled in small batches, written as one
    row group in the shard's row order."""
    group = task.rows
    if group is None:
        src = schemas.open_parquet(task.src, schemas.HAIRSTYLE_SCHEMA)
        group = schemas.read_row_group(
            src, task.row_group, schemas.HAIRSTYLE_SCHEMA, where=task.src
        )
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
        CloudTask(str(cloud_path(out_dir, si, g)), params.pointclouds, str(shard), g)
        for si, shard in enumerate(shard_files(Path(shards_root).resolve()))
        for g in range(pq.ParquetFile(shard).num_row_groups)
    ]
    return sum(map_tasks(cloud_part, tasks, execution=params.execution, desc="pointclouds"))


#: a row group's clouds before its shard's place among the shards is known
PENDING_PREFIX = ".pending-"


@contextmanager
def cloud_stream(shards_root: str | Path, out_dir: str | Path, params: Params):
    """The point clouds of each shard row group as the shards pass writes it: yields the
    ``on_group`` of :func:`stages.shards.build_shards`. The same files as
    :func:`build_pointclouds` run after the shards, but the workers sample while the
    driver writes shards, the report and the dataset card, instead of waiting for them.

    A group's file is named by its shard's index among all shards (:func:`cloud_path`),
    known only when the last shard is written; each file waits under a pending name
    until then.
    """
    out_dir = reset_dir(out_dir)
    pending: list[tuple[Path, int, Path]] = []  # (shard, row group, pending file)

    def on_group(shard: Path, group: int, rows: pa.Table) -> None:
        tmp = out_dir / f"{PENDING_PREFIX}{shard.stem}-{group:05d}.parquet"
        pending.append((shard, group, tmp))
        # its own buffers: a slice would send the whole table it was cut from
        stream.submit(CloudTask(str(tmp), params.pointclouds, rows=rows.combine_chunks()))

    with task_stream(cloud_part, execution=params.execution, desc="pointclouds") as stream:
        yield on_group
    index = {s.resolve(): i for i, s in enumerate(shard_files(Path(shards_root)))}
    for shard, group, tmp in pending:
        tmp.replace(cloud_path(out_dir, index[shard.resolve()], group))


@stage_entry("pointclouds")
def main() -> None:
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    build_pointclouds(params.shards.out, params.pointclouds.out, params)


if __name__ == "__main__":
    main()
