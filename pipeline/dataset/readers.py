"""Reading a shards root back: hairstyles by split or id, point clouds by id."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import schemas
from pipeline.dataset import records as rec
from pipeline.run.errors import UserError, nearest
from pipeline.run.layout import cloud_files, shard_files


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
    ids = [
        i
        for p in shard_files(root)
        for i in pq.read_table(p, columns=["hairstyle_id"]).column(0).to_pylist()
    ]
    raise UserError(f"no hairstyle {hairstyle_id!r} in {root}{nearest(hairstyle_id, ids)}")


def find_clouds(cloud_dir: str | Path, hairstyle_ids) -> dict[str, np.ndarray]:
    """(n, 6) points and normals of each of ``hairstyle_ids`` from a point-cloud folder,
    every file read at most once, and no more files than it takes to find them all."""
    wanted = set(hairstyle_ids)
    out: dict[str, np.ndarray] = {}
    for path in cloud_files(cloud_dir):
        if len(out) == len(wanted):
            break
        table = schemas.read_table(path, schemas.POINTCLOUD_SCHEMA)
        hit = table.filter(pc.is_in(table.column("hairstyle_id"), pa.array(sorted(wanted))))
        points, normals = hit.column("points"), hit.column("normals")
        for i, hid in enumerate(hit.column("hairstyle_id").to_pylist()):
            pts = np.asarray(points[i].values).reshape(-1, 3)
            nrm = np.asarray(normals[i].values).reshape(-1, 3)
            out[hid] = np.concatenate([pts, nrm], axis=1)
    if missing := wanted - out.keys():
        raise UserError(f"no point cloud for {sorted(missing)!r} in {cloud_dir}")
    return out


def find_cloud(cloud_dir: str | Path, hairstyle_id: str) -> np.ndarray:
    """(n, 6) points and normals of one hairstyle from a point-cloud folder."""
    return find_clouds(cloud_dir, [hairstyle_id])[hairstyle_id]
