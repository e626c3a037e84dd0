"""Per-point frames of control-point cards: tangents and the smooth solved normals.

The reconstruction frame of docs/architecture.md: tangent by a five-point stencil, normals
from one banded solve over all cards of a hairstyle, width direction omega = n and
thickness direction psi = n x tau. Cards are one concatenated array of points plus
``lengths`` (see :mod:`pipeline.geometry.arrays`); a card's points run root to tip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded

from pipeline.geometry.arrays import card_index, card_offsets, cross3, normalize

#: smoothness weight of the normal solve (paper, supplementary C)
NORMAL_SMOOTHNESS = 1.0
#: points of a card used for the PCA that fixes its first normal
PCA_POINTS = 5
#: five-point stencil of the tangent (forward orientation: root -> tip)
TANGENT_STENCIL = np.array([1.0 / 12.0, -2.0 / 3.0, 0.0, 2.0 / 3.0, -1.0 / 12.0])


def tangents(points: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Unit tangents by the five-point stencil, window clamped at the card ends.

    Parameters
    ----------
    points : (p, 3) float64
    lengths : (c,) int

    Returns
    -------
    tau : (p, 3) float64
        Pointing from root to tip; zero for single-point cards.
    """
    points = np.asarray(points, dtype=np.float64)
    card = card_index(lengths)
    start = card_offsets(lengths)[card]
    end = start + np.asarray(lengths, dtype=np.int64)[card] - 1
    at = np.arange(len(points))
    window = [np.clip(at + o, start, end) for o in range(-2, 3)]  # the 5 stencil points
    tau = np.empty((len(points), 3))
    for d, col in enumerate(np.ascontiguousarray(points.T)):  # on columns, in stencil order
        acc = TANGENT_STENCIL[0] * col[window[0]]
        for w, idx in zip(TANGENT_STENCIL[1:], window[1:], strict=True):
            acc = acc + w * col[idx]
        tau[:, d] = acc
    return normalize(tau)


