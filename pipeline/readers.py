"""Reading a shards root back: hairstyles by split or id, point clouds by id."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.compute as pc

import schemas
from pipeline import records as rec
from pipeline.layout import cloud_files, shard_files


def iter_hairstyles(root: str | Path, *, split: str | None = None) -> Iterator[rec.Hairstyle]:
    """Hairstyles of a shards root in shard order, one row group in memory at a time."""
    for path in shard_files(root):
        pf = schemas.open_parquet(path, schemas.HAIRSTYLE_SCHEMA)
        for g in range(pf.num_row_groups):
            table = schemas.read_row_group(pf, g, schemas.HAIRSTYLE_SCHEMA, where=str(path))
            for h in rec.hairstyles_from_table(table.cast(schemas.HAIRSTYLE_SCHEMA)):
                if split is None or h.split == split:
                    yield h


def find_hairstyle(root: str | Path, hairstyle_id: str) -> rec.Hairstyle:
    """One hairstyle of a shards root by id."""
    for path in shard_files(root):
        table = schemas.read_table(path, schemas.HAIRSTYLE_SCHEMA)
        hit = table.filter(pc.equal(table.column("hairstyle_id"), hairstyle_id))
        if hit.num_rows:
            return rec.hairstyles_from_table(hit)[0]
    raise KeyError(f"hairstyle {hairstyle_id!r} is not in {root}")


def find_cloud(cloud_dir: str | Path, hairstyle_id: str) -> np.ndarray:
    """(n, 6) points and normals of one hairstyle from a point-cloud folder."""
    for path in cloud_files(cloud_dir):
        table = schemas.read_table(path, schemas.POINTCLOUD_SCHEMA)
        hit = table.filter(pc.equal(table.column("hairstyle_id"), hairstyle_id))
        if hit.num_rows:
            pts = np.asarray(hit.column("points")[0].values).reshape(-1, 3)
            nrm = np.asarray(hit.column("normals")[0].values).reshape(-1, 3)
            return np.concatenate([pts, nrm], axis=1)
    raise KeyError(f"no point cloud for {hairstyle_id!r} in {cloud_dir}")
