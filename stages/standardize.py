"""Standardize: triangle units become diamonds (paper, supplementary C).

The apex of an isosceles triangle ring is reflected across its base edge: the diamond's
centre is the base midpoint, its diagonals the base (w) and twice the height (t). The
original shape stays in ``card_k`` and the apex side is recorded at parameterization,
so the triangle can be rebuilt.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.cards import card_index
from pipeline.params import StandardizeParams
from pipeline.records import Cards

STAGE = "standardize"


def triangles_to_diamonds(
    points: np.ndarray, axis_b: np.ndarray, point_k: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Base midpoint and the reflected diagonal of every triangle ring.

    The centroid of a triangle ring lies a third of the height above the base:
    ``centroid = midpoint + height / 3``, so ``midpoint = centroid - axis_b / 3``.

    Parameters
    ----------
    points : (p, 3) float64
        Ring centroids.
    axis_b : (p, 3) float64
        Base-midpoint-to-apex vectors (zero on apex points).
    point_k : (p,) int
        Ring size of each point's card.

    Returns
    -------
    points, axis_b : (p, 3) float64 each, unchanged where k != 3
    """
    tri = (point_k == 3)[:, None]
    return np.where(tri, points - axis_b / 3.0, points), np.where(tri, 2.0 * axis_b, axis_b)


def unit_dims(axis_a: np.ndarray, axis_b: np.ndarray, point_k: np.ndarray, *, standardized: bool):
    """Lengths of the two diagonals of each (standardized) unit, (p,) each."""
    la = np.linalg.norm(axis_a, axis=1)
    lb = np.linalg.norm(axis_b, axis=1)
    if not standardized:
        lb = np.where(point_k == 3, 2.0 * lb, lb)
    return la, lb


def standardize_cards(cards: Cards, p: StandardizeParams | None = None) -> Cards:
    if cards.standardized:
        return cards
    point_k = cards.card_k[card_index(cards.card_length)]
    points, axis_b = triangles_to_diamonds(cards.points, cards.axis_b, point_k)
    return dataclasses.replace(cards, points=points, axis_b=axis_b, standardized=True)


def main() -> None:
    from pipeline.stage import run_stage

    run_stage(STAGE)


if __name__ == "__main__":
    main()
