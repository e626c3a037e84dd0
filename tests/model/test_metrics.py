"""Metrics on sets with known answers, and EMD against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from model.metrics import card_metrics, chamfer, emd, hausdorff, voxel_iou


def _sparse(n=200, seed=0):
    rng = np.random.default_rng(seed)
    # points on a coarse lattice: neighbours are >= 0.04 apart
    return rng.choice(25, size=(n, 3)) * 0.04 - 0.48


def test_identical_sets():
    a = _sparse()
    assert chamfer(a, a) == 0 and hausdorff(a, a) == 0 and emd(a, a) == 0
    assert voxel_iou(a, a) == 1.0


def test_shifted_set_gives_the_shift():
    a = np.unique(_sparse(), axis=0)
    shift = np.array([0.003, -0.004, 0.0])  # |shift| = 0.005, far below the spacing
    b = a + shift
    # the sum of both directed means, as the paper's table 1: a 0.005 shift gives 0.01
    assert chamfer(a, b) == pytest.approx(0.010, abs=1e-12)
    assert hausdorff(a, b) == pytest.approx(0.005, abs=1e-12)
    assert emd(a, b) == pytest.approx(0.005, abs=1e-12)


def test_emd_equals_brute_force():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    best = min(
        np.mean([np.linalg.norm(a[i] - b[j]) for i, j in enumerate(p)])
        for p in itertools.permutations(range(6))
    )
    assert emd(a, b) == pytest.approx(best, abs=1e-12)


def test_voxel_iou_counts_cells():
    a = np.array([[0.01, 0.01, 0.01], [0.3, 0.3, 0.3]])
    b = np.array([[0.02, 0.02, 0.02], [-0.3, -0.3, -0.3]])
    assert voxel_iou(a, b) == pytest.approx(1 / 3)
    # 0.01 and 0.04 share a cell 1/16 wide (0 to 0.0625), not one 1/32 wide (edge 0.03125)
    c = np.array([[0.01, 0.01, 0.01]])
    d = np.array([[0.04, 0.04, 0.04]])
    assert voxel_iou(c, d) == 1.0 and voxel_iou(c, d, res=32) == 0.0


def test_emd_subsamples_to_a_thousand_points():
    rng = np.random.default_rng(5)
    a, b = rng.uniform(-0.5, 0.5, (5000, 3)), rng.uniform(-0.5, 0.5, (4000, 3))
    from model.metrics import EMD_POINTS

    assert EMD_POINTS == 1000
    # seeded: the same subsample gives the same value; another seed another value
    assert emd(a, b, seed=1) == emd(a, b, seed=1) != emd(a, b, seed=2)


def test_card_metrics_match_cards():
    cards = [_sparse(50, s) + 0.1 * s for s in range(3)]
    m = card_metrics(cards[::-1], cards)
    assert m["card_chamfer"] == 0 and m["card_voxel_iou"] == 1.0
