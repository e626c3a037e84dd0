"""Geometric metrics of the paper (section 4.1 and table 4), on point sets in normalized units.

All distances are Euclidean (not squared). ``a`` is the prediction, ``b`` the ground truth.

- Chamfer: the SUM of the two directed mean nearest-neighbour distances, as the paper's
  table 1 and the official evaluation report it (a 0.01 shift gives 0.02);
- EMD: the mean distance of the exact optimal one-to-one assignment between 1,000-point
  seeded subsamples of both sets;
- Hausdorff: symmetric, the larger of the two directed maxima;
- Voxel-IoU: occupied voxels of a 16^3 grid over [-0.5, 0.5]^3 (the paper's text), and
  of a 32^3 grid (the official evaluation's), intersection over union.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

#: points per set for the exact EMD assignment (paper: 1,000-point subsample)
EMD_POINTS = 1000
VOXEL_RES = 16
#: the resolution the official evaluation code uses
VOXEL_RES_OFFICIAL = 32
VOXEL_RANGE = (-0.5, 0.5)


def _nn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point of ``a`` to its nearest point of ``b``, (n,)."""
    return cKDTree(b).query(a)[0]


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Chamfer distance: the sum of the two directed mean nearest-neighbour distances,
    ``mean_a min_b |a - b| + mean_b min_a |a - b|``."""
    return float(_nn(a, b).mean()) + float(_nn(b, a).mean())


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Hausdorff distance: the larger of the two directed max nearest-neighbour distances."""
    return max(float(_nn(a, b).max()), float(_nn(b, a).max()))


def subsample(x: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rows of ``x`` drawn without replacement by ``rng`` (all of ``x`` when it has
    no more)."""
    return x if len(x) <= n else x[rng.choice(len(x), size=n, replace=False)]


def emd(a: np.ndarray, b: np.ndarray, *, n: int = EMD_POINTS, seed: int = 0) -> float:
    """Earth Mover's distance: both sets subsampled (seeded) to the same ``min(n, |a|, |b|)``
    points, then the mean distance of the exact optimal one-to-one assignment
    (``scipy.optimize.linear_sum_assignment``)."""
    rng = np.random.default_rng(seed)
    m = min(n, len(a), len(b))
    sa, sb = subsample(a, m, rng), subsample(b, m, rng)
    cost = cdist(sa, sb)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def voxel_iou(a: np.ndarray, b: np.ndarray, *, res: int = VOXEL_RES, bounds=VOXEL_RANGE) -> float:
    """Intersection over union of the voxels (``res``^3 over ``bounds``^3) the sets occupy."""
    lo, hi = bounds

    def occupied(x):
        idx = np.clip(((x - lo) / (hi - lo) * res).astype(np.int64), 0, res - 1)
        return set(np.ravel_multi_index(idx.T, (res, res, res)).tolist())

    va, vb = occupied(a), occupied(b)
    union = len(va | vb)
    return len(va & vb) / union if union else 1.0


#: every metric, by name
NAMES = ("chamfer", "emd", "hausdorff", "voxel_iou", "voxel_iou_32")


def all_metrics(
    a: np.ndarray, b: np.ndarray, *, seed: int = 0, names: tuple[str, ...] = NAMES
) -> dict[str, float]:
    """The metrics ``names`` (default: all; the EMD's exact assignment costs the most)."""
    fns = {
        "chamfer": lambda: chamfer(a, b),
        "emd": lambda: emd(a, b, seed=seed),
        "hausdorff": lambda: hausdorff(a, b),
        "voxel_iou": lambda: voxel_iou(a, b),
        "voxel_iou_32": lambda: voxel_iou(a, b, res=VOXEL_RES_OFFICIAL),
    }
    return {k: fns[k]() for k in names}


#: cards compared with each card when matching: the nearest by centroid
MATCH_CANDIDATES = 8


def _match(src: list[np.ndarray], dst: list[np.ndarray], trees_src, trees_dst) -> list[int]:
    """For every card of ``src`` the card of ``dst`` of least Chamfer distance, among the
    ``MATCH_CANDIDATES`` nearest by centroid (the least-Chamfer card is one of them
    unless cards are far larger than their spacing)."""
    centres = np.array([d.mean(0) for d in dst])
    k = min(MATCH_CANDIDATES, len(dst))
    near = cKDTree(centres).query(np.array([s.mean(0) for s in src]), k=k)[1].reshape(len(src), k)
    out = []
    for i, cands in enumerate(near):
        cd = [
            trees_dst[j].query(src[i])[0].mean() + trees_src[i].query(dst[j])[0].mean()
            for j in cands
        ]
        out.append(int(cands[int(np.argmin(cd))]))
    return out


def card_metrics(
    pred_cards: list[np.ndarray], true_cards: list[np.ndarray], *, seed: int = 0
) -> dict:
    """Card-level variants (paper table 4): every predicted card is matched to the true card
    of least Chamfer distance and every true card to its nearest predicted card; the
    metrics of all matched pairs are averaged (both directions pooled)."""
    if not pred_cards or not true_cards:
        return {f"card_{k}": float("nan") for k in NAMES}
    tp, tt = [cKDTree(c) for c in pred_cards], [cKDTree(c) for c in true_cards]
    pairs = list(enumerate(_match(pred_cards, true_cards, tp, tt)))
    pairs += [(i, j) for j, i in enumerate(_match(true_cards, pred_cards, tt, tp))]
    rows = [all_metrics(pred_cards[i], true_cards[j], seed=seed) for i, j in pairs]
    return {f"card_{k}": float(np.mean([r[k] for r in rows])) for k in rows[0]}


#: the score of a failed sample (no card, or the token limit hit): the worst that any
#: prediction inside the character's box [-0.5, 0.5]^3 can score (its diagonal, sqrt 3,
#: for each directed distance; no voxel shared)
WORST = {
    "chamfer": 2 * np.sqrt(3.0),
    "emd": np.sqrt(3.0),
    "hausdorff": np.sqrt(3.0),
    "voxel_iou": 0.0,
    "voxel_iou_32": 0.0,
}

#: bootstrap resamples of an interval
BOOTSTRAP = 2000


def median_interval(values, *, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """The percentile bootstrap interval of the median of ``values`` (seeded)."""
    v = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    meds = np.median(v[rng.integers(0, len(v), size=(BOOTSTRAP, len(v)))], axis=1)
    lo, hi = np.quantile(meds, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)
