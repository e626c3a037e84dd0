"""The inference rules against the truth: an oracle that predicts each next true token.

Fed the true sequences of a built corpus as if a model had predicted them, the sampler's
rules (MOS, the spline stop, EOS after 10 cards, root verification, copies, length
normalization) must leave every true hairstyle as it is. A rule that cuts true cards
would judge every model by a wrong yardstick.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from animehair.build import chain
from model.sample import SampleConfig, generate
from model.tokenizer import (
    EOS,
    MOS,
    POINT,
    TokenizerConfig,
    build_sequence,
    decode_points,
    encode_points,
)
from pipeline.dataset.readers import find_cloud, iter_hairstyles
from pipeline.dataset.records import Rejected
from pipeline.run.io import input_files
from pipeline.run.layout import default_clouds
from pipeline.run.params import default_params
from pipeline.run.runner import SourceFile, apply_chain

#: a logit far beyond any threshold
SURE = 30.0


class Oracle:
    """The decoding interface of :class:`model.network.HairTransformer`, answering with
    the next true token of each sequence (f carries the index of that token)."""

    def __init__(self, seqs, tok: TokenizerConfig):
        self.cfg = SimpleNamespace(tokenizer=tok)
        self.seqs = seqs
        self.n_levels = tok.n_levels

    def eval(self):
        return self

    def start(self, clouds, *, use_cache=True, capacity=None):
        state = {"t": np.ones(len(self.seqs), dtype=np.int64)}
        return self._f(state), state

    def step(self, state, kind, levels):
        state["t"] += 1
        return self._f(state)

    def _f(self, state):
        return torch.from_numpy(state["t"].copy())[:, None]

    def _next(self, f):
        t = f[:, 0].numpy()
        kind = np.array([s.kind[min(i, len(s) - 1)] for s, i in zip(self.seqs, t, strict=True)])
        levels = np.stack([s.levels[min(i, len(s) - 1)] for s, i in zip(self.seqs, t, strict=True)])
        return kind, levels

    def stop_logits(self, f):
        kind, _ = self._next(f)
        mos = torch.from_numpy(np.where(kind == MOS, SURE, -SURE))
        eos = torch.from_numpy(np.where(kind == EOS, SURE, -SURE))
        return mos, eos

    def _one_hot(self, f, attribute):
        kind, levels = self._next(f)
        out = torch.full((len(kind), self.n_levels[attribute]), -SURE)
        out[torch.arange(len(kind)), torch.from_numpy(levels[:, attribute])] = SURE
        return out

    def position_logits(self, f, levels=None, axes=(0, 1, 2)):
        return [self._one_hot(f, a) for a in axes]

    def width_logits(self, f, levels):
        return self._one_hot(f, 3)

    def thickness_logits(self, f, levels):
        return self._one_hot(f, 4)


def assert_unchanged_by_every_rule(truths, inputs) -> int:
    """Feed the true hairstyles through the sampler with every rule on (the defaults, the
    copy rule among them), ``inputs`` their clouds for root verification; returns the true points
    fed."""
    tok = TokenizerConfig()
    seqs, levels = [], []
    for h in truths:
        lv = encode_points(h.points, h.width, h.thickness, tok)
        levels.append(lv)
        seqs.append(build_sequence(lv, h.card_length, tok))
    # every rule on: the defaults, the copy rule among them (named here, so that a change
    # of its default cannot switch it off in this test)
    cfg = SampleConfig(temperature=0.0, copy_points=6)
    assert cfg.mos and cfg.spline_stop and cfg.root_check and cfg.length_norm
    out = generate(Oracle(seqs, tok), torch.zeros(len(truths), 1, 6), cfg, input_points=inputs)
    for h, lv, seq, g in zip(truths, levels, seqs, out, strict=True):
        assert g.ended == "eos", h.ident.source
        assert g.n_tokens == len(seq), h.ident.source
        assert g.events == {
            "mos": len(h.card_length) - 1,
            "spline_stop": 0,
            "root_fixed": 0,
            "hard_stop": 0,
            "eos_ignored": 0,
            "copy": 0,
        }, h.ident.source
        np.testing.assert_array_equal(g.card_length, h.card_length)
        want = decode_points(lv, tok)
        np.testing.assert_array_equal(np.column_stack([g.points, g.width, g.thickness]), want)
    return int((np.concatenate([s.kind for s in seqs]) == POINT).sum())


def test_true_hairstyles_pass_every_rule_unchanged(built):
    truths = list(iter_hairstyles(built))
    assert len(truths) >= 8
    clouds = default_clouds(built)
    inputs = [find_cloud(clouds, h.ident.hairstyle_id)[:, :3] for h in truths]
    assert assert_unchanged_by_every_rule(truths, inputs) > 10_000


def test_real_vroid_hairstyles_pass_every_rule_unchanged(real_vroid):
    # real hair shares roots and runs cards side by side far more than the generator's
    # (the copy rule): the rules must leave it as it is too. Every valid card kept;
    # each hairstyle's own control points stand in for its cloud
    params = default_params().replace(gates={"min_recall": 0.0})
    records = [
        apply_chain(SourceFile(real_vroid / f, f), chain(), params) for f in input_files(real_vroid)
    ]
    truths = [r for r in records if not isinstance(r, Rejected)]
    # the length normalization ends a card at hard_stop points by design: cards longer
    # than that (the twin tails of annie0329_vivi, 139-151 points) cannot come out whole
    # (docs/experiments.md); every other hairstyle must pass unchanged
    limit = SampleConfig().hard_stop
    too_long = sorted(h.ident.source for h in truths if h.card_length.max() > limit)
    assert too_long == ["unity/annie0329_vivi.glb"], too_long
    truths = [h for h in truths if h.ident.source not in too_long]
    assert len(truths) >= 3
    assert assert_unchanged_by_every_rule(truths, [h.points for h in truths]) > 2_000
