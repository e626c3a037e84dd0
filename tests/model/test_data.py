"""Reading the built shards into samples: whole sequences, and restarts at a later card."""

from __future__ import annotations

import numpy as np

from model.config import tiny
from model.data import ShardDataset
from model.tokenizer import EOS, MOS, POINT, SOS
from pipeline.layout import POINTCLOUDS_DIR


def _samples(built, **kw):
    cfg = tiny().model
    ds = ShardDataset.of_model(built, built / POINTCLOUDS_DIR, cfg, "train", seed=0, **kw)
    return list(ds)


def test_restarts_are_the_whole_sequences_from_a_later_card_on(built):
    whole = _samples(built)
    restarted = _samples(built, restart_prob=1.0)
    assert [s.hairstyle_id for s in whole] == [s.hairstyle_id for s in restarted]
    n_restarts = 0
    for w, r in zip(whole, restarted, strict=True):
        # the same cloud subsample: a restart draws after it
        np.testing.assert_array_equal(w.cloud, r.cloud)
        n_cards = int((w.seq.kind == MOS).sum()) + 1
        if n_cards == 1:
            assert r.skipped == 0 and len(r.seq) == len(w.seq)
            continue
        n_restarts += 1
        assert 1 <= r.first_card < n_cards
        assert r.seq.kind[0] == SOS and r.seq.kind[1] == POINT and r.seq.kind[-1] == EOS
        # what is left out is exactly the first cards and the MOS closing each
        skipped = w.seq.kind[1 : r.skipped + 1]
        assert (skipped == MOS).sum() == r.first_card and skipped[-1] == MOS
        np.testing.assert_array_equal(r.seq.kind[1:], w.seq.kind[r.skipped + 1 :])
        np.testing.assert_array_equal(r.seq.levels[1:], w.seq.levels[r.skipped + 1 :])
    assert n_restarts > 0
    # restart_prob 0 leaves every sample whole
    assert all(s.skipped == 0 and s.first_card == 0 for s in whole)
