"""Merge: weld vertices closer than a tolerance, drop degenerate and duplicate faces.

glTF exports split vertices along UV seams, so cards are not watertight until the
copies are welded. Clusters are the connected components of the "closer than the
tolerance" graph (a KD-tree finds the pairs), so the result does not depend on where
a grid cell boundary falls; each cluster keeps the position of its first vertex.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pipeline.params import MergeParams
from pipeline.records import HairMesh, Rejected, with_stats
from schemas import Reason

STAGE = "merge"


def cluster_vertices(vertices: np.ndarray, tolerance: float) -> np.ndarray:
    """Label of each vertex's cluster, labels ordered by each cluster's first vertex.

    Parameters
    ----------
    vertices : (n, 3) float64
    tolerance : float
        Vertices at most this far apart share a cluster (transitively).

    Returns
    -------
    labels : (n,) int64
    """
    n = len(vertices)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(vertices).query_pairs(r=tolerance, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # relabel by first occurrence so the output order follows the input order
    _, first = np.unique(labels, return_index=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[labels]


def clean_faces(vertices: np.ndarray, faces: np.ndarray, *, min_area: float) -> np.ndarray:
    """Faces without repeated indices, without zero area, each vertex set once.

    Returns
    -------
    faces : (m', 3) int64, in input order
    """
    f = np.asarray(faces, dtype=np.int64)
    distinct = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    tri = vertices[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = f[distinct & (area > min_area)]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return f[np.sort(first)]


def merge_vertices(
    vertices: np.ndarray, faces: np.ndarray, *, tolerance: float, min_area: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Weld near vertices, clean faces and drop vertices no face uses.

    Returns
    -------
    vertices : (n', 3) float64
    faces : (m', 3) int64
    """
    labels = cluster_vertices(vertices, tolerance)
    n_clusters = int(labels.max()) + 1 if len(labels) else 0
    first = np.full(n_clusters, len(vertices), dtype=np.int64)
    np.minimum.at(first, labels, np.arange(len(vertices)))
    merged = vertices[first]
    f = clean_faces(merged, labels[faces], min_area=min_area)
    used = np.zeros(n_clusters, dtype=bool)
    used[f.ravel()] = True
    remap = np.cumsum(used) - 1
    return merged[used], remap[f]


def merge_vertices_pymeshlab(
    vertices: np.ndarray, faces: np.ndarray, *, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """The same with pymeshlab (kept for the benchmark and as a cross-check)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    ms.meshing_merge_close_vertices(threshold=pymeshlab.PureValue(tolerance))
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def merge_mesh(mesh: HairMesh, p: MergeParams) -> HairMesh | Rejected:
    verts, faces = merge_vertices(
        mesh.vertices, mesh.faces, tolerance=p.tolerance, min_area=p.min_face_area
    )
    if len(faces) == 0:
        return Rejected(
            mesh.ident,
            Reason.INVALID_GEOMETRY,
            STAGE,
            "no non-degenerate hair faces left after merging",
            mesh.stats,
        )
    out = HairMesh(mesh.ident, verts, faces, mesh.stats)
    return with_stats(out, n_vertices=len(verts))


def main() -> None:
    from pipeline.stage import run_stage

    run_stage(STAGE)


if __name__ == "__main__":
    main()
