"""Ring walk and card validation of watertight components (docs/architecture.md).

All components of a hairstyle are handled together: one vertex graph, one
multi-source breadth-first search (the sources of every component at once), and
``bincount`` / ``np.unique`` bookkeeping per component. No loop per vertex or card.

A card is valid iff:
- it is watertight (else ``open``, or ``fused`` when it is closed pieces stuck together
  at shared edges: :mod:`pipeline.geometry.fusion`);
- it has an interior (degree 6) vertex (else ``too_short``: one or two rings);
- it has exactly two end regions, vertices of degree != 6 grouped by adjacency, and
  each is a flat end ring (k vertices) or an apex plus its ring (k + 1) that the walk
  reaches first / last (else ``bad_ends``);
- every ring of the walk has the same k in {3, 4} vertices (else ``irregular_ring``);
- consecutive rings are joined by exactly 2k triangles, an apex by k, a flat end is
  closed by k - 2 and no other faces exist (else ``bad_band``);
- it has at least ``min_rings`` rings (else ``too_short``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from pipeline.geometry.arrays import first_indices, least_in_component, number_by_least, sort_by_key
from pipeline.geometry.fusion import fused_components
from schemas import CARD_CAUSES, CardCause

#: degree of a vertex inside a tube of repeating units
INTERIOR_DEGREE = 6
#: cause codes: 0 = valid, i + 1 = CARD_CAUSES[i]
CAUSE_CODE = {c: i + 1 for i, c in enumerate(CARD_CAUSES)}


def ring_measures(ring_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre and the two axes of rings of k = 4 or k = 3 vertices (any vertex order).

    k = 4: centroid and the two diagonals, the pairing of opposite vertices being the
    one with the largest summed length (in a convex quad the diagonals are longer
    than either pair of opposite sides). k = 3: centroid, the base (the edge opposite
    the apex, the apex being the vertex whose two edges are most nearly equal) and the
    base-midpoint-to-apex vector.

    Parameters
    ----------
    ring_pos : (r, k, 3) float64

    Returns
    -------
    centre, axis_a, axis_b : (r, 3) float64 each
    """
    cols = np.ascontiguousarray(np.transpose(ring_pos, (2, 1, 0)))  # (3, k, r)
    return tuple(np.stack(m, axis=1) for m in ring_measures_columns(cols))


def ring_measures_columns(cols: np.ndarray) -> tuple[tuple, tuple, tuple]:
    """:func:`ring_measures` on coordinate columns, ``cols[d, i]`` coordinate d of the
    i-th vertex of every ring, (3, k, r): each measure as its (x, y, z) columns. The
    same sums in the same order as on (r, k, 3) rows, several times faster."""
    _, k, r = cols.shape
    corner = [(cols[0, i], cols[1, i], cols[2, i]) for i in range(k)]

    def sub(p, q):
        return (p[0] - q[0], p[1] - q[1], p[2] - q[2])

    def length(v):
        return np.sqrt((v[0] * v[0] + v[1] * v[1]) + v[2] * v[2])

    total = corner[0]
    for c in corner[1:]:
        total = (total[0] + c[0], total[1] + c[1], total[2] + c[2])
    centre = (total[0] / k, total[1] / k, total[2] / k)
    if r == 0:
        z = np.zeros(0)
        return centre, (z, z, z), (z, z, z)
    if k == 4:
        # the three ways to pair four vertices (a0 b0 | a1 b1); the diagonals are the
        # pairing with the largest summed length, the first such on ties
        pairings = ((0, 1, 2, 3), (0, 2, 1, 3), (0, 3, 1, 2))
        vec0 = [sub(corner[b0], corner[a0]) for a0, b0, _, _ in pairings]
        vec1 = [sub(corner[b1], corner[a1]) for _, _, a1, b1 in pairings]
        t0, t1, t2 = (length(u) + length(v) for u, v in zip(vec0, vec1, strict=True))
        first = (t0 >= t1) & (t0 >= t2)
        second = t1 >= t2

        def pick(vs: list) -> tuple:
            return tuple(
                np.where(first, vs[0][d], np.where(second, vs[1][d], vs[2][d])) for d in range(3)
            )

        return centre, pick(vec0), pick(vec1)
    if k == 3:
        edge = [sub(corner[2], corner[1]), sub(corner[0], corner[2]), sub(corner[1], corner[0])]
        l0, l1, l2 = (length(e) for e in edge)  # edge i is opposite vertex i
        # apex i: its two edges are the ones not opposite it; the first on ties
        d0, d1, d2 = np.abs(l1 - l2), np.abs(l0 - l2), np.abs(l0 - l1)
        apex = np.where((d0 <= d1) & (d0 <= d2), 0, np.where(d1 <= d2, 1, 2))

        def choose(vs: list, i: np.ndarray) -> tuple:
            return tuple(np.choose(i, [v[d] for v in vs]) for d in range(3))

        base = choose(edge, apex)
        b0 = choose(corner, (apex + 1) % 3)
        b1 = choose(corner, (apex + 2) % 3)
        top = choose(corner, apex)
        height = tuple(top[d] - (b0[d] + b1[d]) / 2.0 for d in range(3))
        return centre, base, height
    raise ValueError(f"rings of {k} vertices have no unit measure")


