"""Merge: weld vertices closer than a tolerance, drop degenerate and duplicate faces.

The tolerance is ``merge.tolerance`` times the hair's largest extent.

glTF exports split vertices along UV seams, so cards are not watertight until the
copies are welded. Clusters are the connected components of the "closer than the
tolerance" graph, so the result does not depend on where a grid cell boundary falls;
each cluster keeps the position of its first vertex.

Bounded work whatever the file holds:
- exact copies (the UV seams) are collapsed first by one hash and one sort;
- near pairs are then looked for among the distinct points only: a sort-and-sweep along
  one axis, which after the collapse ends in a pass or two on real meshes, at most
  ``MAX_SWEEP`` passes; beyond that, on a grid of cells one tolerance wide (a pair within
  the tolerance lies in the same or a neighbouring cell);
- a cell holding more than ``max_cell_vertices`` distinct points is a pile no real mesh
  has (it would make the pair search quadratic): the file is rejected, not searched.
"""

from __future__ import annotations

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import HairMesh, Rejected, with_stats
from pipeline.geometry.arrays import (
    cross_columns,
    least_in_component,
    number_by_least,
    rank_by_first,
    run_ids,
    run_starts,
    sort_by_key,
)
from pipeline.run.params import MergeParams
from pipeline.run.runner import StageSpec, run_stage
from schemas import Reason

STAGE = "merge"

#: odd 64-bit multipliers mixing the three coordinates' bits into one hash
_MIX = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], dtype=np.uint64)
#: the 13 neighbour offsets of a cell that come "after" it, plus the cell itself: every
#: unordered pair of neighbouring cells is visited once
_HALF_NEIGHBOURS = np.array(
    [(0, 0, 0)]
    + [
        (i, j, k)
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
        if (i, j, k) > (0, 0, 0)
    ],
    dtype=np.int64,
)


def _cell_hash(cell: np.ndarray) -> np.ndarray:
    """(n, 3) int64 cell coordinates -> (n,) uint64 hashes."""
    return (cell.view(np.uint64) * _MIX).sum(axis=1)


#: projection axis of the sweep (no grid or mesh plane aligns with it)
SWEEP_AXIS = np.array([0.5773, 0.6109, 0.5420]) / np.linalg.norm([0.5773, 0.6109, 0.5420])
#: sweep passes before the grid takes over (each pass is one vectorized comparison)
MAX_SWEEP = 8


#: bits of the vertex hash kept for the sort (the rest of an int64 holds the index)
HASH_BITS = 40


class DensePile(ValueError):
    """More distinct vertices within one tolerance cell than any real mesh has."""


