"""Gates' thresholds, triangle standardization, root / order / width assignment."""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.dataset.records import Cards, Identity, Rejected, empty_stats
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.frames import frames
from pipeline.geometry.shapes import triangles_to_diamonds
from pipeline.run.params import default_params
from stages.gates import gate_cards
from stages.parameterize import assign_width, orient_and_order, parameterize_cards
from stages.standardize import standardize_cards

IDENT = Identity("h0", "x", "0" * 64, np.zeros(3), 1.0, "hair")


def _cards(width=0.02, n_cards=3, n=10, recall=1.0):
    pts = np.concatenate(
        [
            np.stack([np.full(n, 0.1 * c), np.linspace(0.4, 0.1, n), np.zeros(n)], 1)
            for c in range(n_cards)
        ]
    )
    a = np.tile([width, 0.0, 0.0], (len(pts), 1))
    b = np.tile([0.0, 0.0, 0.005], (len(pts), 1))
    stats = {**empty_stats(), "recall": recall}
    return Cards(IDENT, np.full(n_cards, n), np.full(n_cards, 4), pts, a, b, stats=stats)


def test_gates_in_order():
    p = default_params().gates
    assert isinstance(gate_cards(_cards(), p), Cards)
    assert gate_cards(_cards(recall=0.97), p).reason == "low_recall"
    assert gate_cards(_cards(width=0.2), p).reason == "outlier_width_thickness"
    out = gate_cards(_cards(n_cards=3, n=10), dataclasses.replace(p, max_points=29))
    assert isinstance(out, Rejected) and out.reason == "too_many_points"
    assert out.stats["n_points"] == 30 and out.stats["max_width"] == 0.02


def test_triangle_to_diamond():
    base_mid = np.array([[0.0, 0.0, 0.0]])
    height = np.array([[0.0, 0.0, 0.003]])
    centroid = base_mid + height / 3
    pts, b = triangles_to_diamonds(centroid, height, np.array([3]))
    np.testing.assert_allclose(pts, base_mid, atol=1e-15)
    np.testing.assert_allclose(b, 2 * height)


def test_roots_face_the_anchor_and_cards_run_counterclockwise():
    n = 8
    cards = []
    for ang in (2.0, -2.5, 0.5, -0.5):  # azimuths, deliberately unordered
        d = np.array([np.sin(ang), 0, np.cos(ang)])
        s = np.linspace(0, 1, n)[:, None]
        p = 0.1 * d + s * (0.1 * d + np.array([0, -0.3, 0])) + np.array([0, 0.45, 0])
        cards.append(p[::-1] if ang > 0 else p)  # some stored tip first
    pts = np.concatenate(cards)
    perm, order = orient_and_order(pts, np.full(4, n))
    out = pts[perm].reshape(4, n, 3)
    assert (out[:, 0, 1] > out[:, -1, 1]).all()  # root (top) first
    angle = np.arctan2(out[:, :, 0].mean(1), out[:, :, 2].mean(1))
    assert (np.diff(angle) > 0).all()


def test_width_is_the_axis_along_the_normal():
    normals = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    a = np.array([[0.03, 0, 0], [0.03, 0, 0]])
    b = np.array([[0, 0, 0.01], [0, 0, 0.01]])
    w, t, b_is_w = assign_width(a, b, normals)
    assert w.tolist() == [0.03, 0.01] and t.tolist() == [0.01, 0.03]
    assert b_is_w.tolist() == [False, True]


def test_triangle_cards_rebuild_as_triangles():
    s = np.linspace(0, 1, 15)
    pts = np.stack([0.05 * np.sin(2 * s), 0.45 - 0.3 * s, 0.05 * np.cos(2 * s)], 1)
    w, t = np.full(15, 0.02), np.full(15, 0.008)
    fr = frames(pts, np.array([15]))
    mesh = build_mesh(
        pts, w, t, np.array([15]), card_k=np.array([3]), apex_side=np.array([1]), fr=fr
    )
    ring = mesh.vertices.reshape(15, 3, 3)
    centroid = ring.mean(1)
    base = ring[:, 2] - ring[:, 0]
    height = ring[:, 1] - (ring[:, 0] + ring[:, 2]) / 2
    cards = Cards(IDENT, np.array([15]), np.array([3]), centroid, base, height, stats=empty_stats())
    h = parameterize_cards(standardize_cards(cards), default_params().parameterize)
    np.testing.assert_allclose(h.points, pts, atol=1e-12)
    np.testing.assert_allclose(h.width, w, atol=1e-12)
    np.testing.assert_allclose(h.thickness, t, atol=1e-12)
    assert h.card_shape == ["triangle"] and h.apex_side.tolist() == [1]