def analyze_cards(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_component: np.ndarray,
    watertight: np.ndarray,
    *,
    min_rings: int = 3,
) -> dict:
    """Validate every component and measure the rings of the valid ones.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertices with one copy per component (the split stage's output).
    faces : (m, 3) int64
    face_component : (m,) int64
    watertight : (c,) bool
    min_rings : int

    Returns
    -------
    dict with
        ``cause`` : (c,) int64, 0 valid, else 1 + index into ``CARD_CAUSES``;
        ``vertex_component`` : (n,) int64, the component of each vertex;
        ``card_length`` : (v,) int64, points of each valid card (component order);
        ``card_k`` : (v,) int64;
        ``points``, ``axis_a``, ``axis_b`` : (p, 3) float64, one row per ring or apex,
        from the first end region found to the other.
    """
    n, c = len(vertices), len(watertight)
    cause = np.zeros(c, dtype=np.int64)
    cause[~watertight] = CAUSE_CODE[CardCause.OPEN]
    cause[fused_components(faces, face_component, ~watertight)] = CAUSE_CODE[CardCause.FUSED]
    vcomp = np.zeros(n, dtype=np.int64)
    vcomp[np.asarray(faces).ravel()] = np.repeat(face_component, 3)
    if n == 0 or c == 0:
        return _empty_result(cause, vcomp)
    # Half-edges straight from the faces, no edge de-duplication: on a watertight
    # component every edge lies in exactly two faces, so a vertex's degree equals its
    # number of faces and duplicate entries do not change graph connectivity.
    # As two 1-D columns (numpy's row-wise work on (h, 2) arrays is slow): half-edge i
    # runs src[i] -> dst[i], edges 01, 12, 20 of every face in turn.
    f0, f1, f2 = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).T)
    src, dst = np.concatenate([f0, f1, f2]), np.concatenate([f1, f2, f0])
    degree = np.bincount(src, minlength=n)

    # end regions: components of the subgraph of vertices whose degree is not 6
    is_end = degree != INTERIOR_DEGREE
    # (a graph over the end vertices only: they are a few per card)
    ends = np.flatnonzero(is_end)
    end_id = np.full(n, -1, dtype=np.int64)
    end_id[ends] = np.arange(len(ends))
    end_edges = np.flatnonzero(is_end[src] & is_end[dst])
    end_src, end_dst = src[end_edges], dst[end_edges]
    least = least_in_component(end_id[end_src], end_id[end_dst], len(ends))
    end_region, _ = number_by_least(least)  # regions numbered by their first vertex
    reg_first = first_indices(end_region)  # index into ends of each region's first vertex
    reg_size = np.bincount(end_region)
    reg_comp = vcomp[ends[reg_first]]  # component of each region
    n_regions = np.bincount(reg_comp, minlength=c)
    todo = cause == 0
    # a tube of one or two rings has no interior (degree 6) vertex at all
    n_interior = np.bincount(vcomp[~is_end], minlength=c)
    cause[todo & (n_interior == 0)] = CAUSE_CODE[CardCause.TOO_SHORT]
    todo = cause == 0
    cause[todo & (n_regions != 2)] = CAUSE_CODE[CardCause.BAD_ENDS]
    cand = cause == 0
    if not cand.any():
        return _empty_result(cause, vcomp)

    # region A: the component's first region (by first vertex), region B the other
    reg_order = np.lexsort((ends[reg_first], reg_comp))
    reg_rank = np.zeros(len(reg_size), dtype=np.int64)  # 0 for A, 1 for B
    sorted_comp = reg_comp[reg_order]
    is_second = np.r_[False, sorted_comp[1:] == sorted_comp[:-1]]
    reg_rank[reg_order] = is_second
    vreg = np.full(n, -1, dtype=np.int64)
    vreg[ends] = end_region
    # apex vertex: adjacent to every other vertex of its region and to nothing else (the
    # half-edges within a region are among those between end vertices)
    same = vreg[end_src] == vreg[end_dst]
    # each edge twice
    in_deg = (
        np.bincount(end_src[same], minlength=n) + np.bincount(end_dst[same], minlength=n)
    ) // 2
    is_apex = (
        is_end & (in_deg == degree) & (degree == reg_size[np.maximum(vreg, 0)] - 1) & (degree >= 2)
    )
    reg_apex = np.zeros(len(reg_size), dtype=bool)
    reg_apex[vreg[is_apex]] = True

    vcand = cand[vcomp]
    region_a = (vreg >= 0) & (reg_rank[np.maximum(vreg, 0)] == 0) & vcand
    a_apex_comp = np.zeros(c, dtype=bool)
    a_apex_comp[reg_comp[(reg_rank == 0) & reg_apex]] = True
    b_apex_comp = np.zeros(c, dtype=bool)
    b_apex_comp[reg_comp[(reg_rank == 1) & reg_apex]] = True
    # sources: the apex of an apex end, else the whole end ring
    source = region_a & np.where(a_apex_comp[vcomp], is_apex, True)
    layer = ring_layers(src, dst, n, np.flatnonzero(source))

    # ring bookkeeping per (component, layer), ragged: component c's layers occupy
    # offs[c] .. offs[c] + n_layers[c] - 1, so the work is linear in the vertices however
    # many components and layers a file has (a dense components x layers table is not)
    n_layers_c = np.zeros(c, dtype=np.int64)
    np.maximum.at(n_layers_c, vcomp[vcand], layer[vcand] + 1)
    offs = np.concatenate([[0], np.cumsum(n_layers_c)[:-1]])
    n_slots = max(int(n_layers_c.sum()), 1)
    slot_comp = np.repeat(np.arange(c), n_layers_c)  # component of each slot
    slot_layer = np.arange(len(slot_comp)) - offs[slot_comp]
    size = np.bincount((offs[vcomp] + layer)[vcand], minlength=n_slots)

    def at(table: np.ndarray, lay: np.ndarray) -> np.ndarray:
        """table[c, lay[c]] for every component, 0 outside its layers."""
        ok = (lay >= 0) & (lay < n_layers_c)
        return np.where(ok, table[np.minimum(offs + np.maximum(lay, 0), n_slots - 1)], 0)

    first_ring = a_apex_comp.astype(np.int64)
    last_layer = n_layers_c - 1
    last_ring = last_layer - b_apex_comp.astype(np.int64)
    k = at(size, first_ring)

    # both end regions sit exactly at the ends of the walk
    in_a = np.bincount(vcomp[region_a], minlength=c)
    a_ok = np.bincount(vcomp[region_a & (layer <= first_ring[vcomp])], minlength=c) == in_a
    zero, one = np.zeros(c, dtype=np.int64), np.ones(c, dtype=np.int64)
    a_ok &= at(size, zero) + np.where(a_apex_comp, at(size, one), 0) == in_a
    region_b = (vreg >= 0) & (reg_rank[np.maximum(vreg, 0)] == 1) & vcand
    in_b = np.bincount(vcomp[region_b], minlength=c)
    b_ok = np.bincount(vcomp[region_b & (layer >= last_ring[vcomp])], minlength=c) == in_b
    tail = at(size, last_ring) + np.where(b_apex_comp, at(size, last_layer), 0)
    b_ok &= tail == in_b
    b_ok &= np.where(b_apex_comp, at(size, last_layer) == 1, True)
    b_ok &= last_ring > first_ring
    cause[cand & ~(a_ok & b_ok)] = CAUSE_CODE[CardCause.BAD_ENDS]

    # every ring between the ends has k vertices, k in {3, 4}
    sc, sl = slot_comp, slot_layer
    in_rings = (sl >= first_ring[sc]) & (sl <= last_ring[sc])
    off_size = np.bincount(sc[in_rings & (size[: len(sc)] != k[sc])], minlength=c)
    ring_ok = (off_size == 0) & ((k == 3) | (k == 4))
    todo = cause == 0
    cause[todo & ~ring_ok] = CAUSE_CODE[CardCause.IRREGULAR_RING]

    # bands: faces by the layers they span
    todo = cause == 0
    fl = layer[faces]
    lo = np.minimum(np.minimum(fl[:, 0], fl[:, 1]), fl[:, 2])
    spread = np.maximum(np.maximum(fl[:, 0], fl[:, 1]), fl[:, 2]) - lo
    fcomp = face_component
    ftodo = todo[fcomp] & (lo >= 0)
    fslot = offs[fcomp] + lo
    band_count = np.bincount(fslot[ftodo & (spread == 1)], minlength=n_slots)[: len(sc)]
    flat_count = np.bincount(fslot[ftodo & (spread == 0)], minlength=n_slots)[: len(sc)]
    wide = np.bincount(fcomp[ftodo & (spread > 1)], minlength=c)
    ks = k[sc]
    expect_band = np.where((sl >= first_ring[sc]) & (sl < last_ring[sc]), 2 * ks, 0)
    expect_band = np.where(a_apex_comp[sc] & (sl == 0), ks, expect_band)
    expect_band = np.where(b_apex_comp[sc] & (sl == last_ring[sc]), ks, expect_band)
    expect_flat = np.where(~a_apex_comp[sc] & (sl == 0), ks - 2, 0)
    expect_flat = np.where(~b_apex_comp[sc] & (sl == last_layer[sc]), ks - 2, expect_flat)
    mismatch = (band_count != expect_band) | (flat_count != expect_flat)
    band_ok = (np.bincount(sc[mismatch], minlength=c) == 0) & (wide == 0)
    cause[todo & ~band_ok] = CAUSE_CODE[CardCause.BAD_BAND]

    todo = cause == 0
    n_rings = last_ring - first_ring + 1
    cause[todo & (n_rings < min_rings)] = CAUSE_CODE[CardCause.TOO_SHORT]

    valid = cause == 0
    return _measure(vertices, vcomp, layer, valid, k, is_apex, cause, offs, n_layers_c)


