"""The official ``hair_reform.ply``: a hairstyle's surface cloud in [-0.5, 0.5] with its
normals, read as the network's condition and written by ``export --format charm``
(open3d; apart from :mod:`model.charm_io`, so that the GPU run never imports it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from model.charm_config import CLOUD_POINTS
from model.charm_data import official_cloud
from model.charm_io import CheckpointError


def read_cloud(path: str | Path, n_points: int = CLOUD_POINTS) -> torch.Tensor:
    """A ``hair_reform.ply`` (xyz in [-0.5, 0.5] with normals) as the network's condition:
    (1, n, 6), xyz times 2, the first ``n_points`` points in file order."""
    import open3d as o3d

    pcd = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pcd.points, dtype=np.float32)
    if len(pts) == 0:
        raise CheckpointError(f"{path}: no points")
    if not pcd.has_normals():
        raise CheckpointError(f"{path}: the points have no normals")
    nrm = np.asarray(pcd.normals, dtype=np.float32)
    cloud = official_cloud(np.concatenate([pts, nrm], axis=1)[:n_points])
    return torch.from_numpy(np.ascontiguousarray(cloud))[None]


def write_cloud(path: str | Path, points: np.ndarray, normals: np.ndarray) -> Path:
    """A ``hair_reform.ply``: points in [-0.5, 0.5] and their normals, binary PLY."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
    pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    path = Path(path)
    o3d.io.write_point_cloud(str(path), pcd, write_ascii=False)
    return path
