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


def rank_by_first(labels: np.ndarray) -> np.ndarray:
    """Relabel so that labels are numbered in order of their first occurrence.

    Worked values: [5, 5, 2, 7, 2] -> [0, 0, 1, 2, 1].

    Parameters
    ----------
    labels : (n,) int

    Returns
    -------
    ranked : (n,) int64
    """
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.ravel()]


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