def ring_layers(src: np.ndarray, dst: np.ndarray, n: int, sources: np.ndarray) -> np.ndarray:
    """Hops from the nearest source over the undirected edges, -1 where none reaches:
    one breadth-first walk from all sources at once.

    The walk starts at an added vertex n joined to every source, straight into CSR
    (rows by one sort of the keys ``src * (n + 1) + dst``; a COO conversion would also
    sort each row and sum duplicates, which a walk does not need). scipy's walk gives the
    visiting order and each vertex's predecessor; the hop counts then follow by pointer
    jumping, log2 of the deepest hop count rounds of two gathers, instead of a Dijkstra
    walk with its heap.

    Parameters
    ----------
    src, dst : (h,) int64
        Directed edges src -> dst; the walk reads them both ways.
    n : int
        Vertices.
    sources : (s,) int64

    Returns
    -------
    layer : (n,) int64
    """
    src = np.concatenate([src, np.full(len(sources), n)])
    dst = np.concatenate([dst, sources])
    indptr = np.zeros(n + 2, dtype=np.int64)
    row_size = np.bincount(src, minlength=n + 1)
    np.cumsum(row_size, out=indptr[1:])
    if (n + 1) ** 2 <= np.iinfo(np.int32).max:  # the (src, dst) keys fit int32: half
        # the bytes to sort (n < 46K: every hairstyle of both corpora); dst is each sorted
        # key less its row's multiple (a subtraction, where % divides)
        keys = np.sort((src * (n + 1) + dst).astype(np.int32))
        indices = keys - np.repeat(np.arange(n + 1, dtype=np.int32), row_size) * np.int32(n + 1)
    elif n < 2**31:
        indices = np.sort((src << 32) | dst) & 0xFFFFFFFF
    else:
        indices = dst[np.argsort(src, kind="stable")]
    graph = sp.csr_matrix((np.ones(len(src)), indices, indptr), shape=(n + 1, n + 1))
    order, pred = breadth_first_order(graph, n, directed=False, return_predecessors=True)
    # hops[v] counts the steps from v up to up[v]; jumping doubles them until every
    # vertex points at the root n (unreached vertices point there from the start)
    up = np.where(pred >= 0, pred, n)
    hops = np.zeros(n + 1, dtype=np.int64)
    hops[order[1:]] = 1
    while True:
        hops += hops[up]
        up = up[up]
        if (up == n).all():
            break
    reached = np.zeros(n + 1, dtype=bool)
    reached[order] = True
    return np.where(reached, hops - 1, -1)[:n]


