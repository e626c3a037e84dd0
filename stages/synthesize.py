"""The embedded corpus: seeded VRoid-style characters with ground truth (DESIGN section 8).

Each character is a ``.vrm`` (GLB with VRM 1.0 ``VRMC_vrm`` or VRM 0.x ``VRM``) holding a
body mesh, a ``HairBack`` scalp cap and a ``Hair001`` node whose primitives are the
hair cards, plus ``<name>.truth.json`` with what a correct pipeline must find.

Cards are designed as control points and turned into tubes by the same inverse the
pipeline uses (:func:`pipeline.cards.build_mesh`), so the truth's control points are
exactly recoverable. They lie along the scalp (width tangent to the head, thickness
radial) and bend in their thickness direction, as real cards do.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline import cards as cardmesh
from pipeline.gltf import GlbWriter, node_matrix
from pipeline.params import GatesParams, Params, SynthesizeParams

log = logging.getLogger(__name__)

#: reference body height (metres) of the VRoid-like skeleton below
BODY_HEIGHT = 1.6
#: approximate normalization used while designing (the real one is measured afterwards)
DESIGN_SCALE = 1.0 / BODY_HEIGHT

#: joint name, parent, humanoid bone, position at BODY_HEIGHT (metres, facing +z)
SKELETON = [
    ("Root", None, None, (0.0, 0.0, 0.0)),
    ("J_Bip_C_Hips", "Root", "hips", (0.0, 0.92, 0.0)),
    ("J_Bip_C_Spine", "J_Bip_C_Hips", "spine", (0.0, 1.02, 0.0)),
    ("J_Bip_C_Chest", "J_Bip_C_Spine", "chest", (0.0, 1.14, 0.0)),
    ("J_Bip_C_Neck", "J_Bip_C_Chest", "neck", (0.0, 1.33, 0.0)),
    ("J_Bip_C_Head", "J_Bip_C_Neck", "head", (0.0, 1.40, 0.0)),
    ("J_Adj_L_FaceEye", "J_Bip_C_Head", "leftEye", (0.032, 1.46, 0.075)),
    ("J_Adj_R_FaceEye", "J_Bip_C_Head", "rightEye", (-0.032, 1.46, 0.075)),
    ("J_Bip_L_UpperArm", "J_Bip_C_Chest", "leftUpperArm", (0.17, 1.30, 0.0)),
    ("J_Bip_L_LowerArm", "J_Bip_L_UpperArm", "leftLowerArm", (0.42, 1.30, 0.0)),
    ("J_Bip_L_Hand", "J_Bip_L_LowerArm", "leftHand", (0.64, 1.30, 0.0)),
    ("J_Bip_R_UpperArm", "J_Bip_C_Chest", "rightUpperArm", (-0.17, 1.30, 0.0)),
    ("J_Bip_R_LowerArm", "J_Bip_R_UpperArm", "rightLowerArm", (-0.42, 1.30, 0.0)),
    ("J_Bip_R_Hand", "J_Bip_R_LowerArm", "rightHand", (-0.64, 1.30, 0.0)),
    ("J_Bip_L_UpperLeg", "J_Bip_C_Hips", "leftUpperLeg", (0.09, 0.88, 0.0)),
    ("J_Bip_L_LowerLeg", "J_Bip_L_UpperLeg", "leftLowerLeg", (0.09, 0.48, 0.0)),
    ("J_Bip_L_Foot", "J_Bip_L_LowerLeg", "leftFoot", (0.09, 0.08, -0.02)),
    ("J_Bip_R_UpperLeg", "J_Bip_C_Hips", "rightUpperLeg", (-0.09, 0.88, 0.0)),
    ("J_Bip_R_LowerLeg", "J_Bip_R_UpperLeg", "rightLowerLeg", (-0.09, 0.48, 0.0)),
    ("J_Bip_R_Foot", "J_Bip_R_LowerLeg", "rightFoot", (-0.09, 0.08, -0.02)),
]
HEAD_CENTER = np.array([0.0, 1.47, 0.0])
HEAD_RADIUS = 0.105

BODY_NAME = "N00_000_00_Body_00_SKIN"
HAIRBACK_NAME = "N00_000_00_HairBack_00_HAIR"
HAIR_NODE = "Hair001"
#: the thresholds the truth's expected status assumes
REFERENCE_GATES = GatesParams()
HAIR_MATERIALS = [f"N00_000_Hair_00_HAIR_0{i} (Instance)" for i in (1, 2, 3)]

#: character kinds and the share parameter that sets how often each appears
KINDS = (
    "minor_defects",
    "low_recall",
    "outlier",
    "too_many_points",
    "truncated",
    "random_bytes",
    "no_hair",
    "nan",
    "duplicate",
)


@dataclass
class CardDesign:
    """One card as control points in metres (root to tip)."""

    points: np.ndarray  # (n, 3)
    width: np.ndarray  # (n,)
    thickness: np.ndarray  # (n,)
    k: int = 4  # 4 diamond, 3 triangle, other: irregular test rings
    defect: str | None = None  # a CardCause value when the card must be rejected
    bundle: int = -1  # cards of one bundle share their tip vertex


@dataclass
class Character:
    name: str
    kind: str
    height: float
    cards: list[CardDesign] = field(default_factory=list)
    vrm0: bool = False
    skinned: bool = False


# ----------------------------------------------------------------------------- design


def _curve(rng, head_c, radius, phi, theta0, theta_exit, length, n, flare, curl, sway):
    """Centreline of a card: along the scalp in the plane of azimuth ``phi``, then falling.

    Returns (n, 3) points (metres) at equal arc length.
    """
    e_out = np.array([np.sin(phi), 0.0, np.cos(phi)])
    e_side = np.array([np.cos(phi), 0.0, -np.sin(phi)])
    steps = 400
    ds = length / steps
    arc_len = max(radius * (theta_exit - theta0), 0.0)
    s = np.arange(steps + 1) * ds
    h = np.empty(steps + 1)
    v = np.empty(steps + 1)
    on = s <= arc_len
    th = theta0 + s[on] / radius
    h[on] = radius * np.sin(th)
    v[on] = radius * np.cos(th)
    off = ~on
    if off.any():
        h0, v0 = radius * np.sin(theta_exit), radius * np.cos(theta_exit)
        g_exit = np.pi / 2 - theta_exit
        sf = s[off] - arc_len
        fall = max(length - arc_len, 1e-9)
        gamma = flare + (g_exit - flare) * np.exp(-sf / 0.03) + curl * (sf / fall) ** 3
        dh = np.sin(gamma) * ds
        dv = -np.cos(gamma) * ds
        h[off] = h0 + np.cumsum(dh)
        v[off] = v0 + np.cumsum(dv)
    lateral = sway * np.sin(np.pi * s / length * rng.uniform(0.5, 1.5))
    dense = (
        head_c
        + h[:, None] * e_out
        + v[:, None] * np.array([0.0, 1.0, 0.0])
        + lateral[:, None] * e_side
    )
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(target, arc, dense[:, i]) for i in range(3)], axis=1)


def _profile(n, w0, t0, apex_tip):
    s = np.linspace(0.0, 1.0, n)
    w = w0 * (1.0 - 0.8 * s**1.4)
    t = t0 * (1.0 - 0.6 * s)
    if apex_tip:
        w[-1] = 0.0
        t[-1] = 0.0
    return w, t


def _design_hairstyle(rng, scale: float, *, n_cards: int, tri_share: float) -> list[CardDesign]:
    """Bangs, side locks, back hair and crown cards, some bundled at a shared tip."""
    head_c = HEAD_CENTER * scale
    r = HEAD_RADIUS * scale * 1.08
    long_back = rng.uniform(0.15, 0.75) * scale
    groups = {
        "bang": int(round(n_cards * rng.uniform(0.15, 0.25))),
        "side": int(round(n_cards * rng.uniform(0.1, 0.2))),
        "crown": int(round(n_cards * rng.uniform(0.05, 0.1))),
    }
    groups["back"] = max(n_cards - sum(groups.values()), 1)
    designs: list[CardDesign] = []
    spacing = rng.uniform(0.0055, 0.0075) * scale
    for group, count in groups.items():
        for j in range(count):
            layer = rng.uniform(0.0, 0.012) * scale
            if group == "bang":
                phi = (j + 0.5) / count * np.deg2rad(140) - np.deg2rad(70) + rng.normal(0, 0.05)
                theta0, theta_exit = np.deg2rad(rng.uniform(15, 40)), np.deg2rad(85)
                length = rng.uniform(0.1, 0.17) * scale
                flare, curl = np.deg2rad(rng.uniform(0, 10)), rng.uniform(-0.4, 0.2)
            elif group == "side":
                side = 1.0 if j % 2 == 0 else -1.0
                phi = side * np.deg2rad(rng.uniform(70, 110))
                theta0, theta_exit = np.deg2rad(rng.uniform(25, 50)), np.deg2rad(95)
                length = rng.uniform(0.18, 0.34) * scale
                flare, curl = np.deg2rad(rng.uniform(1, 7)), rng.uniform(-0.2, 0.2)
            elif group == "crown":
                phi = np.pi + rng.uniform(-1.2, 1.2)
                theta0, theta_exit = np.deg2rad(rng.uniform(3, 15)), np.deg2rad(100)
                length = rng.uniform(0.1, 0.16) * scale
                flare, curl = np.deg2rad(rng.uniform(3, 12)), rng.uniform(-0.2, 0.3)
            else:
                phi = np.deg2rad(110) + (j + 0.5) / count * np.deg2rad(140) + rng.normal(0, 0.04)
                theta0, theta_exit = (
                    np.deg2rad(rng.uniform(15, 60)),
                    np.deg2rad(rng.uniform(100, 112)),
                )
                length = long_back * rng.uniform(0.7, 1.05)
                # long hair hangs close: less flare the longer the card
                flare = np.deg2rad(rng.uniform(1, 6)) * min(1.0, 0.25 * scale / length)
                curl = rng.uniform(-0.2, 0.3)
            n = int(np.clip(round(length / spacing), rng.integers(20, 30), 90))
            pts = _curve(
                rng,
                head_c,
                r + layer,
                phi,
                theta0,
                theta_exit,
                length,
                n,
                flare,
                curl,
                sway=rng.uniform(0.0, 0.003) * scale,
            )
            apex_tip = rng.random() < 0.5
            w0 = rng.uniform(0.022, 0.045) * scale
            t0 = rng.uniform(0.006, 0.012) * scale
            w, t = _profile(n, w0, t0, apex_tip)
            k = 3 if rng.random() < tri_share else 4
            designs.append(CardDesign(pts, w, t, k=k))
    # bundles: 2-4 cards converging on one shared apex tip
    for b in range(int(rng.integers(1, 5))):
        base = designs[int(rng.integers(len(designs)))]
        if base.bundle >= 0 or len(base.points) < 20:
            continue
        base.width[-1] = base.thickness[-1] = 0.0
        base.bundle = b
        n = len(base.points)
        tau = base.points[-1] - base.points[0]
        side = np.cross(tau, [0.0, 1.0, 0.0])
        side /= max(np.linalg.norm(side), 1e-9)
        fade = (1.0 - np.linspace(0.0, 1.0, n))[:, None]
        for m in range(int(rng.integers(1, 4))):
            delta = (m + 1) * rng.uniform(0.012, 0.02) * scale * (1 if m % 2 else -1)
            pts = base.points + fade * side * delta
            designs.append(
                CardDesign(pts, base.width.copy(), base.thickness.copy(), k=base.k, bundle=b)
            )
    return designs


def _make_irregular(d: CardDesign, k: int) -> None:
    """Rings of k vertices; apex ends, so that the end regions are still found."""
    d.k = k
    d.width[[0, -1]] = 0.0
    d.thickness[[0, -1]] = 0.0


def _apply_defects(rng, designs: list[CardDesign], kind: str, scale: float) -> None:
    """Mark or alter cards so the character exercises a reject path."""
    loose = [d for d in designs if d.bundle < 0]
    if kind == "minor_defects":
        victim = loose[int(rng.integers(len(loose)))]
        victim.defect = str(rng.choice(["open", "bad_ends", "irregular_ring"]))
        if victim.defect == "irregular_ring":
            _make_irregular(victim, 5)
        short = designs[int(rng.integers(len(designs)))]
        shift = rng.normal(size=3)
        shift *= 0.005 * scale / np.linalg.norm(shift)  # off the card it copies: no shared vertex
        designs.append(
            CardDesign(
                short.points[:2] + shift,
                np.full(2, short.width[0]),
                np.full(2, short.thickness[0]),
                k=4,
                defect="too_short",
            )
        )
    elif kind == "low_recall":
        count = max(int(len(loose) * rng.uniform(0.15, 0.3)), 2)
        for i, idx in enumerate(rng.choice(len(loose), size=min(count, len(loose)), replace=False)):
            d = loose[int(idx)]
            d.defect = ("open", "irregular_ring", "bad_ends")[i % 3]
            if d.defect == "irregular_ring":
                _make_irregular(d, 5)
    elif kind == "outlier":
        d = loose[int(rng.integers(len(loose)))]
        d.width = d.width * (0.2 * scale / max(d.width.max(), 1e-9))


def _design_character(rng, index: int, kind: str, p: SynthesizeParams) -> Character:
    height = float(rng.uniform(1.45, 1.75))
    scale = height / BODY_HEIGHT
    char = Character(name=f"vroid_{index:05d}", kind=kind, height=height)
    char.vrm0 = bool(rng.random() < p.share_vrm0)
    char.skinned = bool(rng.random() < p.share_skinned)
    if kind == "no_hair":
        return char
    n_cards = 145 if kind == "too_many_points" else int(rng.integers(25, 100))
    char.cards = _design_hairstyle(
        rng, scale, n_cards=n_cards, tri_share=float(rng.uniform(0, 0.5))
    )
    if kind == "too_many_points":
        for d in char.cards:  # long enough cards for > 6000 points in all
            if len(d.points) < 45:
                n = 45
                s = np.linspace(0, 1, n)
                src = np.linspace(0, 1, len(d.points))
                d.points = np.stack([np.interp(s, src, d.points[:, i]) for i in range(3)], 1)
                d.width = np.interp(s, src, d.width)
                d.thickness = np.interp(s, src, d.thickness)
    else:  # keep clean characters inside the point budget, as curated data is
        while sum(len(d.points) for d in char.cards) > 5500:
            char.cards.pop(int(np.argmax([len(d.points) for d in char.cards])))
    _apply_defects(rng, char.cards, kind, scale)
    return char


# ----------------------------------------------------------------------------- meshes


def _body_mesh(scale: float):
    import trimesh

    parts = [
        trimesh.creation.icosphere(subdivisions=2, radius=HEAD_RADIUS * 0.97),
        trimesh.creation.box(extents=(0.3, 0.45, 0.18)),
        trimesh.creation.cylinder(radius=0.05, height=1.3, sections=10),  # arms, T-pose
        trimesh.creation.cylinder(radius=0.065, height=0.85, sections=10),
        trimesh.creation.cylinder(radius=0.065, height=0.85, sections=10),
        trimesh.creation.box(extents=(0.1, 0.06, 0.24)),
        trimesh.creation.box(extents=(0.1, 0.06, 0.24)),
        trimesh.creation.cylinder(radius=0.04, height=0.12, sections=10),  # neck
    ]
    moves = [
        HEAD_CENTER - [0, 0.005, 0],
        [0.0, 1.12, 0.0],
        [0.0, 1.30, 0.0],
        [0.09, 0.46, 0.0],
        [-0.09, 0.46, 0.0],
        [0.09, 0.03, 0.03],
        [-0.09, 0.03, 0.03],
        [0.0, 1.34, 0.0],
    ]
    parts[2].apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    for i in (3, 4, 7):  # legs and neck stand along y
        parts[i].apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    for part, move in zip(parts, moves, strict=True):
        part.apply_translation(move)
    body = trimesh.util.concatenate(parts)
    return body.vertices * scale, body.faces.astype(np.int64)


def _scalp_cap(scale: float):
    import trimesh

    cap = trimesh.creation.icosphere(subdivisions=3, radius=HEAD_RADIUS * 1.03)
    keep = cap.vertices[cap.faces].mean(1)[:, 1] > -0.02
    cap = trimesh.Trimesh(cap.vertices, cap.faces[keep], process=False)
    cap.remove_unreferenced_vertices()
    return (cap.vertices + HEAD_CENTER) * scale, cap.faces.astype(np.int64)


@dataclass
class HairBuild:
    vertices: np.ndarray  # (v, 3) metres
    faces: np.ndarray  # (f, 3)
    face_card: np.ndarray  # (f,)
    vertex_card: np.ndarray  # (v,)
    vertex_slot: np.ndarray  # (v,)
    vertex_ring_size: np.ndarray  # (v,)


def _build_hair(rng, designs: list[CardDesign], center0: np.ndarray) -> HairBuild:
    """Tubes for all cards; the inverse runs in design-normalized units, output in metres."""
    pts = np.concatenate([d.points for d in designs])
    norm = (pts - center0) * DESIGN_SCALE
    lengths = np.array([len(d.points) for d in designs])
    width = np.concatenate([d.width for d in designs]) * DESIGN_SCALE
    thick = np.concatenate([d.thickness for d in designs]) * DESIGN_SCALE
    ks = np.array([d.k for d in designs])
    mesh = cardmesh.build_mesh(
        norm, width, thick, lengths, card_k=ks, apex_side=np.ones(len(designs))
    )
    verts = mesh.vertices / DESIGN_SCALE + center0
    faces = mesh.faces.copy()
    face_card = mesh.face_card.copy()
    vertex_card = mesh.vertex_card.copy()
    vertex_slot = mesh.vertex_slot.copy()
    ring_size = np.where(
        np.isin(mesh.vertex_point, cardmesh.card_offsets(lengths) + lengths - 1)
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
    # defects that live in the topology
    extra_v, extra_card, extra_slot = [], [], []
    keep = np.ones(len(faces), dtype=bool)
    new_faces, new_face_card = [], []
    for c, d in enumerate(designs):
        if d.defect not in ("open", "bad_ends"):
            continue
        fidx = np.nonzero(face_card == c)[0]
        mid = fidx[len(fidx) // 2]
        if d.defect == "open":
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
    if extra_v or not keep.all():
        verts = np.concatenate([verts, np.array(extra_v).reshape(-1, 3)])
        vertex_card = np.concatenate([vertex_card, extra_card]).astype(np.int64)
        vertex_slot = np.concatenate([vertex_slot, extra_slot]).astype(np.int64)
        ring_size = np.concatenate([ring_size, np.zeros(len(extra_v), dtype=np.int64)])
        faces = np.concatenate([faces[keep], np.array(new_faces, dtype=np.int64).reshape(-1, 3)])
        face_card = np.concatenate([face_card[keep], new_face_card]).astype(np.int64)
    return HairBuild(verts, faces, face_card, vertex_card, vertex_slot, ring_size)


def _uv_seam(hair: HairBuild) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


# ----------------------------------------------------------------------------- writing


def _rot_y180(x: np.ndarray) -> np.ndarray:
    return x * np.array([-1.0, 1.0, -1.0])


def _skeleton_world(scale: float) -> dict[str, np.ndarray]:
    return {name: np.array(pos) * scale for name, _, _, pos in SKELETON}


def _write_glb(char: Character, hair_parts, body, cap, texture: bytes) -> tuple[bytes, dict]:
    """Assemble the VRM; returns the bytes and facts the truth needs."""
    w = GlbWriter()
    scale = char.height / BODY_HEIGHT
    joints = _skeleton_world(scale)
    turn = _rot_y180 if char.vrm0 else (lambda a: a)
    nodes: list[dict] = []
    index = {name: i for i, (name, *_rest) in enumerate(SKELETON)}
    for name, parent, _bone, _pos in SKELETON:
        world = turn(joints[name])
        local = world - (turn(joints[parent]) if parent else 0.0)
        node = {"name": name, "translation": [float(v) for v in local]}
        kids = [index[n] for n, par, *_ in SKELETON if par == name]
        if kids:
            node["children"] = kids
        nodes.append(node)

    image_view = w.add_view(texture)
    doc: dict = {
        "asset": {"version": "2.0", "generator": "animehair synthesize"},
        "images": [{"bufferView": image_view, "mimeType": "image/png", "name": "hair_tex"}],
        "samplers": [{}],
        "textures": [{"source": 0, "sampler": 0}],
        "materials": [],
        "meshes": [],
    }

    def material(name: str) -> int:
        doc["materials"].append(
            {"name": name, "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}
        )
        return len(doc["materials"]) - 1

    def primitive(verts, faces, mat, uv=None, skin_joint=None):
        attrs = {"POSITION": w.add_accessor(verts.astype(np.float32), "VEC3", target=34962)}
        if uv is not None:
            attrs["TEXCOORD_0"] = w.add_accessor(uv.astype(np.float32), "VEC2", target=34962)
        if skin_joint is not None:
            j = np.zeros((len(verts), 4), dtype=np.uint8)
            j[:, 0] = skin_joint
            wt = np.zeros((len(verts), 4), dtype=np.float32)
            wt[:, 0] = 1.0
            attrs["JOINTS_0"] = w.add_accessor(j, "VEC4", target=34962)
            attrs["WEIGHTS_0"] = w.add_accessor(wt, "VEC4", target=34962)
        ind = w.add_accessor(faces.astype(np.uint32).reshape(-1, 1), "SCALAR", target=34963)
        return {"attributes": attrs, "indices": ind, "material": mat, "mode": 4}

    scene_nodes = [index["Root"]]

    def add_mesh(name: str, verts: np.ndarray, faces: np.ndarray) -> None:
        prim = primitive(turn(verts), faces, material(f"{name} (Instance)"))
        doc["meshes"].append({"name": name, "primitives": [prim]})
        nodes.append({"name": name, "mesh": len(doc["meshes"]) - 1})
        scene_nodes.append(len(nodes) - 1)

    bv, bf = body
    cv, cf = cap
    add_mesh(BODY_NAME, bv, bf)
    add_mesh(HAIRBACK_NAME, cv, cf)

    if hair_parts:
        head_joint = index["J_Bip_C_Head"]
        hair_node: dict = {"name": HAIR_NODE, "mesh": 2}
        if char.skinned:
            # bind pose = the stored positions; the node's own transform must be ignored
            hair_node["skin"] = 0
            hair_node["translation"] = [0.0, 3.0, 0.0]
            inv_bind = np.stack(
                [np.linalg.inv(_translation(turn(joints[n]))).T.ravel() for n, *_ in SKELETON]
            ).astype(np.float32)
            doc["skins"] = [
                {
                    "joints": list(range(len(SKELETON))),
                    "inverseBindMatrices": w.add_accessor(inv_bind, "MAT4"),
                }
            ]
            to_local = np.eye(4)
        else:
            # an unskinned node transform that extract must apply
            hair_node["translation"] = [0.0, float(1.2 * scale), 0.0]
            hair_node["rotation"] = [0.0, float(np.sin(0.1)), 0.0, float(np.cos(0.1))]
            to_local = np.linalg.inv(node_matrix(hair_node))
        prims = []
        for mat_name, (verts, faces, uv) in hair_parts:
            world = turn(verts)
            local = world @ to_local[:3, :3].T + to_local[:3, 3]
            prims.append(
                primitive(
                    local,
                    faces,
                    material(mat_name),
                    uv,
                    skin_joint=head_joint if char.skinned else None,
                )
            )
        doc["meshes"].append({"name": "Hair001.baked", "primitives": prims})
        nodes.append(hair_node)
        scene_nodes.append(len(nodes) - 1)

    doc["nodes"] = nodes
    doc["scenes"] = [{"nodes": scene_nodes}]
    doc["scene"] = 0
    if char.vrm0:
        doc["extensionsUsed"] = ["VRM"]
        doc["extensions"] = {
            "VRM": {
                "specVersion": "0.0",
                "humanoid": {
                    "humanBones": [
                        {"bone": bone, "node": index[name], "useDefaultValues": True}
                        for name, _, bone, _ in SKELETON
                        if bone
                    ]
                },
            }
        }
    else:
        doc["extensionsUsed"] = ["VRMC_vrm"]
        doc["extensions"] = {
            "VRMC_vrm": {
                "specVersion": "1.0",
                "humanoid": {
                    "humanBones": {
                        bone: {"node": index[name]} for name, _, bone, _ in SKELETON if bone
                    }
                },
            }
        }
    all_world = [turn(bv), turn(cv), np.array([turn(joints[n]) for n, *_ in SKELETON])]
    all_world += [turn(v) for _, (v, _, _) in hair_parts]
    return w.finish(doc), {"world_points": np.concatenate(all_world)}


def _translation(t: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def _truth(char, designs, hair, norm_center, norm_scale, gates) -> dict:
    """What a correct pipeline must find: status, reason, recall and the valid cards."""
    valid_card = np.array([d.defect is None for d in designs])
    used = np.unique(hair.faces)
    covered = np.zeros(len(hair.vertices), dtype=bool)
    covered[np.unique(hair.faces[valid_card[hair.face_card]])] = True
    recall = float(covered[used].mean()) if len(used) else 0.0
    turn = _rot_y180 if char.vrm0 else (lambda a: a)
    cards = []
    for d in designs:
        if d.defect is not None:
            continue
        p = (turn(d.points) - norm_center) * norm_scale
        # extract turns VRM 0.x characters to face +z again
        p = _rot_y180(p) if char.vrm0 else p
        w = d.width * norm_scale
        t = d.thickness * norm_scale
        cards.append(
            {
                "shape": "diamond" if d.k == 4 else "triangle",
                "apex_side": 0 if d.k == 4 else 1,
                "points": np.column_stack([p, w, t]),
            }
        )
    # sequence order: atan2(mean_x, mean_z) ascending
    angle = np.array(
        [np.arctan2(c["points"][:, 0].mean(), c["points"][:, 2].mean()) for c in cards]
    )
    order = np.argsort(angle, kind="stable")
    cards = [cards[i] for i in order]
    n_points = int(sum(len(c["points"]) for c in cards))
    max_w = max((float(c["points"][:, 3:5].max()) for c in cards), default=0.0)
    if recall < gates.min_recall:
        reason = "low_recall"
    elif max_w > gates.max_width_thickness:
        reason = "outlier_width_thickness"
    elif n_points > gates.max_points:
        reason = "too_many_points"
    else:
        reason = None
    causes: dict[str, int] = {}
    for d in designs:
        if d.defect:
            causes[d.defect] = causes.get(d.defect, 0) + 1
    return {
        "status": "accepted" if reason is None else "rejected",
        "reason": reason,
        "recall": recall,
        "n_cards_valid": len(cards),
        "invalid_causes": causes,
        "cards": [{**c, "points": c["points"].tolist()} for c in cards],
    }


def synthesize_character(
    index: int, kind: str, p: SynthesizeParams, gates: GatesParams = REFERENCE_GATES
) -> tuple[bytes, dict]:
    """One character file and its truth."""
    rng = np.random.default_rng([p.seed, index])
    char = _design_character(rng, index, kind, p)
    scale = char.height / BODY_HEIGHT
    body = _body_mesh(scale)
    cap = _scalp_cap(scale)
    texture = b"\x89PNG\r\n\x1a\n" + rng.bytes(256)
    hair_parts = []
    hair = None
    if char.cards:
        center0 = np.array([0.0, 0.8 * scale, 0.0])
        hair = _build_hair(rng, char.cards, center0)
        verts, faces, uv = _uv_seam(hair)
        n_mat = int(rng.integers(1, 4))
        mat_of_card = rng.integers(0, n_mat, size=len(char.cards))
        face_mat = mat_of_card[hair.face_card]
        for m in range(n_mat):
            f = faces[face_mat == m]
            if len(f) == 0:
                continue
            used, inverse = np.unique(f, return_inverse=True)
            prim_v = verts[used].copy()
            if kind == "nan" and m == 0:
                prim_v[len(prim_v) // 2] = np.nan
            hair_parts.append((HAIR_MATERIALS[m], (prim_v, inverse.reshape(-1, 3), uv[used])))
    data, facts = _write_glb(char, hair_parts, body, cap, texture)
    pts = facts["world_points"]
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(0), pts.max(0)
    center = (lo + hi) / 2
    nscale = 1.0 / float((hi - lo).max())
    canonical_center = _rot_y180(center) if char.vrm0 else center  # the frame facing +z
    truth: dict = {
        "file": f"{char.name}.vrm",
        "kind": kind,
        "vrm_version": "0.x" if char.vrm0 else "1.0",
        "skinned": char.skinned,
        "norm_center": canonical_center.tolist(),
        "norm_scale": nscale,
        "head_center": ((HEAD_CENTER * scale - canonical_center) * nscale).tolist(),
        "head_radius": HEAD_RADIUS * scale * nscale,
    }
    if kind == "truncated":
        data = data[: len(data) * 3 // 5]
        truth.update(status="rejected", reason="unreadable", cards=[])
    elif kind == "random_bytes":
        data = rng.bytes(4096)
        truth.update(status="rejected", reason="unreadable", cards=[])
    elif kind == "no_hair":
        truth.update(status="rejected", reason="no_hair", cards=[])
    elif kind == "nan":
        truth.update(status="rejected", reason="invalid_geometry", cards=[])
    else:
        truth.update(_truth(char, char.cards, hair, center, nscale, gates))
    truth["n_hair_triangles"] = int(len(hair.faces)) if hair is not None else 0
    return data, truth


def corpus_plan(p: SynthesizeParams) -> list[str]:
    """Kind of each character: ``round(share * n)`` of each defect kind, the rest clean,
    in an order shuffled by the seed."""
    counts = {k: int(np.floor(getattr(p, f"share_{k}") * p.n + 0.5)) for k in KINDS}
    while sum(counts.values()) > p.n:  # shares summing past 1: trim the largest
        counts[max(counts, key=counts.get)] -= 1
    kinds = [k for k in KINDS for _ in range(counts[k])]
    kinds += ["clean"] * (p.n - len(kinds))
    order = np.random.default_rng([p.seed, 2**31 - 1]).permutation(p.n)
    return [kinds[i] for i in order]


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def synthesize(
    out: str | Path, p: SynthesizeParams, gates: GatesParams = REFERENCE_GATES
) -> list[dict]:
    """Write the corpus to ``out``; returns the truths.

    The truth's expected status is the one under ``gates`` (the default thresholds, not
    whatever params.yaml says, so that the corpus does not change with the gates).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = corpus_plan(p)
    truths = []
    originals: list[tuple[bytes, dict]] = []
    for i, kind in enumerate(plan):
        if kind == "duplicate" and originals:
            # the same hair geometry as an earlier clean character, re-textured
            src_data, src_truth = originals[
                int(np.random.default_rng([p.seed, i]).integers(len(originals)))
            ]
            data = _retexture(src_data, seed=(p.seed, i))
            truth = {
                **src_truth,
                "file": f"vroid_{i:05d}.vrm",
                "kind": "duplicate",
                "status": "rejected",
                "reason": "duplicate",
                "duplicate_of": src_truth["file"],
            }
        else:
            data, truth = synthesize_character(
                i, "clean" if kind == "duplicate" else kind, p, gates
            )
            if truth["status"] == "accepted":
                originals.append((data, truth))
        truth["sha256"] = hashlib.sha256(data).hexdigest()
        name = f"vroid_{i:05d}"
        _atomic_write(out / f"{name}.vrm", data)
        _atomic_write(out / f"{name}.truth.json", json.dumps(truth, sort_keys=True).encode())
        truths.append(truth)
    return truths


