"""The figures of an evaluation: its rows (one per test hairstyle, :mod:`model.evaluate`)
summed up per method and metric, with the failures and the sampling settings."""

from __future__ import annotations

import numpy as np

from model.metrics import NAMES, median_interval
from model.sample import SampleConfig

#: the scored methods: the model and its baselines
METHODS = ("model", "random_train", "retrieval", "floor")


def _stat(values) -> dict | None:
    v = np.array([x for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "median_ci95": list(median_interval(v)),
    }


def summarize(rows: list[dict], seconds: float, sample: SampleConfig) -> dict:
    """Means, medians and the medians' 95% bootstrap intervals over every test hairstyle
    (a failed sample counts, scored worst), failure counts, and the sampling settings."""
    n = len(rows)
    failures = {k: sum(r["failed"] == k for r in rows) for k in ("no_cards", "max_tokens")}
    out: dict = {
        "hairstyles": n,
        "failures": failures,
        # where the reference points came from: the source mesh, or the stored cloud
        # (no source files given, as in the DVC stage)
        "reference": {k: sum(r["reference"] == k for r in rows) for k in ("source", "cloud")},
        "sampling": {
            "temperature": sample.temperature,
            # a card's first point drawn at its own temperature (None: ``temperature``)
            "root_temperature": sample.root_temperature,
            "top_k": sample.top_k,
            "seed": sample.seed,
            # the one draw of greedy decoding: the root after a cut copy, at this
            # temperature with the seeded generator (model/rules.py)
            "copy_temperature": sample.copy_temperature if sample.copy_points else None,
            "copy_draws": sum(r["copies"] for r in rows),
        },
        "seconds_per_hairstyle": seconds / max(n, 1),
        "eos_rate": float(np.mean([r["ended"] == "eos" for r in rows])) if n else None,
        "cards_ratio": float(np.median([r["cards_pred"] / r["cards_true"] for r in rows]))
        if n
        else None,
    }
    for method in METHODS:
        out[method] = {k: _stat(r.get(f"{method}_{k}") for r in rows) for k in NAMES}
    out["model"].update({f"card_{k}": _stat(r.get(f"model_card_{k}") for r in rows) for k in NAMES})
    for k in ("cards_true", "cards_pred", "copies", "tokens", "tokens_per_triangle"):
        out[k] = _stat(r[k] for r in rows)
    med = {m: (out[m]["chamfer"] or {}).get("median") for m in METHODS}
    out["model_beats"] = {
        b: med["model"] is not None and med[b] is not None and med["model"] < med[b]
        for b in ("random_train", "retrieval")
    }
    return out
