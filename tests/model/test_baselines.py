"""The baselines' training pool: random draws and the nearest hairstyle, on a real build."""

from __future__ import annotations

import numpy as np

from model.baselines import SEARCH_POINTS, train_pool
from model.metrics import chamfer, subsample
from pipeline.dataset.readers import find_cloud, iter_hairstyles
from pipeline.run.layout import POINTCLOUDS_DIR


def test_draws_are_distinct_training_hairstyles_and_the_first_is_the_single_draw(built):
    pool = train_pool(built / POINTCLOUDS_DIR)
    train_ids = {h.ident.hairstyle_id for h in iter_hairstyles(built, split="train")}
    assert set(pool.ids) == train_ids and len(pool) >= 3
    for seed in range(20):
        draws = pool.randoms(seed, 3)
        assert len(set(draws)) == 3 and set(draws) <= train_ids
        # the first is the single draw of earlier evaluations, so their sheets still hold
        assert draws[0] == pool.ids[int(np.random.default_rng(seed).integers(len(pool)))]
    assert sorted(pool.randoms(0, 10 * len(pool))) == sorted(pool.ids)  # capped at all
    # over many seeds every training hairstyle comes up
    assert {d for s in range(200) for d in pool.randoms(s, 2)} == train_ids


def test_nearest_is_the_least_chamfer_training_cloud(built):
    pool = train_pool(built / POINTCLOUDS_DIR)
    target = find_cloud(built / POINTCLOUDS_DIR, pool.ids[1])[:, :3]
    assert pool.nearest(target) == pool.ids[1]  # a training cloud finds itself
    # a held-out cloud: the answer is the brute-force least Chamfer over the pool's
    # subsamples (the search runs on them)
    test = next(iter_hairstyles(built, split="test"))
    query = find_cloud(built / POINTCLOUDS_DIR, test.ident.hairstyle_id)[:, :3]
    q = subsample(query, SEARCH_POINTS, np.random.default_rng(0))
    brute = min(zip(pool.ids, pool.points, strict=True), key=lambda t: chamfer(q, t[1]))[0]
    assert pool.nearest(query) == brute
