"""Split: edge-connected components of faces, each with its own vertex copies.

Cards that touch at a single vertex (a tuft meeting at one tip) share no edge, so they
come out as separate components, each keeping its own copy of the shared vertex.
A component is watertight when every edge of it is used by exactly two of its faces.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import schemas
from pipeline import records as rec
from pipeline.arrays import factorize, rank_by_first, stable_order
from pipeline.params import SplitParams
from pipeline.records import Components, HairMesh, with_stats
from pipeline.runner import StageSpec, run_stage

STAGE = "split"


def face_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges and, for each face, the ids of its three edges.

    Returns
    -------
    edges : (e, 2) int64, sorted pairs
    face_edge : (m, 3) int64
    """
    f = np.asarray(faces, dtype=np.int64)
    pairs = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # (3m, 2): edges 01, 12, 20 of each face
    lo = np.minimum(pairs[:, 0], pairs[:, 1])  # elementwise: a row reduce is slow
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    base = int(f.max()) + 1 if f.size else 1
    # one int64 key per undirected edge: 1-D unique is much faster than unique(axis=0)
    keys, inverse = factorize(lo * base + hi)
    edges = np.stack([keys // base, keys % base], axis=1)
    return edges, inverse.reshape(-1, 3)


def face_components(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Component of each face (faces joined through shared edges) and watertightness.

    Returns
    -------
    face_component : (m,) int64, components numbered by their first face
    watertight : (c,) bool
    """
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    edges, face_edge = face_edges(faces)
    e = len(edges)
    # bipartite face-edge graph: nodes 0..m-1 are faces, m..m+e-1 edges
    # straight into CSR (row f holds face f's three edges; edge rows are empty): no COO
    # conversion sort; connected_components reads it as undirected
    indptr = np.r_[np.arange(0, 3 * m + 1, 3), np.full(e, 3 * m)]
    graph = sp.csr_matrix(
        (np.ones(3 * m, dtype=np.int8), m + face_edge.ravel(), indptr), shape=(m + e, m + e)
    )
    _, labels = connected_components(graph, directed=False)
    comp = rank_by_first(labels[:m])
    n_comp = int(comp.max()) + 1
    # watertight: every edge used by exactly two faces (all of them in the same component)
    uses = np.bincount(face_edge.ravel(), minlength=e)
    edge_comp = np.empty(e, dtype=np.int64)
    edge_comp[face_edge.ravel()] = np.repeat(comp, 3)
    bad = np.bincount(edge_comp[uses != 2], minlength=n_comp)
    return comp, bad == 0


def split_components(mesh: HairMesh, p: SplitParams | None = None) -> Components:
    comp, watertight = face_components(mesh.faces, len(mesh.vertices))
    order = stable_order(comp)
    faces, comp = mesh.faces[order], comp[order]
    n = len(mesh.vertices)
    # one vertex copy per (component, vertex)
    keys = comp[:, None] * n + faces
    uniq, inverse = factorize(keys)
    origin = uniq % n
    out = Components(
        ident=mesh.ident,
        vertices=mesh.vertices[origin],
        faces=inverse.reshape(-1, 3),
        vertex_origin=origin,
        face_component=comp,
        component_watertight=watertight,
        n_merged_vertices=n,
        stats=mesh.stats,
    )
    return with_stats(out, n_components=len(watertight), n_watertight=int(watertight.sum()))


SPEC = StageSpec(
    name=STAGE,
    upstream="merge",
    in_schema=schemas.HAIR_MESH_SCHEMA,
    out_schema=schemas.COMPONENTS_SCHEMA,
    read=rec.hair_meshes_from_table,
    write=rec.components_to_table,
    fn=split_components,
)


def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
