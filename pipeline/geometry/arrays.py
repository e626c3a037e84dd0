"""Index tricks shared by the stages and the inverse: relabelling, per-card layout.

Cards of a hairstyle are stored concatenated (points of card 0, then card 1, ...) with
their lengths; these helpers turn lengths into per-point card ids and offsets.

Worked layout for two cards of lengths (3, 2)::

    points   p0 p1 p2 | p3 p4
    card     0  0  0  | 1  1
    offsets  0        | 3
"""

from __future__ import annotations

import numpy as np

#: below this length a vector is treated as zero
EPS = 1e-12


def sort_by_key(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``order = np.argsort(keys, kind="stable")`` and ``keys[order]`` for 1-D integer keys.

    Non-negative keys small enough to share an int64 with their index (key << b | i, b
    the bits of the largest index) are put in order by one plain sort of those packed
    values: numpy's vectorized sort of int64 is several times faster than any of its
    argsorts, and equal keys come out by index, as a stable argsort has them. Other keys
    take the stable argsort.

    Returns
    -------
    order : (n,) int64
    sorted_keys : (n,) int64
    """
    keys = np.asarray(keys, dtype=np.int64).ravel()
    n = len(keys)
    if n == 0:
        return np.zeros(0, dtype=np.int64), keys
    b = max(int(n - 1).bit_length(), 1)
    lo, hi = int(keys.min()), int(keys.max())
    if lo >= 0 and hi < 1 << (63 - b):
        packed = np.sort((keys << b) | np.arange(n))
        return packed & ((1 << b) - 1), packed >> b
    order = np.argsort(keys, kind="stable")
    return order, keys[order]


def run_starts(sorted_keys: np.ndarray) -> np.ndarray:
    """Index of the first element of each run of equal values in a sorted array."""
    if len(sorted_keys) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.concatenate(([True], sorted_keys[1:] != sorted_keys[:-1])))


def run_ids(new: np.ndarray) -> np.ndarray:
    """``np.cumsum(new) - 1`` for a boolean "a run starts here" mask, (n,) int64 (numpy's
    cumulative sum of booleans is slower than of integers)."""
    return np.cumsum(new.view(np.int8), dtype=np.int64) - 1


def factorize(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True)`` for 1-D integer keys, by one sort
    (:func:`sort_by_key`; equal keys are interchangeable, so the result is the same).

    Returns
    -------
    uniq : (k,) sorted distinct keys
    inverse : (n,) int64, ``uniq[inverse] == keys``
    """
    keys = np.asarray(keys).ravel()
    order, ks = sort_by_key(keys)
    new = np.concatenate(([True], ks[1:] != ks[:-1])) if len(ks) else np.zeros(0, dtype=bool)
    inverse = np.empty(len(keys), dtype=np.int64)
    inverse[order] = run_ids(new)
    return ks[np.flatnonzero(new)], inverse


def stable_order(labels: np.ndarray) -> np.ndarray:
    """``np.argsort(labels, kind="stable")`` for small non-negative ints: a radix sort
    when they fit in 16 bits (numpy's stable sort of int16 is one), else a merge sort."""
    labels = np.asarray(labels)
    if len(labels) and 0 <= labels.min() and labels.max() < 2**15:
        return np.argsort(labels.astype(np.int16), kind="stable")
    return np.argsort(labels, kind="stable")


def first_indices(labels: np.ndarray) -> np.ndarray:
    """Index of the first occurrence of each label of a dense labelling, without a sort.

    Parameters
    ----------
    labels : (n,) int, values in [0, k)

    Returns
    -------
    first : (k,) int64, ``n`` for a label that does not occur
    """
    labels = np.asarray(labels, dtype=np.int64).ravel()
    k = int(labels.max()) + 1 if len(labels) else 0
    first = np.full(k, len(labels), dtype=np.int64)
    np.minimum.at(first, labels, np.arange(len(labels)))
    return first


def rank_by_first(labels: np.ndarray) -> np.ndarray:
    """Relabel so that labels are numbered in order of their first occurrence.

    Worked values: [5, 5, 2, 7, 2] -> [0, 0, 1, 2, 1].

    Linear in n for labels that span at most a few times n values (component ids, the
    stages' case); other labels are first factorized by one unstable sort.

    Parameters
    ----------
    labels : (n,) int

    Returns
    -------
    ranked : (n,) int64
    """
    labels = np.asarray(labels, dtype=np.int64).ravel()
    n = len(labels)
    if n == 0:
        return labels
    lo = int(labels.min())
    if int(labels.max()) - lo < 4 * n:
        dense = labels - lo
    else:  # sparse values: factorize first
        dense = factorize(labels)[1]
    first = first_indices(dense)
    present = first < n
    is_first = np.zeros(n, dtype=bool)
    is_first[first[present]] = True
    rank = np.zeros(len(first), dtype=np.int64)
    rank[present] = (np.cumsum(is_first) - 1)[first[present]]
    return rank[dense]


def pair_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """One int64 key per unordered pair a - b of indices below ``n``."""
    return np.minimum(a, b) * n + np.maximum(a, b)


def edge_keys(f0: np.ndarray, f1: np.ndarray, f2: np.ndarray, n: int) -> np.ndarray:
    """One int64 key per undirected edge of every face: edges 01, 12, 20 of all faces in
    turn, so half-edge h belongs to face h % m; ``n`` bounds the vertex indices.

    Worked values: faces [[0, 1, 2]], n 3 -> [0*3+1, 1*3+2, 0*3+2] = [1, 5, 2].

    Returns
    -------
    keys : (3m,) int64
    """
    return np.concatenate([pair_keys(a, b, n) for a, b in ((f0, f1), (f1, f2), (f2, f0))])


def card_index(lengths: np.ndarray) -> np.ndarray:
    """Card of each point.

    Parameters
    ----------
    lengths : (c,) int
        Points per card.

    Returns
    -------
    card : (p,) int64
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    return np.repeat(np.arange(len(lengths)), lengths)


def card_offsets(lengths: np.ndarray) -> np.ndarray:
    """Index of each card's first point, (c,) int64."""
    lengths = np.asarray(lengths, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis; vectors shorter than ``EPS`` become zero."""
    v = np.asarray(v)
    if v.ndim == 2 and v.shape[1] == 3:  # the usual case, on columns: the same values
        x, y, z = v[:, 0], v[:, 1], v[:, 2]
        n = np.sqrt((x * x + y * y) + z * z)[:, None]
    else:
        n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > EPS, v / np.maximum(n, EPS), 0.0)


def cross_columns(a, b):
    """The cross product of vectors given as three coordinate arrays each,
    ``(ax, ay, az) x (bx, by, bz) -> (cx, cy, cz)``: np.cross's products, in its order."""
    ax, ay, az = a
    bx, by, bz = b
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (n, 3) vectors (b may be one (3,) vector), the same values by the
    same products, without its generic axis handling (several times slower on rows)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0], out[..., 1], out[..., 2] = cross_columns(
        (a[..., 0], a[..., 1], a[..., 2]), (b[..., 0], b[..., 1], b[..., 2])
    )
    return out


#: rounds of :func:`least_in_component` before it hands the graph to scipy
MAX_HOOK_ROUNDS = 16


def least_in_component(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """The least node of every node's connected component, for the undirected edges
    ``a[i] - b[i]`` over nodes ``0 .. n-1``.

    The few-edge graphs of the stages (the near pairs of a weld, the end regions of the
    cards: components of a few nodes) cost scipy's ``connected_components`` far more in
    building and checking a sparse matrix than in the walk. Here every root (a node that
    is its own label) of an edge's two ends is hooked onto the lesser, then labels jump
    to their roots, until every edge joins equal labels: labels only fall and stay
    within a component, so each component ends at its least node. A graph that has not
    settled after ``MAX_HOOK_ROUNDS`` rounds (long chains) goes to scipy: bounded work.

    Worked values: edges 3-1, 1-4, 0-2 over 5 nodes -> [0, 1, 0, 1, 1].

    Returns
    -------
    least : (n,) int64
    """
    a = np.asarray(a, dtype=np.int64).ravel()
    b = np.asarray(b, dtype=np.int64).ravel()
    lab = np.arange(n, dtype=np.int64)
    for _ in range(MAX_HOOK_ROUNDS):
        la, lb = lab[a], lab[b]
        apart = la != lb
        if not apart.any():
            return lab
        lo, hi = np.minimum(la[apart], lb[apart]), np.maximum(la[apart], lb[apart])
        np.minimum.at(lab, hi, lo)  # hi is a root: labels point at roots after a jump
        while True:
            up = lab[lab]
            if np.array_equal(up, lab):
                break
            lab = up
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    graph = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    labels = connected_components(graph, directed=False)[1]
    return first_indices(labels)[labels]


def number_by_least(least: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense labels of a labelling by each group's least member (:func:`least_in_component`),
    numbered in the order of those least members, as scipy numbers components.

    Worked values: [0, 1, 1, 3, 1] -> labels [0, 1, 1, 2, 1], least members [T, T, F, T, F].

    Returns
    -------
    labels : (n,) int64
    is_least : (n,) bool, the members that name their group
    """
    is_least = least == np.arange(len(least))
    return (np.cumsum(is_least) - 1)[least], is_least