def _retexture(data: bytes, *, seed) -> bytes:
    """Same GLB with other texture bytes (a recoloured character)."""
    from pipeline.gltf import load_document

    doc = load_document("x.glb", data)
    view = doc.json["bufferViews"][doc.json["images"][0]["bufferView"]]
    start = 20 + len(json.dumps(doc.json, separators=(",", ":"), sort_keys=True).encode())
    start += -start % 4 + 8 + view["byteOffset"]
    rng = np.random.default_rng(list(seed))
    new = bytearray(data)
    new[start + 8 : start + view["byteLength"]] = rng.bytes(view["byteLength"] - 8)
    return bytes(new)


def main(params: Params | None = None) -> None:
    from pipeline.params import load_params

    params = params or load_params()
    out = Path(params.synthesize.out)
    if Path(params.input.dir).resolve() != out.resolve():
        # real data configured: nothing to synthesize
        out.mkdir(parents=True, exist_ok=True)
        (out / "SKIPPED").write_text(f"input.dir is {params.input.dir}; no corpus synthesized\n")
        return
    synthesize(out, params.synthesize)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    main()


def render_preview(corpus: str | Path, names: list[str], out: str | Path) -> Path:
    """Front / side / top renders of some corpus characters: each card its own colour,
    the head in grey for scale. Reads the written files back through extract and split."""
    import trimesh

    from pipeline.params import ExtractParams
    from pipeline.render import card_colors, render_sheet
    from stages.extract import extract_file
    from stages.merge import merge_vertices
    from stages.split import face_components

    rows = []
    for name in names:
        mesh = extract_file(Path(corpus) / name, name, ExtractParams())
        truth = json.loads((Path(corpus) / name).with_suffix(".truth.json").read_text())
        verts, faces = merge_vertices(mesh.vertices, mesh.faces, tolerance=1e-6)
        comp, _ = face_components(faces, len(verts))
        head = trimesh.creation.icosphere(subdivisions=3, radius=truth["head_radius"])
        n = int(comp.max()) + 1
        colors = np.vstack([card_colors(n), [[0.78, 0.74, 0.7]]])
        v = np.vstack([verts, head.vertices + truth["head_center"]])
        f = np.vstack([faces, head.faces + len(verts)])
        g = np.concatenate([comp, np.full(len(head.faces), n)])
        rows.append((f"{name} ({truth['kind']}, {n} cards)", v, f, g, colors))
    return render_sheet(rows, out)
