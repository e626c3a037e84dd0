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


def factorize(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True)`` for 1-D integer keys, by one unstable sort
    (several times faster than the stable one ``np.unique`` uses; equal keys are
    interchangeable, so the result is the same).

    Returns
    -------
    uniq : (k,) sorted distinct keys
    inverse : (n,) int64, ``uniq[inverse] == keys``
    """
    keys = np.asarray(keys).ravel()
    order = np.argsort(keys)
    ks = keys[order]
    new = np.r_[True, ks[1:] != ks[:-1]] if len(ks) else np.zeros(0, dtype=bool)
    inverse = np.empty(len(keys), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return ks[new], inverse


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
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > EPS, v / np.maximum(n, EPS), 0.0)
