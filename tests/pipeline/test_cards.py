"""The inverse (control points -> mesh) and its normal solver."""

from __future__ import annotations

import numpy as np
import trimesh

from pipeline.geometry.arrays import card_offsets
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.frames import (
    NORMAL_SMOOTHNESS,
    _first_normals,
    frames,
    solve_normals,
    tangents,
)
from pipeline.geometry.rings import analyze_cards
from stages.merge import merge_vertices
from stages.split import split_components


def _cards(rng, n_cards=4):
    lengths = rng.integers(5, 30, size=n_cards)
    pts = []
    for n in lengths:
        s = np.linspace(0, 1, n)
        bend = rng.uniform(0.5, 2.0)
        p = np.stack([0.1 * np.sin(bend * s), -0.3 * s, 0.1 * np.cos(bend * s)], 1)
        pts.append(p + rng.normal(0, 0.2, 3) + rng.normal(0, 1e-3, (n, 3)))
    return np.concatenate(pts), lengths


def _dense_normals(points, lengths, lam=NORMAL_SMOOTHNESS):
    """Oracle: one card at a time, dense matrices, loops over points (slow and plain)."""
    out = []
    n1_all = _first_normals(points, lengths)
    for c, (start, n) in enumerate(zip(card_offsets(lengths), lengths, strict=True)):
        p = points[start : start + n]
        a = np.zeros((3 * n, 3 * n))
        for i in range(n):
            d = np.zeros((3, 3))
            if i > 0:
                v = p[i] - p[i - 1]
                d += np.outer(v, v)
            if i < n - 1:
                v = p[i] - p[i + 1]
                d += np.outer(v, v)
            a[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = d + 2 * lam * np.eye(3)
            if i < n - 1:
                a[3 * i : 3 * i + 3, 3 * i + 3 : 3 * i + 6] = -lam * np.eye(3)
                a[3 * i + 3 : 3 * i + 6, 3 * i : 3 * i + 3] = -lam * np.eye(3)
        n1 = n1_all[c]
        rhs = -a[3:, :3] @ n1
        sol = np.linalg.solve(a[3:, 3:], rhs).reshape(-1, 3)
        nn = np.vstack([n1, sol])
        out.append(nn / np.linalg.norm(nn, axis=1, keepdims=True))
    return np.concatenate(out)


def test_sparse_normals_equal_dense_oracle():
    rng = np.random.default_rng(0)
    pts, lengths = _cards(rng, 6)
    np.testing.assert_allclose(
        solve_normals(pts, lengths), _dense_normals(pts, lengths), atol=1e-10
    )


def test_normals_of_a_planar_card_are_its_plane_normal():
    s = np.linspace(0, 1, 30)
    pts = np.stack([np.zeros_like(s), np.cos(2 * s), np.sin(2 * s)], 1)  # in the y-z plane
    n = solve_normals(pts, np.array([30]))
    np.testing.assert_allclose(np.abs(n[:, 0]), 1.0, atol=1e-12)


def test_tangents_follow_the_card_root_to_tip():
    s = np.linspace(0, 1, 12)
    pts = np.stack([s, s**2, np.zeros_like(s)], 1)
    tau = tangents(pts, np.array([12]))
    want = np.stack([np.ones_like(s), 2 * s, np.zeros_like(s)], 1)
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(tau[2:-2], want[2:-2], atol=1e-6)
    assert (np.einsum("pi,pi->p", tau, want) > 0.99).all()


def test_built_cards_are_closed_outward_tubes():
    rng = np.random.default_rng(1)
    pts, lengths = _cards(rng, 5)
    w = np.full(len(pts), 0.02)
    t = np.full(len(pts), 0.005)
    last = card_offsets(lengths) + lengths - 1
    w[last[::2]] = t[last[::2]] = 0.0  # apex tips on some cards
    mesh = build_mesh(pts, w, t, lengths, card_k=np.array([4, 3, 4, 3, 4]), apex_side=np.ones(5))
    for c in range(5):
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces[mesh.face_card == c], process=True)
        assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0


def test_round_trip_points_mesh_points():
    """control points -> mesh -> rings -> the same control points."""
    rng = np.random.default_rng(2)
    pts, lengths = _cards(rng, 4)
    w = rng.uniform(0.01, 0.03, len(pts))
    t = rng.uniform(0.003, 0.008, len(pts))
    mesh = build_mesh(pts, w, t, lengths)
    v, f = merge_vertices(mesh.vertices, mesh.faces)
    from pipeline.dataset.records import HairMesh, Identity

    ident = Identity("h0", "x", "0" * 64, np.zeros(3), 1.0, "hair")
    comps = split_components(HairMesh(ident, v, f))
    res = analyze_cards(
        comps.vertices, comps.faces, comps.face_component, comps.component_watertight
    )
    assert (res["cause"] == 0).all()
    assert sorted(res["card_length"]) == sorted(lengths)
    got = res["points"]
    # every original point is a ring centre (orientation of the walk may differ)
    dist = np.linalg.norm(got[:, None] - pts[None], axis=2)
    assert dist.min(1).max() < 1e-12
    # the measured diagonals are the rebuilt frame's axes, scaled by width and thickness
    src = dist.argmin(1)
    fr = frames(pts, lengths)
    a, b = res["axis_a"], res["axis_b"]
    om = fr.omega[src]
    a_is_width = np.abs((a * om).sum(1)) > np.abs((b * om).sum(1))
    wa, wb = np.where(a_is_width[:, None], a, b), np.where(a_is_width[:, None], b, a)
    np.testing.assert_allclose(np.abs(np.einsum("pi,pi->p", wa, fr.omega[src])), w[src], atol=1e-12)
    np.testing.assert_allclose(np.abs(np.einsum("pi,pi->p", wb, fr.psi[src])), t[src], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(wa, axis=1), w[src], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(wb, axis=1), t[src], atol=1e-12)
