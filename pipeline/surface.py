"""Uniform surface samples of triangle meshes, with stable per-hairstyle seeds.

trimesh's area-weighted sampler (random barycentric points in faces drawn by area); each
point takes its triangle's normal, so no neighbourhood estimate is needed.
"""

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
    """``n`` points uniformly on the surface, with the sampled triangles' unit normals.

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
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points), mesh.face_normals[face]


def sample_points(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` surface points without normals, (n, 3) float64."""
    return sample_surface(vertices, faces, n, seed)[0]
