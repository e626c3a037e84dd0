"""Uniform surface samples of triangle meshes (open3d), with stable per-hairstyle seeds."""

from __future__ import annotations

import numpy as np


def seed_of(hairstyle_id: str, seed: int) -> int:
    """A per-hairstyle seed, stable across runs and partitions.

    ``hairstyle_id`` is ``h`` + hex digits (:func:`stages.extract.hairstyle_id`).
    """
    return (int(hairstyle_id[1:9], 16) ^ seed) & 0x7FFFFFFF


def sample_surface(
    vertices: np.ndarray, faces: np.ndarray, n: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly on the surface, with the sampled triangles' normals.

    Parameters
    ----------
    vertices : (v, 3) float64
    faces : (f, 3) int
    n : int
    seed : int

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


def sample_points(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` surface points without normals, (n, 3) float64."""
    return sample_surface(vertices, faces, n, seed)[0]