def exact_groups(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Groups of bit-identical vertices, numbered by first occurrence.

    Returns
    -------
    first : (g,) int64, index of each group's first vertex (increasing)
    group : (n,) int64, group of every vertex
    """
    n = len(vertices)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # the coordinates' bits, one contiguous column each (row-wise work on (n, 3) is slow)
    x, y, z = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T).view(np.uint64)
    h = x * _MIX[0] + y * _MIX[1] + z * _MIX[2]  # wraps modulo 2^64: a hash of the 24 bytes
    # the hash's top bits, small enough to sort packed with the index (sort_by_key): equal
    # vertices end up in one run, led by their least index
    order, _ = sort_by_key((h >> np.uint64(64 - HASH_BITS)).astype(np.int64))
    xs, ys, zs = x[order], y[order], z[order]
    # a new group wherever the bits change (equal hashes of other bits: rare, and then at
    # worst one group in two pieces, which the near-pair step joins: they are 0 apart)
    new = np.empty(n, dtype=bool)
    new[0] = True
    new[1:] = (xs[1:] != xs[:-1]) | (ys[1:] != ys[:-1]) | (zs[1:] != zs[:-1])
    heads = order[np.flatnonzero(new)]  # each group's least index (the sort is stable)
    is_head = np.zeros(n, dtype=bool)
    is_head[heads] = True
    rank = run_ids(is_head)[heads]  # groups renumbered by first occurrence
    group = np.empty(n, dtype=np.int64)
    group[order] = rank[run_ids(new)]
    return np.flatnonzero(is_head), group


def _sweep_pairs(points: np.ndarray, tolerance: float) -> np.ndarray | None:
    """Pairs by sort-and-sweep along ``SWEEP_AXIS``, or None after ``MAX_SWEEP`` passes.

    Points closer than the tolerance are closer along any axis, so comparing each point
    with the next ones in projection order while the projections are within the
    tolerance misses no pair.
    """
    proj = points @ SWEEP_AXIS
    order = np.argsort(proj)  # ties in any order: the pairs found are the same set
    ps = proj[order]
    found = []
    for k in range(1, len(points)):
        cand = np.nonzero(ps[k:] - ps[:-k] <= tolerance)[0]
        if len(cand) == 0:
            break
        if k > MAX_SWEEP:
            return None
        # only the candidates' points are read (a few per pass), not all of them in order
        d = points[order[cand + k]] - points[order[cand]]
        near = cand[(d * d).sum(axis=1) <= tolerance * tolerance]
        found.append(np.stack([order[near], order[near + k]], axis=1))
    return np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)


def near_pairs(points: np.ndarray, tolerance: float, *, max_cell_vertices: int) -> np.ndarray:
    """All pairs of points at most ``tolerance`` apart, (k, 2) int64.

    Raises
    ------
    DensePile
        When a cell one tolerance wide holds more than ``max_cell_vertices`` points.
    """
    n = len(points)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    swept = _sweep_pairs(points, tolerance)
    if swept is not None:
        return swept
    cell = np.floor(points / tolerance).astype(np.int64)
    # cells are named by a 64-bit hash of their integer coordinates: any extent, any
    # tolerance; two cells sharing a hash only add candidates the distance test drops
    key = _cell_hash(cell)
    order = np.argsort(key)
    sorted_key = key[order]
    start = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    cells, count = sorted_key[start], np.diff(np.r_[start, n])
    if count.max() > max_cell_vertices:
        raise DensePile(
            f"{int(count.max())} distinct vertices within {tolerance:g} of each other "
            f"(more than {max_cell_vertices}: a pile, not a mesh)"
        )
    cell_xyz = cell[order[start]]  # integer coordinates of each occupied cell
    found = []
    for off in _HALF_NEIGHBOURS:
        target = _cell_hash(cell_xyz + off)
        j = np.searchsorted(cells, target)
        hit = np.nonzero((j < len(cells)) & (cells[np.minimum(j, len(cells) - 1)] == target))[0]
        if len(hit) == 0:
            continue
        a_start, a_n = start[hit], count[hit]
        b_start, b_n = start[j[hit]], count[j[hit]]
        # every (a, b) member pair of each matched cell pair, without a loop per cell
        per = a_n * b_n
        pair_cell = np.repeat(np.arange(len(hit)), per)
        local = np.arange(int(per.sum())) - np.repeat(np.cumsum(per) - per, per)
        ia = order[a_start[pair_cell] + local // b_n[pair_cell]]
        ib = order[b_start[pair_cell] + local % b_n[pair_cell]]
        keep = ia < ib if not off.any() else np.ones(len(ia), dtype=bool)
        d = points[ia[keep]] - points[ib[keep]]
        near = (d * d).sum(axis=1) <= tolerance * tolerance
        found.append(np.stack([ia[keep][near], ib[keep][near]], axis=1))
    return np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)


def cluster_vertices(
    vertices: np.ndarray, tolerance: float, *, max_cell_vertices: int = 64
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Label of each vertex's cluster, labels ordered by each cluster's first vertex.

    Parameters
    ----------
    vertices : (n, 3) float64
    tolerance : float
        Vertices at most this far apart share a cluster (transitively).
    max_cell_vertices : int
        See :func:`near_pairs`.

    Returns
    -------
    labels : (n,) int64
    first : (k,) int64, index of each cluster's first vertex (increasing)
    points : (k, 3) float64, ``vertices[first]``
    """
    n = len(vertices)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), vertices[:0]
    first, group = exact_groups(vertices)
    distinct = vertices[first]
    pairs = near_pairs(distinct, tolerance, max_cell_vertices=max_cell_vertices)
    if len(pairs) == 0:
        return group, first, distinct  # already numbered by first occurrence
    # clusters among the few points that have a near pair (a graph on all points would
    # cost as much again as the rest of the weld); every other point is its own cluster
    head = np.arange(len(distinct))
    involved, pair_ids = np.unique(pairs, return_inverse=True)
    pair_ids = pair_ids.reshape(-1, 2)
    # a cluster's least point names it
    head[involved] = involved[least_in_component(pair_ids[:, 0], pair_ids[:, 1], len(involved))]
    # the points are numbered by first occurrence, so a cluster first occurs where its
    # least point does: the clusters in the order of their names
    cluster, is_head = number_by_least(head)
    return cluster[group], first[is_head], distinct[is_head]


