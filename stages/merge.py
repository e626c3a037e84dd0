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

import schemas
from pipeline import records as rec
from pipeline.arrays import rank_by_first
from pipeline.params import MergeParams
from pipeline.records import HairMesh, Rejected, with_stats
from pipeline.runner import StageSpec, run_stage
from schemas import Reason

STAGE = "merge"


#: projection axis of the sort-and-sweep pair search (no grid or mesh plane aligns with it)
SWEEP_AXIS = np.array([0.5773, 0.6109, 0.5420]) / np.linalg.norm([0.5773, 0.6109, 0.5420])
#: sweep offsets tried before falling back to a KD-tree (many points at one projection)
MAX_SWEEP = 64


def close_pairs(vertices: np.ndarray, tolerance: float) -> np.ndarray:
    """All vertex pairs at most ``tolerance`` apart, (k, 2) int64.

    Sort by the projection on one axis and compare each vertex with the next ones in
    that order while their projections are within the tolerance; points closer than
    the tolerance are closer in any projection, so no pair is missed. With a tolerance
    far below the vertex spacing this is a sort and a few vectorized passes.
    """
    proj = vertices @ SWEEP_AXIS
    order = np.argsort(proj, kind="stable")
    ps, vs = proj[order], vertices[order]
    found = []
    for k in range(1, len(vertices)):
        cand = np.nonzero(ps[k:] - ps[:-k] <= tolerance)[0]
        if len(cand) == 0:
            break
        if k > MAX_SWEEP:
            return cKDTree(vertices).query_pairs(r=tolerance, output_type="ndarray")
        d = vs[cand + k] - vs[cand]
        near = cand[(d * d).sum(axis=1) <= tolerance * tolerance]
        found.append(np.stack([order[near], order[near + k]], axis=1))
    return np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)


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
    pairs = close_pairs(vertices, tolerance)
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return rank_by_first(labels)  # the output order follows the input order


def clean_faces(vertices: np.ndarray, faces: np.ndarray, *, min_area: float) -> np.ndarray:
    """Faces without repeated indices, without zero area, each vertex set once.

    Returns
    -------
    faces : (m', 3) int64, in input order
    """
    f = np.asarray(faces, dtype=np.int64)
    distinct = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    a, b, c = vertices[f[:, 0]], vertices[f[:, 1]], vertices[f[:, 2]]
    u, v = b - a, c - a
    # squared doubled area, component by component (row reductions are slow in numpy)
    cx = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    cy = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    cz = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    area2 = cx * cx + cy * cy + cz * cz
    f = f[distinct & (area2 > (2.0 * min_area) ** 2) & (area2 > 0)]
    if len(f) == 0:
        return f
    # the sorted vertex triple, elementwise (np.sort along rows of 3 is slow)
    lo = np.minimum(np.minimum(f[:, 0], f[:, 1]), f[:, 2])
    hi = np.maximum(np.maximum(f[:, 0], f[:, 1]), f[:, 2])
    s = np.stack([lo, f.sum(axis=1) - lo - hi, hi], axis=1)
    n = int(hi.max()) + 1
    if n < 2_000_000:  # n**3 fits in int64: one key per vertex set, a 1-D sort
        order = np.argsort((s[:, 0] * n + s[:, 1]) * n + s[:, 2], kind="stable")
    else:
        order = np.lexsort((s[:, 2], s[:, 1], s[:, 0]))
    s = s[order]
    same = (s[1:, 0] == s[:-1, 0]) & (s[1:, 1] == s[:-1, 1]) & (s[1:, 2] == s[:-1, 2])
    repeat = np.r_[False, same]
    keep = np.sort(order[~repeat])  # the first face of each vertex set, in input order
    return f[keep]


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
    # labels are numbered by first occurrence, so the first vertex of each is in order
    _, first = np.unique(labels, return_index=True)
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


SPEC = StageSpec(
    name=STAGE,
    upstream="extract",
    in_schema=schemas.HAIR_MESH_SCHEMA,
    out_schema=schemas.HAIR_MESH_SCHEMA,
    read=rec.hair_meshes_from_table,
    write=rec.hair_meshes_to_table,
    fn=merge_mesh,
)


def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
