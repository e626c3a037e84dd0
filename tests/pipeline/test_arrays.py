"""The sort-free index helpers agree with the numpy calls they replace."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.arrays import factorize, first_indices, rank_by_first, stable_order


def _reference_rank(labels: np.ndarray) -> np.ndarray:
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.ravel()]


@pytest.mark.parametrize("span", [1, 3, 50, 10**6, 2**62])
def test_rank_by_first_matches_unique(span):
    rng = np.random.default_rng(span % 1000)
    for _ in range(50):
        labels = rng.integers(0, span, int(rng.integers(1, 400)))
        assert (rank_by_first(labels) == _reference_rank(labels)).all()
    assert rank_by_first(np.array([5, 5, 2, 7, 2])).tolist() == [0, 0, 1, 2, 1]
    assert rank_by_first(np.array([-3, 4, -3])).tolist() == [0, 1, 0]


def test_factorize_is_unique_with_inverse():
    rng = np.random.default_rng(1)
    for span in (2, 100, 10**12):
        keys = rng.integers(0, span, 500)
        uniq, inverse = np.unique(keys, return_inverse=True)
        u2, i2 = factorize(keys)
        assert (u2 == uniq).all() and (i2 == inverse.ravel()).all()
    u, i = factorize(np.zeros(0, dtype=np.int64))
    assert len(u) == 0 and len(i) == 0


def test_stable_order_and_first_indices():
    rng = np.random.default_rng(2)
    for span in (3, 2**15 - 1, 2**15, 10**6):
        labels = rng.integers(0, span, 2000)
        assert (stable_order(labels) == np.argsort(labels, kind="stable")).all()
    labels = np.array([2, 0, 2, 3, 0])
    assert first_indices(labels).tolist() == [1, 5, 0, 3]  # label 1 absent: n