def _empty_result(cause: np.ndarray, vcomp: np.ndarray) -> dict:
    z = np.zeros((0, 3))
    return {
        "cause": cause,
        "vertex_component": vcomp,
        "card_length": np.zeros(0, np.int64),
        "card_k": np.zeros(0, np.int64),
        "points": z,
        "axis_a": z,
        "axis_b": z,
    }


def _measure(vertices, vcomp, layer, valid, k, is_apex, cause, offs, n_layers) -> dict:
    """Ring centres and axes of the valid components, ordered by (component, layer).

    Each (component, layer) has its slot ``offs[component] + layer``; a valid card fills
    every slot of its component with one ring or one apex, so the rows are written into
    a table by slot and read back in slot order, without a sort of the rows.
    """
    vsel = valid[vcomp] & (layer >= 0)
    slot = offs[vcomp] + layer
    n_slots = int(n_layers.sum())
    pts = np.zeros((n_slots, 3))
    ax_a = np.zeros((n_slots, 3))
    ax_b = np.zeros((n_slots, 3))
    apex_v = np.flatnonzero(vsel & is_apex)
    pts[slot[apex_v]] = vertices[apex_v]
    ring_v = np.flatnonzero(vsel & ~is_apex)
    vcols = np.ascontiguousarray(vertices.T)  # (3, n)
    for kk in (3, 4):
        sel = ring_v[k[vcomp[ring_v]] == kk]
        order, _ = sort_by_key(slot[sel])  # by slot, then vertex id
        rings = sel[order].reshape(-1, kk).T  # (k, r) vertex ids, one ring per column
        measures = ring_measures_columns(vcols[:, rings])
        rs = slot[rings[0]]
        for table, cols in zip((pts, ax_a, ax_b), measures, strict=True):
            for d in range(3):
                table[rs, d] = cols[d]
    valid_ids = np.flatnonzero(valid)
    used = np.flatnonzero(np.repeat(valid, n_layers))
    return {
        "cause": cause,
        "vertex_component": vcomp,
        "card_length": n_layers[valid_ids].astype(np.int64),
        "card_k": k[valid_ids].astype(np.int64),
        "points": pts[used],
        "axis_a": ax_a[used],
        "axis_b": ax_b[used],
    }
