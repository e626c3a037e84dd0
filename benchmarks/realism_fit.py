"""The grammar's params fitted to real hair, and the fit cross-validated.

A fit, on a set of real files, sees no file outside the set:

1. a seeded random search: ``candidates`` draws grammar params (the scales and the style
   mix of ``synthesize``) around the grammar's own (:func:`origin`: every scale 1, every
   style the same weight), never around params.yaml's, which is itself a fit on files a
   fold holds out; each one's corpus is built and scored once (the pool is shared by
   every fit); the fit starts from the candidate with the best score on its files;
2. the style mix: each style's weight becomes the share of its files whose nearest
   generated hairstyle is of that style (with a prior of one file per style, the weight
   kept for hair the set does not show), built and scored;
3. moment matching, ``MATCH_STEPS`` times from the best so far: each scale moves by the
   ratio of its files' per-card median to the corpus's (``MATCHED``), built and scored;
   the fit is the best-scoring of them all.

A fold's fit is made on the other folds' files, then the held fold is measured with it;
the fit on all files is what params.yaml may take, once its distribution is within the
tolerances.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np

from stages.synthesize.styles import STYLES

#: the grammar's scales the search moves (``synthesize.<name>``)
SCALES = (
    "head_scale",
    "length_scale",
    "curl_scale",
    "cards_scale",
    "width_scale",
    "spacing_scale",
    "crown_scale",
)
STYLE_WEIGHTS = tuple(f"style_{s}" for s in STYLES)
#: how far a candidate's scale moves from the origin's (a factor up to e^0.3 = 1.35 either
#: way) and a style's weight (up to e^1.2 = 3.3)
SCALE_STEP = 0.3
WEIGHT_STEP = 1.2
#: the distribution's tolerances the score penalizes beyond: a per-card median more than
#: 10% off the real one, a length share more than 10 points off
MEDIAN_TOLERANCE = np.log(1.1)
SHARE_TOLERANCE = 0.10
#: the per-card medians the score compares (keys of ``realism.card_stats``)
FITTED_STATS = ("points", "width", "turning", "root_depth", "arc_length", "cards")


def origin() -> dict[str, float]:
    """The grammar's own params, fitted to nothing: every scale 1, every style alike."""
    weight = round(1.0 / len(STYLES), 3)
    return {k: 1.0 for k in SCALES} | {k: weight for k in STYLE_WEIGHTS}


def candidates(n: int, seed: int) -> list[dict[str, float]]:
    """``n`` sets of ``synthesize`` overrides drawn around :func:`origin`; the first is
    the origin itself."""
    rng = np.random.default_rng(seed)
    start = origin()
    out = [start]
    for _ in range(n - 1):
        c = {
            k: round(start[k] * float(np.exp(rng.uniform(-SCALE_STEP, SCALE_STEP))), 3)
            for k in SCALES
        }
        for k in STYLE_WEIGHTS:
            c[k] = round(start[k] * float(np.exp(rng.uniform(-WEIGHT_STEP, WEIGHT_STEP))), 3)
        out.append(c)
    return out


def tag(overrides: dict[str, float]) -> str:
    """A short, stable name of a candidate's overrides (its cache key)."""
    if not overrides:
        return "base"
    text = json.dumps(overrides, sort_keys=True).encode()
    return hashlib.sha256(text).hexdigest()[:8]


@dataclasses.dataclass
class Scored:
    """One candidate measured: its overrides, the nearest ratio of every real file, the
    generated per-card medians and the short / medium / long shares."""

    overrides: dict[str, float]
    ratios: np.ndarray
    medians: dict[str, float]
    shares: np.ndarray
    nearest: list[str]  # the style of every real file's nearest generated hairstyle
    step: str = ""  # which of a fit's steps it is (a fit's result)


@dataclasses.dataclass
class RealSet:
    """The real files' per-card values, kept per file so any subset's medians can be taken."""

    per_file: list[dict[str, np.ndarray]]
    classes: np.ndarray  # each file's length class: 0 short, 1 medium, 2 long

    def medians(self, files: np.ndarray) -> dict[str, float]:
        return {
            k: float(np.median(np.concatenate([self.per_file[i][k] for i in files])))
            for k in FITTED_STATS
        }

    def shares(self, files: np.ndarray) -> np.ndarray:
        return np.bincount(self.classes[files], minlength=3) / len(files)


