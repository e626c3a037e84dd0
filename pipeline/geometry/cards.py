"""Control points -> card meshes: the inverse of the parameterization (docs/architecture.md).

All functions work on every card of a hairstyle at once. Cards are given as one
concatenated array of points plus ``lengths`` (points per card, in order); a card's
points run root to tip. The frames come from :mod:`pipeline.geometry.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry import libm
from pipeline.geometry.arrays import card_index, card_offsets
from pipeline.geometry.frames import Frames, frames


def ring_vertices(
    points: np.ndarray,
    width: np.ndarray,
    thickness: np.ndarray,
    fr: Frames,
    *,
    k: np.ndarray,
    apex_side: np.ndarray,
) -> np.ndarray:
    """Ring vertices of every point, padded to the largest ring size.

    Diamonds (k = 4): ``[p + w/2 w, p + t/2 y, p - w/2 w, p - t/2 y]`` (w = omega,
    y = psi). Triangles (k = 3): base along one axis, apex on the other, by
    ``apex_side`` (+-1: apex along +-psi, base = width; +-2: apex along +-omega, base =
    thickness). Other k (test data only): a regular polygon with radii w/2 and t/2.

    Parameters
    ----------
    points : (p, 3) float64
    width, thickness : (p,) float64
    fr : Frames
    k : (p,) int
        Ring size of each point's card.
    apex_side : (p,) int
        Apex side of each point's card (triangles only).

    Returns
    -------
    verts : (p, kmax, 3) float64
    """
    k = np.asarray(k, dtype=np.int64)
    kmax = int(k.max()) if len(k) else 4
    kmax = max(kmax, 4)
    hw = (np.asarray(width, dtype=np.float64) / 2.0)[:, None]
    ht = (np.asarray(thickness, dtype=np.float64) / 2.0)[:, None]
    om, ps = fr.omega, fr.psi
    out = np.repeat(points[:, None, :], kmax, axis=1).astype(np.float64)
    dia = k == 4
    if kmax == 4 and dia.all():  # standardized cards: diamonds only, without the masks
        w_off, t_off = hw * om, ht * ps
        out[:, 0] += w_off
        out[:, 1] += t_off
        out[:, 2] -= w_off
        out[:, 3] -= t_off
        return out
    # diamonds
    out[dia, 0] += (hw * om)[dia]
    out[dia, 1] += (ht * ps)[dia]
    out[dia, 2] -= (hw * om)[dia]
    out[dia, 3] -= (ht * ps)[dia]
    # triangles
    side = np.asarray(apex_side, dtype=np.int64)
    sgn = np.where(side < 0, -1.0, 1.0)[:, None]
    tri_t = (k == 3) & (np.abs(side) != 2)  # base along omega, apex along psi
    tri_w = (k == 3) & (np.abs(side) == 2)  # base along psi, apex along omega
    out[tri_t, 0] += (hw * om)[tri_t]
    out[tri_t, 1] += (sgn * ht * ps)[tri_t]
    out[tri_t, 2] -= (hw * om)[tri_t]
    out[tri_w, 0] += (ht * ps)[tri_w]
    out[tri_w, 1] += (sgn * hw * om)[tri_w]
    out[tri_w, 2] -= (ht * ps)[tri_w]
    # any other ring size: a polygon (used to build irregular test cards)
    other = (k != 3) & (k != 4) & (k > 1)
    if other.any():
        ang = 2.0 * np.pi * np.arange(kmax)[None, :] / k[other][:, None]  # (o, kmax)
        out[other] += (
            libm.cos(ang)[..., None] * (hw * om)[other][:, None, :]
            + libm.sin(ang)[..., None] * (ht * ps)[other][:, None, :]
        )
    return out


def _band_template(ka: int, kb: int) -> np.ndarray:
    """Local triangles joining a ring of ka vertices to the next of kb; (f, 3) of
    (ring, slot) codes: value = slot for ring a, kmax + slot for ring b."""
    big = 1000
    if ka == kb:
        i = np.arange(ka)
        j = (i + 1) % ka
        t1 = np.stack([i, big + i, j], axis=1)
        t2 = np.stack([j, big + i, big + j], axis=1)
        return np.concatenate([t1, t2])
    if ka == 1:  # apex at the start
        i = np.arange(kb)
        return np.stack([np.zeros(kb, dtype=np.int64), big + i, big + (i + 1) % kb], axis=1)
    if kb == 1:  # apex at the end
        i = np.arange(ka)
        return np.stack([i, np.full(ka, big), (i + 1) % ka], axis=1)
    raise ValueError(f"no band between rings of {ka} and {kb} vertices")


def _cap_template(k: int, *, start: bool) -> np.ndarray:
    """Fan closing a ring of k vertices; (k - 2, 3) slots."""
    i = np.arange(1, k - 1)
    tri = np.stack([np.zeros(k - 2, dtype=np.int64), i, i + 1], axis=1)
    return tri if start else tri[:, [0, 2, 1]]


@dataclass(frozen=True)
class CardMesh:
    """Triangles of a set of cards."""

    vertices: np.ndarray  # (v, 3) float64
    faces: np.ndarray  # (f, 3) int64
    face_card: np.ndarray  # (f,) int64
    vertex_card: np.ndarray  # (v,) int64
    vertex_point: np.ndarray  # (v,) int64 control point of each vertex
    vertex_slot: np.ndarray  # (v,) int64 position in its ring


def build_mesh(
    points: np.ndarray,
    width: np.ndarray,
    thickness: np.ndarray,
    lengths: np.ndarray,
    *,
    card_k: np.ndarray | None = None,
    apex_side: np.ndarray | None = None,
    fr: Frames | None = None,
) -> CardMesh:
    """Card meshes from control points (docs/architecture.md).

    A point with w = t = 0 at a card end collapses its ring to one apex vertex.
    Consecutive rings are joined by 2k triangles, an apex by k; a full end ring is
    closed by a flat fan. Faces wind outward.

    Parameters
    ----------
    points : (p, 3) float64
    width, thickness : (p,) float64
    lengths : (c,) int
    card_k : (c,) int, optional
        Ring size per card (default 4: the standardized diamonds).
    apex_side : (c,) int, optional
        For k = 3 cards, where the apex lies (see :func:`ring_vertices`).
    fr : Frames, optional
        Precomputed frames of ``points``.

    Returns
    -------
    CardMesh
    """
    points = np.asarray(points, dtype=np.float64)
    width = np.asarray(width, dtype=np.float64)
    thickness = np.asarray(thickness, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.int64)
    c = len(lengths)
    card_k = np.full(c, 4, dtype=np.int64) if card_k is None else np.asarray(card_k, np.int64)
    apex_side = np.zeros(c, dtype=np.int64) if apex_side is None else np.asarray(apex_side)
    card = card_index(lengths)
    offsets = card_offsets(lengths)
    fr = frames(points, lengths) if fr is None else fr
    kp = card_k[card]
    verts = ring_vertices(points, width, thickness, fr, k=kp, apex_side=apex_side[card])

    first = np.zeros(len(points), dtype=bool)
    first[offsets] = True
    last = np.zeros(len(points), dtype=bool)
    last[offsets + lengths - 1] = True
    collapsed = (width <= 0.0) & (thickness <= 0.0) & (first | last) & (lengths[card] > 1)
    size = np.where(collapsed, 1, kp)  # vertices of each ring
    ring_start = np.concatenate([[0], np.cumsum(size)[:-1]])
    kmax = verts.shape[1]
    slot_mask = np.arange(kmax)[None, :] < size[:, None]
    vertices = verts[slot_mask]
    vertex_point = np.repeat(np.arange(len(points)), size)
    vertex_slot = np.nonzero(slot_mask)[1]

    faces, face_card = [], []
    # bands between consecutive points of one card
    a = np.nonzero(~last)[0]
    b = a + 1
    big = 1000
    for ka, kb in set(zip(size[a].tolist(), size[b].tolist(), strict=True)):
        sel = (size[a] == ka) & (size[b] == kb)
        if ka == 1 and kb == 1:
            continue
        tpl = _band_template(ka, kb)  # (f, 3)
        on_b = tpl >= big
        local = np.where(on_b, tpl - big, tpl)
        base = np.where(
            on_b[None], ring_start[b[sel]][:, None, None], ring_start[a[sel]][:, None, None]
        )
        faces.append((base + local[None]).reshape(-1, 3))
        face_card.append(np.repeat(card[a[sel]], len(tpl)))
    # flat caps on full end rings
    for is_start, mask in ((True, first), (False, last)):
        ends = np.nonzero(mask & (size > 2))[0]
        for k in np.unique(size[ends]).tolist():
            sel = ends[size[ends] == k]
            tpl = _cap_template(k, start=is_start)
            faces.append((ring_start[sel][:, None, None] + tpl[None]).reshape(-1, 3))
            face_card.append(np.repeat(card[sel], len(tpl)))
    if faces:
        faces_arr = np.concatenate(faces).astype(np.int64)
        face_card_arr = np.concatenate(face_card).astype(np.int64)
        order = np.argsort(face_card_arr, kind="stable")
        faces_arr, face_card_arr = faces_arr[order], face_card_arr[order]
    else:
        faces_arr = np.zeros((0, 3), dtype=np.int64)
        face_card_arr = np.zeros(0, dtype=np.int64)
    return CardMesh(
        vertices=vertices,
        faces=faces_arr,
        face_card=face_card_arr,
        vertex_card=card[vertex_point],
        vertex_point=vertex_point,
        vertex_slot=vertex_slot,
    )
