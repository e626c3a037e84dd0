"""The realism fit's cross-validation: the held fold never guides its fit."""

from __future__ import annotations

import hashlib

import numpy as np

from benchmarks import realism_fit as fit
from stages.synthesize.styles import STYLES

N_FILES = 12
LONG = ("long_straight", "wavy_long", "hime", "ponytail", "twin_tails")


def toy_corpus(overrides: dict[str, float], noise: dict[int, float] | None = None) -> fit.Scored:
    """A stand-in for a built corpus: its medians follow its scales (as the grammar's
    do), its ratios are a fixed function of its params; ``noise`` rescales some files'."""
    x = fit.full(overrides)
    medians = {
        "points": 25.0 / x["spacing_scale"],
        "width": 0.019 * x["width_scale"],
        "turning": 8.6 * x["curl_scale"] ** 0.7,
        "root_depth": 0.023 * x["crown_scale"],
        "arc_length": 0.24 * x["length_scale"] ** 0.8,
        "cards": 66.0 * x["cards_scale"],
    }
    long = sum(x[f"style_{s}"] for s in LONG)
    short = sum(x[f"style_{s}"] for s in STYLES if s not in LONG)
    shares = np.array([short, 0.0, long]) / (short + long)
    seed = int(hashlib.sha256(fit.tag(overrides).encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng(seed)
    ratios = rng.uniform(1.1, 3.0, N_FILES)
    nearest = [STYLES[i] for i in rng.integers(len(STYLES), size=N_FILES)]
    for i, k in (noise or {}).items():
        ratios[i] *= k
        nearest[i] = STYLES[int(k * 100) % len(STYLES)]
    return fit.Scored(overrides, ratios, medians, shares, nearest)


def toy_real(rng) -> fit.RealSet:
    per_file = [
        {
            "points": rng.normal(27, 3, 40),
            "width": rng.normal(0.021, 0.002, 40),
            "turning": rng.normal(10.0, 1.0, 40),
            "root_depth": rng.normal(0.027, 0.003, 40),
            "arc_length": rng.normal(0.23, 0.03, 40),
            "cards": np.array([rng.normal(60, 10)]),
        }
        for _ in range(N_FILES)
    ]
    return fit.RealSet(per_file, rng.choice(3, N_FILES, p=[0.7, 0.1, 0.2]))


def test_the_held_fold_never_guides_its_fit():
    rng = np.random.default_rng(0)
    real = toy_real(rng)
    cands = fit.candidates(6, seed=3)
    folds = fit.folds(N_FILES, 4, seed=1)
    cv = fit.cross_validate([toy_corpus(c) for c in cands], real, folds, toy_corpus)
    assert sorted(np.concatenate(folds).tolist()) == list(range(N_FILES))
    assert not np.isnan(cv.held).any()
    for k, test in enumerate(folds):
        # the held files' ratios, nearest styles and cards made up anew: the fold's fit
        # must not move
        noise = {int(i): float(rng.uniform(0.2, 5.0)) for i in test}
        scrambled = fit.RealSet(list(real.per_file), real.classes.copy())
        for i in test:
            scrambled.per_file[i] = {key: v * 3.0 for key, v in real.per_file[i].items()}
            scrambled.classes[i] = 2 - scrambled.classes[i]

        def evaluate(over, noise=noise):
            return toy_corpus(over, noise)

        pool = [evaluate(c) for c in cands]
        train = np.setdiff1d(np.arange(N_FILES), test)
        again = fit.fit(pool, scrambled, train, evaluate)
        assert again.overrides == cv.fits[k].overrides, k
        # ... and the held files are measured with it
        np.testing.assert_array_equal(cv.held[test], toy_corpus(cv.fits[k].overrides).ratios[test])


def test_moment_matching_brings_the_medians_within_ten_percent():
    rng = np.random.default_rng(2)
    real = toy_real(rng)
    everyone = np.arange(N_FILES)
    c = toy_corpus({})
    for _ in range(4):
        c = toy_corpus(fit.matched(c, real, everyone))
    want = real.medians(everyone)
    for key in fit.FITTED_STATS:
        assert abs(np.log(c.medians[key] / want[key])) < np.log(1.1), key


def test_params_yaml_never_guides_the_cross_validation():
    # params.yaml is itself a fit on every file, the held ones included: the search starts
    # from the grammar's own params, and every candidate and every fit names every
    # searched param, so none of them falls back to params.yaml's
    assert fit.candidates(6, seed=3)[0] == fit.origin()
    assert {fit.origin()[k] for k in fit.SCALES} == {1.0}
    assert len({fit.origin()[k] for k in fit.STYLE_WEIGHTS}) == 1
    searched = {*fit.SCALES, *fit.STYLE_WEIGHTS}
    cands = fit.candidates(6, seed=3)
    assert all(set(c) == searched for c in cands)
    real = toy_real(np.random.default_rng(4))
    folds = fit.folds(N_FILES, 3, seed=2)
    cv = fit.cross_validate([toy_corpus(c) for c in cands], real, folds, toy_corpus)
    assert all(set(f.overrides) == searched for f in (*cv.fits, cv.fit_all))