def clean_faces(vertices: np.ndarray, faces: np.ndarray, *, min_area: float) -> np.ndarray:
    """Faces without repeated indices, without zero area, each vertex set once.

    Returns
    -------
    faces : (m', 3) int64, in input order
    """
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return f.reshape(0, 3)
    # one contiguous array per corner and per coordinate: numpy's row-wise gathers and
    # reductions on (m, 3) arrays are several times slower than 1-D ones
    f0, f1, f2 = np.ascontiguousarray(f.T)
    vx, vy, vz = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T)
    u = (vx[f1] - vx[f0], vy[f1] - vy[f0], vz[f1] - vz[f0])
    w = (vx[f2] - vx[f0], vy[f2] - vy[f0], vz[f2] - vz[f0])
    cx, cy, cz = cross_columns(u, w)
    area2 = cx * cx + cy * cy + cz * cz  # squared doubled area
    ok = (f0 != f1) & (f1 != f2) & (f0 != f2) & (area2 > (2.0 * min_area) ** 2) & (area2 > 0)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return f[:0]
    g0, g1, g2 = f0[idx], f1[idx], f2[idx]
    # the sorted vertex triple, elementwise (np.sort along rows of 3 is slow)
    lo = np.minimum(np.minimum(g0, g1), g2)
    hi = np.maximum(np.maximum(g0, g1), g2)
    mid = g0 + g1 + g2 - lo - hi
    n = int(hi.max()) + 1
    if n < 2_000_000:  # n**3 fits in int64: one key per vertex set, a 1-D sort
        key = (lo * n + mid) * n + hi
    else:  # factorize the pairs first, so that the key still fits
        key = rank_by_first(lo * n + mid) * n + hi
    # a stable sort: the first face of each vertex set leads its run
    order, ks = sort_by_key(key)
    first = run_starts(ks)
    if len(first) == len(idx):  # no repeated vertex set (the usual file)
        return f if len(idx) == len(f) else f[idx]
    return f[idx[np.sort(order[first])]]


def merge_vertices(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    tolerance: float,
    min_area: float = 0.0,
    max_cell_vertices: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """Weld near vertices, clean faces and drop vertices no face uses.

    Returns
    -------
    vertices : (n', 3) float64
    faces : (m', 3) int64

    Raises
    ------
    DensePile
        See :func:`near_pairs`.
    """
    labels, first, merged = cluster_vertices(
        vertices, tolerance, max_cell_vertices=max_cell_vertices
    )
    n_clusters = len(first)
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
    # the tolerance is a fraction of the hair's own extent, whichever frame holds it:
    # two cards of real hair may come within a few micrometres of each other
    v = mesh.vertices
    extent = float((v.max(0) - v.min(0)).max()) if len(v) else 0.0
    try:
        verts, faces = merge_vertices(
            mesh.vertices,
            mesh.faces,
            tolerance=p.tolerance * (extent if extent > 0 else 1.0),
            min_area=p.min_face_area,
            max_cell_vertices=p.max_cell_vertices,
        )
    except DensePile as exc:
        return Rejected(mesh.ident, Reason.INVALID_GEOMETRY, STAGE, str(exc), mesh.stats)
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
