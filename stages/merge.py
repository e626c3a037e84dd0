"""Merge: weld the copies of a vertex that UV seams split, drop degenerate and repeated faces.

The rule, from the real VRoid files (``../shared/real-vroid``): the copies a UV seam
makes are bit-identical float32 positions in the file, while distinct points of two
cards that touch (cap against cap, a tip against a small fragment) lie 1e-9 to 3e-7 m
apart, and distinct points inside one card as close as 2e-7 m. No distance separates
the two, so the weld is not by distance:

1. exact copies are welded: positions equal in every bit (extract moves a node's points
   by ufuncs, so copies stay copies in any frame; -0.0 counts as 0.0);
2. a seam whose two sides lie in nodes of different transforms (float noise apart) is
   stitched where it is still open: a boundary edge (one face) of one transform's
   vertices is welded onto the nearest boundary edge of another's that runs back along
   it, both ends within ``merge.seam_tolerance`` (file units: metres in glTF), when
   each is the other's nearest. Within one
   transform distinct bits are distinct points, and a closed card has no boundary
   edge, so nothing is ever welded onto it, however close another card comes.

Faces are dropped only when the weld makes them index-degenerate or a repeat of the same
three vertices: a face of tiny area between two distinct points at a card's tip is part
of the tube, and dropping it would open the tube.

Bounded work whatever the file holds:
- exact copies collapse by one hash and one sort;
- near pairs are looked for among the distinct points only: a sort-and-sweep along one
  axis, at most ``MAX_SWEEP`` passes; beyond that, on a grid of cells one tolerance wide
  (a pair within the tolerance lies in the same or a neighbouring cell);
- a cell holding more than ``max_cell_vertices`` distinct points is a pile no real mesh
  has (it would make the pair search quadratic): the file is rejected, not searched;
- a stitch weighs at most ``MAX_STITCH_FAN``**2 edge pairs per near pair; a file of one
  transform does no pair search at all.
"""

from __future__ import annotations

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import HairMesh, Rejected, with_stats
from pipeline.geometry.arrays import (
    card_offsets,
    edge_keys,
    least_in_component,
    pair_keys,
    rank_by_first,
    run_ids,
    run_starts,
    sort_by_key,
)
from pipeline.geometry.near import HASH_MIX, DensePile, near_pairs
from pipeline.run.errors import stage_entry
from pipeline.run.params import MergeParams
from pipeline.run.runner import StageSpec, run_stage
from schemas import Reason

STAGE = "merge"

#: boundary edges at one vertex beyond which it is not stitched (a seam vertex has two)
MAX_STITCH_FAN = 8

#: bits of the vertex hash kept for the sort (the rest of an int64 holds the index)
HASH_BITS = 40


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
    # the coordinates' bits, one contiguous column each (row-wise work on (n, 3) is slow);
    # adding 0.0 turns -0.0 into 0.0 and changes no other value
    cols = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T) + 0.0
    x, y, z = cols.view(np.uint64)
    # wraps modulo 2^64: a hash of the 24 bytes
    h = x * HASH_MIX[0] + y * HASH_MIX[1] + z * HASH_MIX[2]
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


