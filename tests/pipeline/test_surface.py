"""The surface sampler against trimesh's, to the bit, on card meshes and a degenerate face."""

import numpy as np
import trimesh

from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import lower_bound, sample_surface


def _trimesh_samples(vertices, faces, n, seed):
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points), mesh.face_normals[face]


def test_samples_equal_trimesh_to_the_bit():
    rng = np.random.default_rng(3)
    lengths = np.array([7, 12, 4])
    pts = np.cumsum(rng.normal(scale=0.02, size=(lengths.sum(), 3)), axis=0)
    width = rng.uniform(0.005, 0.02, lengths.sum())
    thickness = rng.uniform(0.001, 0.005, lengths.sum())
    mesh = build_mesh(pts, width, thickness, lengths)
    # one face of zero area: never drawn, its normal zero as trimesh has it
    faces = np.vstack([mesh.faces, [[0, 0, 1]]])
    for seed in (0, 17, 2**31 - 1):
        ours = sample_surface(mesh.vertices, faces, 5000, seed)
        theirs = _trimesh_samples(mesh.vertices, faces, 5000, seed)
        for a, b in zip(ours, theirs, strict=True):
            assert a.shape == (5000, 3)
            assert np.array_equal(a, b)
    normals = sample_surface(mesh.vertices, faces, 5000, 1)[1]
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)


def test_lower_bound_is_searchsorted_left():
    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 300, 5000):
        for _ in range(10):
            w = rng.exponential(size=n)
            w[rng.random(n) < 0.3] = 0.0  # runs of equal cumulative values (no-area faces)
            w[rng.random(n) < 0.01] *= 1000.0  # and a few huge ones
            cum = np.cumsum(w)
            if cum[-1] == 0:
                continue
            x = rng.random(2000) * cum[-1]
            x[:3] = 0.0
            x[3:6] = cum[-1]
            x[6:20] = cum[rng.integers(0, n, 14)]  # needles equal to values
            assert np.array_equal(lower_bound(cum, x), np.searchsorted(cum, x))
