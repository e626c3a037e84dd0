"""Hairstyle -> mesh files (GLB / OBJ / PLY), one node per card."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.dataset import records as rec
from pipeline.dataset.render import card_colors
from pipeline.geometry.cards import CardMesh, build_mesh
from pipeline.geometry.shapes import DIAMOND_K, TRIANGLE_K
from schemas import CardShape

SUFFIXES = (".glb", ".gltf", ".obj", ".ply")


def hairstyle_mesh(h: rec.Hairstyle, *, triangles: bool = False) -> CardMesh:
    """Rebuild the cards; ``triangles`` rebuilds triangle cards as their original triangles
    instead of their standardized diamonds."""
    shape = np.array(h.card_shape)
    k = np.where(shape == CardShape.TRIANGLE, TRIANGLE_K, DIAMOND_K) if triangles else None
    return build_mesh(
        h.points,
        h.width,
        h.thickness,
        h.card_length,
        card_k=k,
        apex_side=h.apex_side if triangles else None,
    )


def export_mesh(mesh: CardMesh, out: str | Path, *, colors: bool = True) -> Path:
    """Write one node (or, for PLY, one coloured block) per card."""
    import trimesh

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"{out}: mesh format must be one of {SUFFIXES}")
    n_cards = int(mesh.face_card.max()) + 1 if len(mesh.face_card) else 0
    palette = (card_colors(n_cards) * 255).astype(np.uint8)
    parts = []
    for c in range(n_cards):  # one node per card: a loop per card, not per vertex
        faces = mesh.faces[mesh.face_card == c]
        used, inverse = np.unique(faces, return_inverse=True)
        part = trimesh.Trimesh(mesh.vertices[used], inverse.reshape(-1, 3), process=False)
        if colors:
            part.visual.face_colors = np.append(palette[c], 255)
        parts.append(part)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    if suffix == ".ply":
        trimesh.util.concatenate(parts).export(tmp)
    else:
        scene = trimesh.Scene()
        for c, part in enumerate(parts):
            scene.add_geometry(part, node_name=f"card_{c:03d}", geom_name=f"card_{c:03d}")
        scene.export(tmp)
    tmp.replace(out)
    return out