def seam_pairs(
    points: np.ndarray,
    faces: np.ndarray,
    part: np.ndarray,
    tolerance: float,
    *,
    max_cell_vertices: int = 64,
) -> np.ndarray:
    """Vertex pairs that stitch open seams: (k, 2) int64, each pair to be welded.

    A boundary half-edge a -> b (its edge in one face) is stitched onto the boundary
    half-edge c -> d that runs back along it: b and c of different parts and within
    ``tolerance``, a and d equal or so, the two faces winding the same way round the
    seam. Each half-edge takes the candidate whose ends lie nearest; a stitch is a
    mutual choice.

    Parameters
    ----------
    points : (n, 3) float64, distinct
    faces : (m, 3) int64, without index-degenerate faces
    part : (n,) int64, the node transform each point comes from

    Raises
    ------
    DensePile
        See :func:`near_pairs`.
    """
    none = np.zeros((0, 2), dtype=np.int64)
    if tolerance <= 0 or len(faces) == 0:
        return none
    near = near_pairs(points, tolerance, max_cell_vertices=max_cell_vertices)
    near = near[part[near[:, 0]] != part[near[:, 1]]]
    if len(near) == 0:
        return none
    n = len(points)
    involved = np.zeros(n, dtype=bool)
    involved[near.ravel()] = True
    # every face round a near vertex (so its edge counts and boundary degrees are whole)
    fsel = faces[involved[faces].any(axis=1)]
    f0, f1, f2 = np.ascontiguousarray(fsel.T)
    src, dst = np.concatenate([f0, f1, f2]), np.concatenate([f1, f2, f0])
    _, edge, uses = np.unique(edge_keys(f0, f1, f2, n), return_inverse=True, return_counts=True)
    boundary = uses[edge.ravel()] == 1
    bs, bd = src[boundary], dst[boundary]
    # half-edges grouped by the vertex they end at / start at
    by_end, by_start = np.argsort(bd, kind="stable"), np.argsort(bs, kind="stable")
    in_deg, out_deg = np.bincount(bd, minlength=n), np.bincount(bs, minlength=n)
    end0, start0 = card_offsets(in_deg), card_offsets(out_deg)
    # ordered near pairs (b, c), both ways round, and every half-edge into b with every
    # one out of c (a vertex on more than MAX_STITCH_FAN boundary edges is left open)
    b, c = np.concatenate([near[:, 0], near[:, 1]]), np.concatenate([near[:, 1], near[:, 0]])
    ok = (in_deg[b] <= MAX_STITCH_FAN) & (out_deg[c] <= MAX_STITCH_FAN)
    b, c = b[ok], c[ok]
    per = in_deg[b] * out_deg[c]
    pair_of = np.repeat(np.arange(len(b)), per)
    k = np.arange(int(per.sum())) - np.repeat(card_offsets(per), per)
    h1 = by_end[end0[b[pair_of]] + k // out_deg[c[pair_of]]]
    h2 = by_start[start0[c[pair_of]] + k % out_deg[c[pair_of]]]
    a, d = bs[h1], bd[h2]
    near_keys = np.sort(pair_keys(near[:, 0], near[:, 1], n))
    ad = pair_keys(a, d, n)
    j = np.minimum(np.searchsorted(near_keys, ad), len(near_keys) - 1)
    match = ((a == d) | (near_keys[j] == ad)) & (h1 != h2)
    h1, h2 = h1[match], h2[match]
    if len(h1) == 0:
        return none
    # each half-edge takes its nearest candidate; a stitch is a mutual choice
    gap = ((points[bd[h1]] - points[bs[h2]]) ** 2).sum(1) + (
        (points[bs[h1]] - points[bd[h2]]) ** 2
    ).sum(1)
    h = len(bs)
    both_h, both_o = np.concatenate([h1, h2]), np.concatenate([h2, h1])
    both_gap = np.concatenate([gap, gap])
    order = np.lexsort((both_o, both_gap, both_h))  # by half-edge, then gap, then partner
    first = order[run_starts(both_h[order])]
    best = np.full(h, -1, dtype=np.int64)
    best[both_h[first]] = both_o[first]
    lo = np.flatnonzero(best >= 0)
    lo = lo[(best[best[lo]] == lo) & (lo < best[lo])]
    hi = best[lo]
    # lo runs x -> y, hi runs back y' -> x': weld x with x', y with y'
    welds = np.concatenate([np.stack([bs[lo], bd[hi]], axis=1), np.stack([bd[lo], bs[hi]], axis=1)])
    return welds[welds[:, 0] != welds[:, 1]]


def clean_faces(faces: np.ndarray) -> np.ndarray:
    """Faces without repeated indices, each vertex set once (its first face).

    Returns
    -------
    faces : (m', 3) int64, in input order
    """
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return f.reshape(0, 3)
    # one contiguous array per corner: numpy's row-wise work on (m, 3) arrays is slow
    f0, f1, f2 = np.ascontiguousarray(f.T)
    idx = np.flatnonzero((f0 != f1) & (f1 != f2) & (f0 != f2))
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
    transform_runs: np.ndarray | None = None,
    seam_tolerance: float = 0.0,
    max_cell_vertices: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """Weld exact copies, stitch open seams, clean faces and drop vertices no face uses.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    transform_runs : (k,) int64 or None
        Vertices of each run of one node transform (:class:`HairMesh`); None or fewer
        than two runs: one transform, exact copies only.
    seam_tolerance : float
        In the units of ``vertices``.

    Returns
    -------
    vertices : (n', 3) float64, each kept vertex at its first copy's position
    faces : (m', 3) int64

    Raises
    ------
    DensePile
        See :func:`near_pairs`.
    """
    first, group = exact_groups(vertices)
    points = vertices[first]
    f = clean_faces(group[faces])
    if transform_runs is not None and len(transform_runs) > 1:
        part = np.repeat(np.arange(len(transform_runs)), transform_runs)[first]
        welds = seam_pairs(points, f, part, seam_tolerance, max_cell_vertices=max_cell_vertices)
    else:
        welds = np.zeros((0, 2), dtype=np.int64)
    if len(welds):
        # each stitched cluster takes its least point (the first to occur)
        involved, ids = np.unique(welds, return_inverse=True)
        ids = ids.reshape(-1, 2)
        head = np.arange(len(points))
        head[involved] = involved[least_in_component(ids[:, 0], ids[:, 1], len(involved))]
        f = clean_faces(head[f])
    used = np.zeros(len(points), dtype=bool)
    used[f.ravel()] = True
    remap = np.cumsum(used) - 1
    return points[used], remap[f]


def merge_mesh(mesh: HairMesh, p: MergeParams) -> HairMesh | Rejected:
    # the seam tolerance is in the file's units: normalized = (file - centre) * scale, so
    # the weld is the same whichever frame the hair was given
    try:
        verts, faces = merge_vertices(
            mesh.vertices,
            mesh.faces,
            transform_runs=mesh.transform_runs,
            seam_tolerance=p.seam_tolerance * mesh.ident.norm_scale,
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


@stage_entry("merge")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
