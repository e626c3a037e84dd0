"""Pairs of points within a distance, in bounded work: a sort-and-sweep along one axis,
then a grid of cells one distance wide; a cell holding more points than any mesh has is
a pile, and an error, not a search."""

from __future__ import annotations

import numpy as np

#: odd 64-bit multipliers mixing three 64-bit coordinates into one hash
HASH_MIX = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], dtype=np.uint64)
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
    return (cell.view(np.uint64) * HASH_MIX).sum(axis=1)


#: projection axis of the sweep (no grid or mesh plane aligns with it)
SWEEP_AXIS = np.array([0.5773, 0.6109, 0.5420]) / np.linalg.norm([0.5773, 0.6109, 0.5420])
#: sweep passes before the grid takes over (each pass is one vectorized comparison)
MAX_SWEEP = 8


class DensePile(ValueError):
    """More distinct vertices within one tolerance cell than any real mesh has."""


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
