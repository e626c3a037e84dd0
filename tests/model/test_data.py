"""Reading the built shards into samples: whole sequences, seeded cloud subsamples."""

from __future__ import annotations

import numpy as np

from model.config import cpu_tiny
from model.data import ShardDataset
from model.tokenizer import EOS, MOS, POINT, SOS, decode_points
from pipeline.run.layout import POINTCLOUDS_DIR


def _samples(built, **kw):
    cfg = cpu_tiny().model
    ds = ShardDataset.of_model(built, built / POINTCLOUDS_DIR, cfg, "train", seed=0, **kw)
    return list(ds)


def test_samples_are_the_train_hairstyles_whole_with_a_seeded_cloud_per_epoch(built):
    from pipeline.dataset.readers import iter_hairstyles

    cfg = cpu_tiny().model
    truth = {h.ident.hairstyle_id: h for h in iter_hairstyles(built, split="train")}
    samples = _samples(built)
    assert sorted(s.hairstyle_id for s in samples) == sorted(truth)
    for s in samples:
        h = truth[s.hairstyle_id]
        kind = s.seq.kind
        assert kind[0] == SOS and kind[-1] == EOS
        assert (kind == MOS).sum() == len(h.card_length) - 1
        assert (kind == POINT).sum() == len(h.points)
        values = decode_points(s.seq.levels[kind == POINT], cfg.tokenizer)
        # within half of the coarsest position level (y's 96 levels over [-0.5, 0])
        assert np.abs(values[:, :3] - h.points).max() <= 0.5 / 96 / 2 + 1e-9
        assert s.cloud.shape == (min(cfg.condition.n_points, 10_000), 6)
    again = _samples(built)
    np.testing.assert_array_equal(samples[0].cloud, again[0].cloud)
    ds = ShardDataset.of_model(built, built / POINTCLOUDS_DIR, cfg, "train", seed=0)
    ds.set_epoch(1)
    other = {s.hairstyle_id: s.cloud for s in ds}
    assert not np.array_equal(other[samples[0].hairstyle_id], samples[0].cloud)
