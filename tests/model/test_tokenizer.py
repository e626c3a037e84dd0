"""Piecewise discretization and the token sequence."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from model.tokenizer import (
    ATTRIBUTES,
    EOS,
    MOS,
    POINT,
    SOS,
    TokenizerConfig,
    build_sequence,
    decode_points,
    discretize,
    encode_points,
    split_sequence,
    undiscretize,
)

CFG = TokenizerConfig()


def test_paper_levels():
    assert CFG.n_levels == (512, 512, 512, 128, 128)


@given(st.sampled_from(ATTRIBUTES), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=50))
def test_round_trip_within_half_a_level(attr, fracs):
    pw = CFG.attribute(attr)
    e = np.asarray(pw.edges)
    values = e[0] + np.asarray(fracs) * (e[-1] - e[0])
    back = undiscretize(discretize(values, **asdict(pw)), **asdict(pw))
    seg = np.clip(np.searchsorted(e, values, side="right") - 1, 0, len(pw.levels) - 1)
    half = (e[seg + 1] - e[seg]) / np.asarray(pw.levels)[seg] / 2
    assert (np.abs(back - values) <= half + 1e-12).all()


def test_worked_values():
    w = asdict(CFG.width)
    assert discretize(np.array([0.0, 0.0299, 0.03, 0.1, 0.5]), **w).tolist() == [
        0,
        63,
        64,
        127,
        127,
    ]


def test_sequence_layout_and_inverse():
    levels = np.arange(7 * 5).reshape(7, 5)
    seq = build_sequence(levels, np.array([3, 2, 2]), CFG)
    assert seq.kind.tolist() == [
        SOS,
        POINT,
        POINT,
        POINT,
        MOS,
        POINT,
        POINT,
        MOS,
        POINT,
        POINT,
        EOS,
    ]
    pts, lens = split_sequence(seq)
    assert (pts == levels).all() and lens.tolist() == [3, 2, 2]


def test_six_thousand_points_fit():
    lens = np.full(120, 50)  # 6,000 points
    seq = build_sequence(np.zeros((6000, 5), int), lens, CFG)
    assert len(seq) == 6000 + 120 + 1 <= CFG.max_length


def test_encode_decode_points():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.4, 0.4, (100, 3))
    w, t = rng.uniform(0, 0.09, 100), rng.uniform(0, 0.09, 100)
    back = decode_points(encode_points(pts, w, t, CFG), CFG)
    assert np.abs(back[:, :3] - pts).max() <= 0.8 / 96 / 2 + 1e-12
    assert np.abs(back[:, 3] - w).max() <= 0.07 / 64 / 2 + 1e-12
