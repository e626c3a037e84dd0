"""The surface sampler against trimesh's, to the bit, on card meshes and a degenerate face."""

import numpy as np
import trimesh

from pipeline.cards import build_mesh
from pipeline.surface import sample_surface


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
