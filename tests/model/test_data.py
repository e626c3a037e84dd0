"""Reading the built shards into samples: whole sequences, restarts at a later card, and
squeezed or stretched hairstyles."""

from __future__ import annotations

import numpy as np

from model.config import tiny
from model.data import ShardDataset
from model.tokenizer import EOS, MOS, POINT, SOS, decode_points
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


def test_squeezed_and_stretched_samples_scale_the_hairstyle_and_its_cloud_alike(built):
    tok = tiny().model.tokenizer
    whole = _samples(built)
    shaped = _samples(built, augment_scale=0.2)
    factors = []
    for w, r in zip(whole, shaped, strict=True):
        assert w.hairstyle_id == r.hairstyle_id
        # the same subsample, x and z scaled by one factor about the vertical axis
        xz_w, xz_r = w.cloud[:, [0, 2]], r.cloud[:, [0, 2]]
        fh = float(np.linalg.lstsq(xz_w.reshape(-1, 1), xz_r.ravel())[0][0])
        np.testing.assert_allclose(r.cloud[:, [0, 2]], w.cloud[:, [0, 2]] * fh, atol=1e-5)
        # y by another about the top of the cloud
        fv, c = np.polyfit(w.cloud[:, 1], r.cloud[:, 1], 1)
        np.testing.assert_allclose(r.cloud[:, 1], w.cloud[:, 1] * fv + c, atol=1e-5)
        top = w.cloud[:, 1].max()
        assert abs(c - top * (1 - fv)) < 1e-5
        # normals: the inverse scale, unit length
        n = w.cloud[:, 3:] / np.array([fh, fv, fh])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        np.testing.assert_allclose(r.cloud[:, 3:], n, atol=1e-5)
        # the sequence: the same cards in the same order, points and widths moved alike
        np.testing.assert_array_equal(r.seq.kind, w.seq.kind)
        pw = decode_points(w.seq.levels[w.seq.kind == POINT], tok)
        pr = decode_points(r.seq.levels[r.seq.kind == POINT], tok)
        want = pw * fh  # x, z, width and thickness
        want[:, 1] = top + (pw[:, 1] - top) * fv
        # within a level or two of the coarsest step (0.4 / 96) either side
        np.testing.assert_allclose(pr, want, atol=0.01)
        factors += [fh, fv]
    assert 0.8 <= min(factors) and max(factors) <= 1.2
    assert max(factors) - min(factors) > 0.1  # drawn per sample, not one factor for all


def test_a_foreign_first_card_is_the_last_samples_and_only_the_own_cards_are_scored(built):
    import torch

    from model.data import collate
    from model.network import HairTransformer, LossWeights

    whole = _samples(built)
    swapped = _samples(built, foreign_first_card=1.0)
    assert [s.hairstyle_id for s in whole] == [s.hairstyle_id for s in swapped]
    n_swapped = 0
    for i, (w, s) in enumerate(zip(whole, swapped, strict=True)):
        np.testing.assert_array_equal(w.cloud, s.cloud)
        if s.loss_from == 0:  # the first sample, or a one-card hairstyle: its own
            np.testing.assert_array_equal(s.seq.kind, w.seq.kind)
            continue
        n_swapped += 1
        # SOS, then the first card of the last whole sample before it, points and MOS
        donor = next(d for d in reversed(whole[:i]) if (d.seq.kind == MOS).any())
        n0 = int(np.flatnonzero(donor.seq.kind == MOS)[0])  # SOS + its points
        assert s.loss_from == n0 + 1
        np.testing.assert_array_equal(s.seq.kind[1 : n0 + 1], donor.seq.kind[1 : n0 + 1])
        np.testing.assert_array_equal(s.seq.levels[1 : n0 + 1], donor.seq.levels[1 : n0 + 1])
        # then the own sequence from its second card on
        own = int(np.flatnonzero(w.seq.kind == MOS)[0]) + 1
        np.testing.assert_array_equal(s.seq.kind[n0 + 1 :], w.seq.kind[own:])
        np.testing.assert_array_equal(s.seq.levels[n0 + 1 :], w.seq.levels[own:])
    assert n_swapped > 0
    assert all(s.loss_from == 0 for s in whole)  # off: every token scored

    # the network scores the points from loss_from on only
    model = HairTransformer(tiny().model).eval()
    batch = collate(swapped[1:3])
    logits, _ = model(batch, LossWeights(40.0, 2000.0))
    nxt = batch.kind[:, 1:]
    target = torch.arange(1, nxt.shape[1] + 1)
    scored = (nxt == POINT) & (target[None, :] >= batch.loss_from[:, None])
    assert logits["x"].shape[0] == int(scored.sum()) < int((nxt == POINT).sum())
