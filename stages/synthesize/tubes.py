"""Cards as tubes: the designed control points through the inverse, then glTF's seams.

The tubes come from the same inverse the pipeline checks against
(:func:`pipeline.geometry.cards.build_mesh`), so the truth's control points are exactly
recoverable; cards of a bundle share one tip vertex; ring slot 0 is duplicated where a
face wraps round, as glTF exports split vertices along UV seams.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.arrays import card_offsets
from pipeline.geometry.cards import build_mesh
from stages.synthesize.design import DESIGN_SCALE, CardDesign


@dataclass
class HairBuild:
    vertices: np.ndarray  # (v, 3) metres
    faces: np.ndarray  # (f, 3)
    face_card: np.ndarray  # (f,)
    vertex_card: np.ndarray  # (v,)
    vertex_slot: np.ndarray  # (v,)
    vertex_ring_size: np.ndarray  # (v,)


def build_hair(designs: list[CardDesign], center0: np.ndarray) -> HairBuild:
    """Tubes for all cards; the inverse runs in design-normalized units, output in metres."""
    pts = np.concatenate([d.points for d in designs])
    norm = (pts - center0) * DESIGN_SCALE
    lengths = np.array([len(d.points) for d in designs])
    width = np.concatenate([d.width for d in designs]) * DESIGN_SCALE
    thick = np.concatenate([d.thickness for d in designs]) * DESIGN_SCALE
    ks = np.array([d.k for d in designs])
    mesh = build_mesh(norm, width, thick, lengths, card_k=ks, apex_side=np.ones(len(designs)))
    verts = mesh.vertices / DESIGN_SCALE + center0
    faces = mesh.faces.copy()
    face_card = mesh.face_card.copy()
    vertex_card = mesh.vertex_card.copy()
    vertex_slot = mesh.vertex_slot.copy()
    ring_size = np.where(
        np.isin(mesh.vertex_point, card_offsets(lengths) + lengths - 1)
        & (width[mesh.vertex_point] == 0),
        1,
        ks[vertex_card],
    )
    # bundles: the tip apex of every card of a bundle is one vertex
    bundle = np.array([d.bundle for d in designs])
    for b in np.unique(bundle[bundle >= 0]):
        members = np.nonzero(bundle == b)[0]
        tips = np.array([np.nonzero((vertex_card == c) & (ring_size == 1))[0][-1] for c in members])
        faces[np.isin(faces, tips[1:])] = tips[0]
    return HairBuild(verts, faces, face_card, vertex_card, vertex_slot, ring_size)


def uv_seam(hair: HairBuild) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Duplicate ring slot 0 for faces that wrap to the last slot (a UV seam, as glTF has).

    Returns vertices, faces and per-vertex UVs of the exported mesh.
    """
    verts, faces = hair.vertices, hair.faces.copy()
    slot, size = hair.vertex_slot, hair.vertex_ring_size
    seam = (slot == 0) & (size > 2)
    wraps = ((slot[faces] == size[faces] - 1) & (size[faces] > 2)).any(axis=1)
    dup_index = np.full(len(verts), -1, dtype=np.int64)
    dup_index[seam] = len(verts) + np.arange(seam.sum())
    corner = seam[faces] & wraps[:, None]
    faces[corner] = dup_index[faces[corner]]
    out_v = np.concatenate([verts, verts[seam]])
    u = np.where(size > 1, slot / np.maximum(size, 1), 0.5)
    uv = np.stack(
        [
            np.concatenate([u, np.ones(seam.sum())]),
            np.concatenate([hair.vertex_card * 0.01 % 1.0, (hair.vertex_card * 0.01 % 1.0)[seam]]),
        ],
        axis=1,
    )
    return out_v, faces, uv
