"""Comparing pipeline output with the synthesized corpus's ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import schemas
from pipeline.dataset import records as rec


def load_truths(corpus: Path) -> dict[str, dict]:
    return {
        p.name.replace(".truth.json", ".vrm"): json.loads(p.read_text())
        for p in sorted(corpus.glob("*.truth.json"))
    }


def read_shards(out: Path) -> dict[str, rec.Hairstyle]:
    found = {}
    for path in sorted((out / "shards").glob("*.parquet")):
        for h in rec.hairstyles_from_table(schemas.read_table(path, schemas.HAIRSTYLE_SCHEMA)):
            found[h.ident.source] = h
    return found


def card_errors(h: rec.Hairstyle, truth: dict) -> dict:
    """Largest differences between a hairstyle and its truth (same card order)."""
    cards = truth["cards"]
    assert len(cards) == len(h.card_length), (len(cards), len(h.card_length))
    want = np.concatenate([np.asarray(c["points"]) for c in cards])
    lengths = [len(c["points"]) for c in cards]
    assert list(h.card_length) == lengths
    got = np.column_stack([h.points, h.width, h.thickness])
    return {
        "position": float(np.abs(got[:, :3] - want[:, :3]).max()),
        "width": float(np.abs(got[:, 3] - want[:, 3]).max()),
        "thickness": float(np.abs(got[:, 4] - want[:, 4]).max()),
        "shapes_match": h.card_shape == [c["shape"] for c in cards],
        "apex_match": list(h.apex_side) == [c["apex_side"] for c in cards],
    }
