"""Cards written down in closed form (not through :func:`build_mesh`), parameterized.

The corpus builds its cards with the same inverse the pipeline is checked against, so a
consistent frame error there would survive the end-to-end match. Here every ring vertex
and every face is written out by hand: an arc of a circle in the x-y plane, diamonds
whose width lies along the arc's binormal (z) and whose thickness lies along its
in-plane normal, and isosceles triangles with the base along z. For a planar curve the
solved normal of docs/architecture.md is the binormal, so the expected width, thickness and
control points are known exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.dataset.records import HairMesh, Identity, empty_stats
from pipeline.run.params import default_params
from pipeline.run.runner import apply_chain
from stages import gates, merge, parameterize, split, standardize, units

IDENT = Identity("h0000000000000000", "analytic", "0" * 64, np.zeros(3), 1.0, "hair")
CHAIN = [s.SPEC for s in (merge, split, units, gates, standardize, parameterize)]


def arc(n: int, *, radius=0.3, start=1.5, sweep=1.2, center=(0.0, 0.0, 0.0)):
    """Centres, unit in-plane normals (towards the arc's centre) and the binormal.

    The arc starts at the top, next to the y axis (the root: the end nearer the anchor
    (0, y95, 0)), and bends down and out to +x."""
    theta = start - sweep * np.linspace(0.0, 1.0, n)
    c = np.asarray(center)
    ring_dir = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], 1)
    points = c + radius * ring_dir
    return points, -ring_dir, np.array([0.0, 0.0, 1.0])


def diamonds(pts, w, t, normal, binormal) -> np.ndarray:
    """(n, 4, 3) rings: width along the binormal, thickness along the normal."""
    hw, ht = w[:, None] / 2 * binormal, t[:, None] / 2 * normal
    return np.stack([pts + hw, pts + ht, pts - hw, pts - ht], axis=1)


def tube(rings: np.ndarray, *, apex_tip: bool) -> tuple[np.ndarray, np.ndarray]:
    """Faces joining consecutive rings of k vertices (2k each), a flat fan at the root,
    the tip closed by a fan (flat) or joined to one apex vertex (the last row of rings
    is then a single point)."""
    n, k = rings.shape[:2]
    ring_count = n - 1 if apex_tip else n
    verts = rings[:ring_count].reshape(-1, 3)
    faces = []
    for i in range(ring_count - 1):
        a, b = i * k, (i + 1) * k
        for j in range(k):
            jn = (j + 1) % k
            faces += [(a + j, b + j, a + jn), (a + jn, b + j, b + jn)]
    faces += [(0, j + 1, j) for j in range(1, k - 1)]  # root cap
    last = (ring_count - 1) * k
    if apex_tip:
        apex = len(verts)
        verts = np.vstack([verts, rings[-1, :1]])
        faces += [(last + j, apex, last + (j + 1) % k) for j in range(k)]
    else:
        faces += [(last, last + j, last + j + 1) for j in range(1, k - 1)]
    return verts, np.asarray(faces, dtype=np.int64)


def _run(verts, faces):
    mesh = HairMesh(IDENT, verts, faces, empty_stats())
    return apply_chain(mesh, CHAIN, default_params())


@pytest.mark.parametrize("apex_tip", [False, True])
def test_diamond_arc(apex_tip):
    n = 24
    pts, normal, binormal = arc(n)
    s = np.linspace(0.0, 1.0, n)
    w = 0.030 - 0.015 * s  # along z, the binormal: the width
    t = 0.008 - 0.003 * s  # along the in-plane normal: the thickness
    if apex_tip:
        w[-1] = t[-1] = 0.0
    rings = diamonds(pts, w, t, normal, binormal)
    h = _run(*tube(rings, apex_tip=apex_tip))
    assert h.stats["recall"] == 1.0 and h.card_shape == ["diamond"]
    assert h.card_length.tolist() == [n]
    np.testing.assert_allclose(h.points, pts, atol=1e-12)
    np.testing.assert_allclose(h.width, w, atol=1e-12)
    np.testing.assert_allclose(h.thickness, t, atol=1e-12)


def test_triangle_arc():
    n = 20
    pts, normal, binormal = arc(n, sweep=0.9)
    base = np.full(n, 0.024)  # base along z (the width once standardized)
    height = np.full(n, 0.005)  # apex along the in-plane normal
    b0 = pts - base[:, None] / 2 * binormal
    b1 = pts + base[:, None] / 2 * binormal
    apex = pts + height[:, None] * normal
    rings = np.stack([b0, apex, b1], axis=1)
    h = _run(*tube(rings, apex_tip=False))
    assert h.card_shape == ["triangle"] and h.card_length.tolist() == [n]
    # standardized: the base midpoint, the base as width, twice the height as thickness
    np.testing.assert_allclose(h.points, pts, atol=1e-12)
    np.testing.assert_allclose(h.width, base, atol=1e-12)
    np.testing.assert_allclose(h.thickness, 2 * height, atol=1e-12)
    assert abs(int(h.apex_side[0])) == 1  # apex along psi, the thickness axis


def test_the_tip_far_from_the_anchor_comes_last():
    """Stored tip first: the parameterization still runs root (top) to tip."""
    n = 16
    pts, normal, binormal = arc(n)
    w, t = np.full(n, 0.02), np.full(n, 0.006)
    rings = diamonds(pts, w, t, normal, binormal)[::-1]
    h = _run(*tube(rings, apex_tip=False))
    np.testing.assert_allclose(h.points, pts, atol=1e-12)