def _first_normals(points: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """PCA normal of each card's first points, signed by the turn of its first bend.

    Returns
    -------
    n1 : (c, 3) float64
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    offsets = card_offsets(lengths)
    c = len(lengths)
    m = np.minimum(lengths, PCA_POINTS)
    idx = offsets[:, None] + np.minimum(
        np.arange(PCA_POINTS)[None, :], np.maximum(m - 1, 0)[:, None]
    )
    pts = points[idx]  # (c, 5, 3), the last point repeated on short cards
    valid = np.arange(PCA_POINTS)[None, :] < m[:, None]
    w = valid[..., None].astype(np.float64)
    mean = (pts * w).sum(1) / np.maximum(m, 1)[:, None]
    centred = (pts - mean[:, None, :]) * w
    cov = np.einsum("cki,ckj->cij", centred, centred)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    n1 = vecs[:, :, 0]
    # sign: along the binormal of the first bend, so that it is geometric, not solver noise
    d1 = pts[:, 1] - pts[:, 0]
    d2 = pts[:, np.minimum(2, PCA_POINTS - 1)] - pts[:, 1]
    turn = cross3(d1, d2)
    sign = np.where(np.einsum("ci,ci->c", n1, turn) < 0, -1.0, 1.0)
    n1 = n1 * sign[:, None]
    # cards of one or two points: any direction perpendicular to the first segment
    fallback = cross3(normalize(d1), np.array([0.0, 1.0, 0.0]))
    fallback = np.where(
        np.linalg.norm(fallback, axis=1, keepdims=True) > 1e-6,
        fallback,
        np.array([1.0, 0.0, 0.0]),
    )
    n1 = np.where((lengths < 3)[:, None], normalize(fallback), n1)
    return n1 if c else np.zeros((0, 3))


def solve_normals(
    points: np.ndarray, lengths: np.ndarray, *, smoothness: float = NORMAL_SMOOTHNESS
) -> np.ndarray:
    """Smooth normals of all cards in one sparse (banded) solve (docs/architecture.md).

    Minimizes ``sum n_i^T D_i n_i + lambda sum ||n_i - n_{i+1}||^2`` with
    ``D_i = d_prev d_prev^T + d_next d_next^T``; the block-tridiagonal system has
    ``A[i][i] = D_i + 2 lambda I`` and ``A[i][i+1] = A[i+1][i] = -lambda I``. The first
    normal of each card is fixed from PCA of its first points; all other normals of all
    cards are one block-diagonal system.

    Parameters
    ----------
    points : (p, 3) float64
    lengths : (c,) int
    smoothness : float
        lambda.

    Returns
    -------
    normals : (p, 3) float64, unit length
    """
    points = np.asarray(points, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.int64)
    p = len(points)
    if p == 0:
        return np.zeros((0, 3))
    card = card_index(lengths)
    offsets = card_offsets(lengths)
    first = np.zeros(p, dtype=bool)
    first[offsets[lengths > 0]] = True
    last = np.zeros(p, dtype=bool)
    last[(offsets + lengths - 1)[lengths > 0]] = True

    d_prev = np.zeros((p, 3))
    d_prev[1:] = points[1:] - points[:-1]
    d_prev[first] = 0.0
    d_next = np.zeros((p, 3))
    d_next[:-1] = points[:-1] - points[1:]
    d_next[last] = 0.0

    n1 = _first_normals(points, lengths)
    normals = np.zeros((p, 3))
    normals[first] = n1[card[first]]

    unknown = ~first
    if unknown.any():
        idx = np.nonzero(unknown)[0]  # points solved for, in order
        q = len(idx)
        lam = float(smoothness)
        # A is symmetric positive definite (PSD D_i plus lambda times a positive definite
        # path Laplacian) and banded: 3x3 blocks on the diagonal, -lambda I one block off,
        # so nothing lies more than 3 off the diagonal. Lower band storage for a banded
        # Cholesky solve, ab[i - j, j] = A[i, j]:
        #   row 0: the block diagonals; rows 1, 2: the blocks' lower off-diagonals;
        #   row 3: -lambda between the same coordinate of consecutive points of one card.
        # (LAPACK's lower banded Cholesky is the faster form here; the upper one differs
        # in the last bit of about half the values, so the choice is part of the output.)
        # the entries of D_i = d_prev d_prev^T + d_next d_next^T that the band holds, on
        # coordinate columns of the unknowns only
        (px, py, pz), (nx, ny, nz) = d_prev[idx].T, d_next[idx].T

        def entry(a_prev, b_prev, a_next, b_next):
            return a_prev * b_prev + a_next * b_next

        ab = np.zeros((4, 3 * q))
        ab[0, 0::3] = entry(px, px, nx, nx) + 2.0 * lam
        ab[0, 1::3] = entry(py, py, ny, ny) + 2.0 * lam
        ab[0, 2::3] = entry(pz, pz, nz, nz) + 2.0 * lam
        ab[1, 0::3] = entry(px, py, nx, ny)
        ab[1, 1::3] = entry(py, pz, ny, nz)
        ab[2, 0::3] = entry(px, pz, nx, nz)
        linked = np.diff(idx) == 1  # consecutive unknowns that are neighbours on a card
        ab[3, :-3] = np.repeat(np.where(linked, -lam, 0.0), 3)
        # right-hand side: the fixed first normal couples into the second point
        uidx = np.full(p, -1, dtype=np.int64)
        uidx[idx] = np.arange(q)
        rhs = np.zeros((q, 3))
        second = np.nonzero(first[:-1] & ~last[:-1])[0] + 1
        rhs[uidx[second]] = lam * normals[second - 1]
        solved = solveh_banded(ab, rhs.ravel(), lower=True, check_finite=False)
        normals[idx] = solved.reshape(q, 3)
    return normalize(normals)


@dataclass(frozen=True)
class Frames:
    """Per-point reconstruction frame: width direction omega and thickness direction psi."""

    tangent: np.ndarray  # (p, 3)
    omega: np.ndarray  # (p, 3)
    psi: np.ndarray  # (p, 3)


def frames(points: np.ndarray, lengths: np.ndarray) -> Frames:
    """omega_i = n_i (solved normal), psi_i = n_i x tau_i, both unit length."""
    tau = tangents(points, lengths)
    n = solve_normals(points, lengths)
    psi = normalize(cross3(n, tau))
    return Frames(tangent=tau, omega=n, psi=psi)
