"""Parameterize: root-to-tip control points, cards in sequence order, width vs thickness.

- Root: the card end closer to the anchor (0, y95, 0), y95 the 95th percentile of the
  cards' highest points; points run root to tip.
- Order: cards by atan2(mean_x, mean_z) ascending (starting behind the head).
- Width: the diagonal better aligned with the solved normal n_i (docs/architecture.md),
  which is the direction the inverse rebuilds the width along; thickness the other.
- Apex side of a triangle card: which rebuilt axis (+-psi: 1, +-omega: 2) and which
  sign its apex lies on, so the original triangle can be rebuilt.
"""

from __future__ import annotations

import functools

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import Cards, Hairstyle, with_stats
from pipeline.geometry.arrays import card_index, card_offsets
from pipeline.geometry.frames import frames
from pipeline.geometry.shapes import TRIANGLE_K
from pipeline.run.errors import stage_entry
from pipeline.run.params import ParameterizeParams
from pipeline.run.runner import StageSpec, run_stage
from schemas import CardShape

STAGE = "parameterize"


def orient_and_order(points: np.ndarray, lengths: np.ndarray, *, anchor_percentile: float = 95.0):
    """Point permutation that puts each card root first and the cards in sequence order.

    Returns
    -------
    perm : (p,) int64
        ``points[perm]`` is the parameterized sequence.
    card_order : (c,) int64
        Old card index of each new card.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    c = len(lengths)
    if c == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    card = card_index(lengths)
    start = card_offsets(lengths)
    end = start + lengths - 1
    ymax = np.maximum.reduceat(points[:, 1], start)  # no card is empty (units)
    anchor = np.array([0.0, np.percentile(ymax, anchor_percentile), 0.0])
    d_first = np.linalg.norm(points[start] - anchor, axis=1)
    d_last = np.linalg.norm(points[end] - anchor, axis=1)
    flip = d_last < d_first
    # per-card sums as np.add.at makes them (in point order), ten times faster
    mean = np.stack([np.bincount(card, weights=points[:, d], minlength=c) for d in range(3)], 1)
    mean /= lengths[:, None]
    card_order = np.argsort(np.arctan2(mean[:, 0], mean[:, 2]), kind="stable")
    # within-card positions, reversed for flipped cards
    new_len = lengths[card_order]
    new_card = card_index(new_len)
    pos = np.arange(len(points)) - card_offsets(new_len)[new_card]
    old = card_order[new_card]
    pos = np.where(flip[old], lengths[old] - 1 - pos, pos)
    return start[old] + pos, card_order


def assign_width(axis_a: np.ndarray, axis_b: np.ndarray, normals: np.ndarray):
    """Width = the axis better aligned with the normal; returns width, thickness and
    whether axis_b is the width axis, (p,) each."""
    la = np.linalg.norm(axis_a, axis=1)
    lb = np.linalg.norm(axis_b, axis=1)
    ca = np.abs(np.einsum("pi,pi->p", axis_a, normals)) / np.maximum(la, 1e-300)
    cb = np.abs(np.einsum("pi,pi->p", axis_b, normals)) / np.maximum(lb, 1e-300)
    b_is_width = cb > ca
    return np.where(b_is_width, lb, la), np.where(b_is_width, la, lb), b_is_width


def parameterize_cards(cards: Cards, p: ParameterizeParams) -> Hairstyle:
    if not cards.standardized:
        raise ValueError("parameterize takes standardized cards (the standardize stage's)")
    perm, order = orient_and_order(
        cards.points, cards.card_length, anchor_percentile=p.anchor_percentile
    )
    lengths = cards.card_length[order]
    k = cards.card_k[order]
    pts, ax_a, ax_b = cards.points[perm], cards.axis_a[perm], cards.axis_b[perm]
    fr = frames(pts, lengths)
    width, thickness, b_is_width = assign_width(ax_a, ax_b, fr.omega)
    # apex side of triangles: the apex lies along +axis_b
    card = card_index(lengths)
    along = np.where(
        b_is_width, np.einsum("pi,pi->p", ax_b, fr.omega), np.einsum("pi,pi->p", ax_b, fr.psi)
    )
    real = np.linalg.norm(ax_b, axis=1) > 0
    vote = np.bincount(card[real], weights=np.sign(along[real]), minlength=len(lengths))
    axis_code = np.where(
        np.bincount(card[real], weights=b_is_width[real], minlength=len(lengths))
        > np.bincount(card[real], minlength=len(lengths)) / 2,
        2,
        1,
    )
    apex_side = np.where(k == TRIANGLE_K, np.where(vote < 0, -1, 1) * axis_code, 0).astype(np.int8)
    shapes = [CardShape.TRIANGLE if kk == TRIANGLE_K else CardShape.DIAMOND for kk in k.tolist()]
    out = Hairstyle(
        cards.ident, lengths, shapes, apex_side, pts, width, thickness, stats=cards.stats
    )
    return with_stats(
        out,
        max_width=float(width.max(initial=0.0)),
        max_thickness=float(thickness.max(initial=0.0)),
        n_points=int(len(pts)),
    )


SPEC = StageSpec(
    name=STAGE,
    upstream="standardize",
    in_schema=schemas.CARDS_SCHEMA,
    out_schema=schemas.PARAMETERIZED_SCHEMA,
    read=rec.cards_from_table,
    write=functools.partial(rec.hairstyles_to_table, schema=schemas.PARAMETERIZED_SCHEMA),
    fn=parameterize_cards,
)


@stage_entry("parameterize")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
