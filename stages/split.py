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
from pipeline.dataset import records as rec
from pipeline.dataset.records import Components, HairMesh, with_stats
from pipeline.geometry.arrays import edge_keys, rank_by_first, sort_by_key, stable_order
from pipeline.run.errors import stage_entry
from pipeline.run.params import SplitParams
from pipeline.run.runner import StageSpec, run_stage

STAGE = "split"


def face_components(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Component of each face (faces joined through shared edges) and watertightness.

    One sort of the 3m half-edge keys serves both: the half-edges of one undirected edge
    form a run, and an edge whose run is not two long is not watertight. Each half-edge
    is joined to the next one of its run, the last to the first, so every face has
    exactly three out-edges: the graph goes straight into CSR, without a sort.

    Returns
    -------
    face_component : (m,) int64, components numbered by their first face
    watertight : (c,) bool
    """
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    f0, f1, f2 = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).T)
    base = max(int(n_vertices), int(max(f0.max(), f1.max(), f2.max())) + 1)
    # one int64 key per undirected edge, edges 01, 12, 20 of every face in turn: half
    # edge h belongs to face h % m
    keys = edge_keys(f0, f1, f2, base)
    order, ks = sort_by_key(keys)
    starts = np.flatnonzero(np.concatenate(([True], ks[1:] != ks[:-1])))  # runs of one edge
    ends = np.append(starts[1:], len(ks))
    following = np.arange(1, len(ks) + 1)  # in sorted order: the next of the run, cyclic
    following[ends - 1] = starts
    partner = np.empty(len(ks), dtype=np.int64)
    partner[order] = order[following]
    # face f's out-edges are its half-edges f, f + m, f + 2m: row f of the CSR; half-edge
    # h's face h % m read from a table (a gather, where % divides)
    face_of = np.tile(np.arange(m, dtype=np.int32), 3)
    o0, o1, o2 = face_of[partner].reshape(3, m)
    # two faces on the same three vertices share two or three edges: a repeated entry in
    # a row, and scipy's strong-component walk (1.17) never ends on a repeated entry:
    # each row keeps its distinct targets only
    keep = np.stack([np.ones(m, dtype=bool), o1 != o0, (o2 != o0) & (o2 != o1)], axis=1)
    out_faces = np.stack([o0, o1, o2], axis=1)[keep]
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(keep.sum(axis=1), out=indptr[1:])
    graph = sp.csr_matrix((np.ones(len(out_faces)), out_faces, indptr), shape=(m, m))
    # every out-edge lies on a directed cycle (a run's half-edges are joined in a ring),
    # so the strong components are the components, without the transpose that an
    # undirected walk builds first
    _, labels = connected_components(graph, directed=True, connection="strong")
    comp = rank_by_first(labels)
    n_comp = int(comp.max()) + 1
    # watertight: every edge used by exactly two faces (all of them in the same component)
    uses = ends - starts
    bad_half = order[np.repeat(uses != 2, uses)]  # half edges of edges not used twice
    bad = np.bincount(comp[bad_half % m], minlength=n_comp)
    return comp, bad == 0


def split_components(mesh: HairMesh, p: SplitParams | None = None) -> Components:
    comp, watertight = face_components(mesh.faces, len(mesh.vertices))
    if len(comp) and (comp[1:] >= comp[:-1]).all():  # a file's faces grouped by card already
        faces = mesh.faces
    else:
        order = stable_order(comp)
        faces, comp = mesh.faces[order], comp[order]
    n = len(mesh.vertices)
    # one vertex copy per (component, vertex), ordered by component, then vertex: each
    # used vertex with the component that last wrote it, plus the few (component,
    # vertex) pairs of vertices that several components share (one tip of a tuft)
    corners = faces.ravel()
    comp3 = np.repeat(comp, 3)
    owner = np.zeros(n, dtype=np.int64)
    owner[corners] = comp3
    used = np.zeros(n, dtype=bool)
    used[corners] = True
    used_v = np.flatnonzero(used)
    other = np.flatnonzero(owner[corners] != comp3)  # corners in a second component
    extra, extra_of = np.unique(comp3[other] * n + corners[other], return_inverse=True)
    keys = np.concatenate([owner[used_v] * n + used_v, extra])  # all distinct
    rank = np.empty(len(keys), dtype=np.int64)
    rank[sort_by_key(keys)[0]] = np.arange(len(keys))
    new_id = np.zeros(n, dtype=np.int64)
    new_id[used_v] = rank[: len(used_v)]
    new_corners = new_id[corners]
    new_corners[other] = rank[len(used_v) + extra_of.ravel()]
    new_faces = new_corners.reshape(-1, 3)
    origin = np.empty(len(keys), dtype=np.int64)
    origin[rank[: len(used_v)]] = used_v  # the vertex of each key (key % n, undivided)
    origin[rank[len(used_v) :]] = extra % n
    out = Components(
        ident=mesh.ident,
        vertices=mesh.vertices[origin],
        faces=new_faces,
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


@stage_entry("split")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
