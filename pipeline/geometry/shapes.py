"""The two repeating-unit shapes and the standardization between them (supplementary C).

A diamond ring is measured by its two diagonals. A triangle ring (isosceles) is measured
by its base vector and the base-midpoint-to-apex vector; standardizing reflects the apex
across the base, so the diamond's centre is the base midpoint and its second diagonal
is twice the height.
"""

from __future__ import annotations

import numpy as np

#: ring sizes of the two unit shapes
DIAMOND_K, TRIANGLE_K = 4, 3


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
    tri = (point_k == TRIANGLE_K)[:, None]
    return np.where(tri, points - axis_b / 3.0, points), np.where(tri, 2.0 * axis_b, axis_b)


def unit_dims(
    axis_a: np.ndarray, axis_b: np.ndarray, point_k: np.ndarray, *, standardized: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Lengths of the two diagonals of each (standardized) unit.

    Returns
    -------
    la, lb : (p,) float64 each
    """
    la = np.linalg.norm(axis_a, axis=1)
    lb = np.linalg.norm(axis_b, axis=1)
    if not standardized:
        lb = np.where(point_k == TRIANGLE_K, 2.0 * lb, lb)
    return la, lb