def score(c: Scored, real: RealSet, files: np.ndarray) -> float:
    """Lower is better: the median and a quarter of the worst nearest ratio over ``files``,
    plus penalties for the per-card medians and length shares outside the tolerances."""
    r = c.ratios[files]
    want = real.medians(files)
    off = sum(
        max(abs(np.log(max(c.medians[k], 1e-9) / max(want[k], 1e-9))) - MEDIAN_TOLERANCE, 0.0)
        for k in FITTED_STATS
    )
    share_off = np.maximum(np.abs(c.shares - real.shares(files)) - SHARE_TOLERANCE, 0.0).sum()
    return float(np.median(r) + 0.25 * r.max() + 2.0 * (off + share_off))


def folds(n_files: int, k: int, seed: int) -> list[np.ndarray]:
    """``k`` folds of the files' indices, a seeded shuffle dealt round."""
    order = np.random.default_rng(seed).permutation(n_files)
    return [np.sort(order[i::k]) for i in range(k)]


@dataclasses.dataclass
class CrossValidated:
    held: np.ndarray  # each file's ratio, measured with the fit of the folds it is not in
    fits: list[Scored]  # each fold's fit
    fit_all: Scored  # the fit on every file


def cross_validate(
    pool: list[Scored],
    real: RealSet,
    fold_files: list[np.ndarray],
    evaluate,
) -> CrossValidated:
    n = len(real.per_file)
    everyone = np.arange(n)
    held = np.full(n, np.nan)
    fits = []
    for test in fold_files:
        f = fit(pool, real, np.setdiff1d(everyone, test), evaluate)
        fits.append(f)
        held[test] = f.ratios[test]
    return CrossValidated(held, fits, fit(pool, real, everyone, evaluate))


#: each scale, the per-card median (or cards per hairstyle) it is matched to, and the
#: power of the ratio real / generated it moves by (points per card fall as the spacing
#: grows; the length scale moves only the part below the hair line, so it moves further)
MATCHED = {
    "spacing_scale": ("points", -1.0),
    "width_scale": ("width", 1.0),
    "curl_scale": ("turning", 1.5),
    "crown_scale": ("root_depth", 1.0),
    "length_scale": ("arc_length", 1.3),
    "cards_scale": ("cards", 1.0),
}
#: the moment-matching steps; a factor's move per step is capped (a quarter either way)
MATCH_STEPS = 3
MAX_MOVE = 1.25
#: the style mix's prior: one file's worth of nearest hairstyles per style, so that a
#: style no fitted file is nearest to keeps a share for the files it might serve
MIX_PRIOR = 1.0


def full(overrides: dict[str, float]) -> dict[str, float]:
    """Every searched param's value: the origin's, then ``overrides`` (never params.yaml's)."""
    x = origin()
    return {k: float(overrides.get(k, x[k])) for k in (*SCALES, *STYLE_WEIGHTS)}


def matched(c: Scored, real: RealSet, files: np.ndarray) -> dict[str, float]:
    """The overrides one moment-matching step of the scales makes from ``c`` on ``files``."""
    x = full(c.overrides)
    want = real.medians(files)
    for key, (stat, power) in MATCHED.items():
        move = (want[stat] / max(c.medians[stat], 1e-9)) ** power
        x[key] = round(x[key] * float(np.clip(move, 1 / MAX_MOVE, MAX_MOVE)), 3)
    return x


def mixed(c: Scored, files: np.ndarray) -> dict[str, float]:
    """``c``'s overrides with the style mix of ``files``' nearest generated hairstyles."""
    x = full(c.overrides)
    counts = {s: MIX_PRIOR for s in STYLES}
    for i in files:
        counts[c.nearest[i]] += 1.0
    total = sum(counts.values())
    return x | {f"style_{s}": round(n / total, 3) for s, n in counts.items()}


def fit(
    pool: list[Scored],
    real: RealSet,
    files: np.ndarray,
    evaluate,
) -> Scored:
    """The fit on ``files`` alone: the pool's best, its style mix, then moment matching.
    ``evaluate(overrides) -> Scored`` builds and scores a corpus (cached)."""
    start = min(pool, key=lambda c: score(c, real, files))
    steps = {"searched": start, "mixed": evaluate(mixed(start, files))}
    for k in range(MATCH_STEPS):
        best = min(steps.values(), key=lambda c: score(c, real, files))
        steps[f"matched {k + 1}"] = evaluate(matched(best, real, files))
    step = min(steps, key=lambda k: score(steps[k], real, files))
    return dataclasses.replace(steps[step], step=step)
