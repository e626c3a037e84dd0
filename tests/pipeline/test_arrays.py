"""The sort-free index helpers agree with the numpy calls they replace."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry import arrays
from pipeline.geometry.arrays import (
    cross3,
    factorize,
    first_indices,
    least_in_component,
    normalize,
    number_by_least,
    rank_by_first,
    sort_by_key,
    stable_order,
)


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


@pytest.mark.parametrize("span", [1, 7, 2**20, 2**45, 2**62])
def test_sort_by_key_is_a_stable_argsort(span):
    """Packed sorts for keys that fit beside their index, the stable argsort otherwise
    (huge and negative keys): the same order and sorted keys either way."""
    rng = np.random.default_rng(span % 997)
    for n in (0, 1, 2, 50, 3000):
        keys = rng.integers(0, span, n)
        if n and span > 2**40:
            keys[0] = -1  # a negative key: the fallback
        order, ks = sort_by_key(keys)
        ref = np.argsort(keys, kind="stable")
        assert np.array_equal(order, ref)
        assert np.array_equal(ks, keys[ref])


def test_cross3_and_normalize_give_numpys_values():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    a[:50] = 0.0  # zero vectors, signed zeros
    a[50:100, 1] = -0.0
    for got, ref in (
        (cross3(a, b), np.cross(a, b)),
        (cross3(a, np.array([0.0, 1.0, 0.0])), np.cross(a, [0.0, 1.0, 0.0])),
    ):
        assert np.array_equal(got, ref)
        assert np.array_equal(np.signbit(got), np.signbit(ref))
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    assert np.array_equal(normalize(a), np.where(n > 1e-12, a / np.maximum(n, 1e-12), 0.0))


@pytest.mark.parametrize("rounds", [arrays.MAX_HOOK_ROUNDS, 1])
@pytest.mark.parametrize("shape", ["pairs", "rings", "random", "chain"])
def test_least_in_component_matches_scipy(shape, rounds, monkeypatch):
    """Each node labelled by its component's least node, as scipy's components give it;
    with one round allowed, most graphs take scipy's path and give the same."""
    monkeypatch.setattr(arrays, "MAX_HOOK_ROUNDS", rounds)
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(len(shape))
    for _ in range(30):
        n = int(rng.integers(1, 300))
        if shape == "pairs":  # a weld's near pairs: a few small clusters
            a, b = rng.integers(0, n, (2, n // 4))
        elif shape == "rings":  # end regions: cycles of 3-5 nodes, shuffled names
            names = rng.permutation(n)
            idx = np.arange(n - n % 4).reshape(-1, 4)
            a, b = names[idx].ravel(), names[np.roll(idx, 1, axis=1)].ravel()
        elif shape == "random":
            a, b = rng.integers(0, n, (2, int(rng.integers(0, 2 * n))))
        else:  # a path through every node, in a random order of names
            names = rng.permutation(n)
            a, b = names[:-1], names[1:]
        labels = connected_components(
            sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False
        )[1]
        least = least_in_component(a, b, n)
        assert np.array_equal(least, first_indices(labels)[labels])
        # and numbered as scipy numbers them, by least node
        assert np.array_equal(number_by_least(least)[0], labels)
