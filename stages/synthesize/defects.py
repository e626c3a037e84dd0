"""The labelled defects: which character kinds exist and how each breaks its cards.

Every reject path of the pipeline has a kind here. Card-level defects are the card
causes of :class:`schemas.CardCause`; file-level kinds (truncated bytes, NaN
coordinates, ...) are applied to the written file.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from schemas import CardCause
from stages.synthesize.design import CardDesign
from stages.synthesize.tubes import HairBuild


class Kind(enum.StrEnum):
    """What a generated character is made to exercise."""

    CLEAN = "clean"
    MINOR_DEFECTS = "minor_defects"
    LOW_RECALL = "low_recall"
    OUTLIER = "outlier"
    TOO_MANY_POINTS = "too_many_points"
    TRUNCATED = "truncated"
    RANDOM_BYTES = "random_bytes"
    NO_HAIR = "no_hair"
    NAN = "nan"
    DUPLICATE = "duplicate"


#: the defect kinds, each with its share parameter ``share_<kind>``
KINDS = tuple(k for k in Kind if k != Kind.CLEAN)
#: ring size of the irregular (rejected) cards
IRREGULAR_K = 5
#: the one broken card of a "minor defects" character is one of these
MINOR_CAUSES = (CardCause.OPEN, CardCause.BAD_ENDS, CardCause.IRREGULAR_RING)
#: the broken cards of a "low recall" character cycle through these
LOW_RECALL_CAUSES = (CardCause.OPEN, CardCause.IRREGULAR_RING, CardCause.BAD_ENDS)


def make_irregular(d: CardDesign, k: int) -> None:
    """Rings of k vertices; apex ends, so that the end regions are still found."""
    d.k = k
    d.width[[0, -1]] = 0.0
    d.thickness[[0, -1]] = 0.0


def apply_defects(rng, designs: list[CardDesign], kind: str, scale: float) -> None:
    """Mark or alter cards so the character exercises a reject path."""
    loose = [d for d in designs if d.bundle < 0]
    if kind == Kind.MINOR_DEFECTS:
        victim = loose[int(rng.integers(len(loose)))]
        victim.defect = CardCause(str(rng.choice(MINOR_CAUSES)))
        if victim.defect == CardCause.IRREGULAR_RING:
            make_irregular(victim, IRREGULAR_K)
        short = designs[int(rng.integers(len(designs)))]
        shift = rng.normal(size=3)
        shift *= 0.005 * scale / np.linalg.norm(shift)  # off the card it copies: no shared vertex
        designs.append(
            CardDesign(
                short.points[:2] + shift,
                np.full(2, short.width[0]),
                np.full(2, short.thickness[0]),
                k=4,
                defect=CardCause.TOO_SHORT,
            )
        )
    elif kind == Kind.LOW_RECALL:
        count = max(int(len(loose) * rng.uniform(0.15, 0.3)), 2)
        for i, idx in enumerate(rng.choice(len(loose), size=min(count, len(loose)), replace=False)):
            d = loose[int(idx)]
            d.defect = LOW_RECALL_CAUSES[i % 3]
            if d.defect == CardCause.IRREGULAR_RING:
                make_irregular(d, IRREGULAR_K)
    elif kind == Kind.OUTLIER:
        d = loose[int(rng.integers(len(loose)))]
        d.width = d.width * (0.2 * scale / max(d.width.max(), 1e-9))


def break_topology(designs: list[CardDesign], hair: HairBuild) -> HairBuild:
    """The defects that live in the mesh: an ``open`` card loses two faces, a
    ``bad_ends`` card has one face split around a new centroid vertex."""
    verts, faces, face_card = hair.vertices, hair.faces, hair.face_card
    extra_v, extra_card, extra_slot = [], [], []
    keep = np.ones(len(faces), dtype=bool)
    new_faces, new_face_card = [], []
    for c, d in enumerate(designs):
        if d.defect not in (CardCause.OPEN, CardCause.BAD_ENDS):
            continue
        fidx = np.nonzero(face_card == c)[0]
        mid = fidx[len(fidx) // 2]
        if d.defect == CardCause.OPEN:
            keep[fidx[len(fidx) // 2 : len(fidx) // 2 + 2]] = False
        else:  # split one face around a new centroid vertex
            tri = faces[mid]
            new_index = len(verts) + len(extra_v)
            extra_v.append(verts[tri].mean(0))
            extra_card.append(c)
            extra_slot.append(-1)
            keep[mid] = False
            new_faces += [
                [tri[0], tri[1], new_index],
                [tri[1], tri[2], new_index],
                [tri[2], tri[0], new_index],
            ]
            new_face_card += [c, c, c]
    if not extra_v and keep.all():
        return hair
    return dataclasses.replace(
        hair,
        vertices=np.concatenate([verts, np.array(extra_v).reshape(-1, 3)]),
        faces=np.concatenate([faces[keep], np.array(new_faces, dtype=np.int64).reshape(-1, 3)]),
        face_card=np.concatenate([face_card[keep], new_face_card]).astype(np.int64),
        vertex_card=np.concatenate([hair.vertex_card, extra_card]).astype(np.int64),
        vertex_slot=np.concatenate([hair.vertex_slot, extra_slot]).astype(np.int64),
        vertex_ring_size=np.concatenate(
            [hair.vertex_ring_size, np.zeros(len(extra_v), dtype=np.int64)]
        ),
    )
