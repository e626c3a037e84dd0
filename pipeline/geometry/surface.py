"""Uniform surface samples of triangle meshes, with stable per-hairstyle seeds.

trimesh's area-weighted sampler (random barycentric points in faces drawn by area, one
seeded generator), to the bit, without its per-mesh overhead: a Trimesh object, the
edge vectors of every face where only the sampled ones are needed. Each point takes its
triangle's unit normal (trimesh's face normals), so no neighbourhood estimate is needed.
``tests/pipeline/test_surface.py`` checks the samples against trimesh's own.
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.arrays import cross_columns

#: trimesh's zero tolerance of a cross product's length (trimesh.constants.tol.zero)
TOL_ZERO = np.finfo(np.float64).resolution * 100


def seed_of(hairstyle_id: str, seed: int) -> int:
    """A per-hairstyle seed, stable across runs and partitions.

    ``hairstyle_id`` is ``h`` + hex digits (:func:`stages.extract.hairstyle_id`).
    """
    return (int(hairstyle_id[1:9], 16) ^ seed) & 0x7FFFFFFF


def lower_bound(sorted_values: np.ndarray, needles: np.ndarray) -> np.ndarray:
    """``np.searchsorted(sorted_values, needles)`` (side "left": the first index whose
    value is >= the needle), the needles searched in increasing order.

    numpy searches each needle alone, a binary search from the whole range with a cache
    miss and a mispredicted branch per step, unless the needles come sorted: then it
    starts each search from the last one's answer, so sorting the needles, searching them
    in order and putting the answers back in place is faster; the answers are the same.
    """
    x = np.asarray(needles)
    order = np.argsort(x)
    found = np.empty(len(x), dtype=np.intp)
    found[order] = np.searchsorted(sorted_values, x[order])
    return found


def sample_surface(
    vertices: np.ndarray, faces: np.ndarray, n: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly on the surface, with the sampled triangles' unit normals.

    The same values as ``trimesh.sample.sample_surface(mesh, n, seed=seed)`` and
    ``mesh.face_normals[face_index]`` (trimesh 4-5): the same draws from one
    ``default_rng(seed)`` and the same floating-point operations.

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
    # one contiguous array per coordinate and per corner (numpy's row-wise work on
    # (f, 3) arrays is several times slower); sums run left to right as numpy's row
    # sums of three do, so every value is trimesh's
    x, y, z = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T)
    f0, f1, f2 = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).T)
    corner = [(x[f], y[f], z[f]) for f in (f0, f1, f2)]
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = corner
    # trimesh's cross product of the edges 0->1 and 1->2, its face areas
    cx, cy, cz = cross_columns((x1 - x0, y1 - y0, z1 - z0), (x2 - x1, y2 - y1, z2 - z1))
    length = np.sqrt((cx * cx + cy * cy) + cz * cz)
    weight_cum = np.cumsum(length / 2.0)

    rng = np.random.default_rng(seed)
    face = lower_bound(weight_cum, rng.random(n) * weight_cum[-1])
    lengths = rng.random((n, 2))
    fold = (lengths[:, 0] + lengths[:, 1] > 1.0)[:, None]  # outside the triangle: fold it in
    l1, l2 = np.abs(np.where(fold, lengths - 1.0, lengths)).T
    points = np.empty((n, 3))
    for j, (c0, c1, c2) in enumerate(zip(*corner, strict=True)):
        o = c0[face]
        points[:, j] = ((c1[face] - o) * l1 + (c2[face] - o) * l2) + o
    # trimesh's unit face normals (zero for a face of no area, which is never drawn)
    norm = length[face]
    valid = norm > TOL_ZERO
    norm[valid] **= -1
    normals = np.stack([cx[face], cy[face], cz[face]], axis=1) * norm[:, None]
    normals[~valid] = 0.0
    return points, normals


def sample_points(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` surface points without normals, (n, 3) float64."""
    return sample_surface(vertices, faces, n, seed)[0]
