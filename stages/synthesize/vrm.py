"""Writing a character as VRM: skeleton nodes, body, scalp cap and hair primitives.

VRM 1.0 (``VRMC_vrm``) or VRM 0.x (``VRM``, the character turned to face -z). Skinned
hair carries a bogus node transform that readers must ignore; unskinned hair carries a
real one that readers must apply.
"""

from __future__ import annotations

import json
import math

import numpy as np

from pipeline.formats.glb import GlbWriter
from pipeline.formats.gltf import node_matrix
from pipeline.geometry import libm
from stages.synthesize.design import BODY_HEIGHT, HEAD_CENTER, HEAD_RADIUS, SKELETON, Character

BODY_NAME = "N00_000_00_Body_00_SKIN"
HAIRBACK_NAME = "N00_000_00_HairBack_00_HAIR"
HAIR_NODE = "Hair001"
#: asset.generator of every generated file
GENERATOR = "animehair synthesize"
#: hair materials as VRoid names them
HAIR_MATERIALS = [f"N00_000_Hair_00_HAIR_0{i} (Instance)" for i in (1, 2, 3)]


def _cylinder(radius: float, height: float, sections: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along z, centred on the origin, faces wound outwards. Its ring
    comes from :mod:`pipeline.geometry.libm`, not numpy's trigonometry (trimesh's cylinder uses
    numpy's, whose last bits depend on the CPU)."""
    ang = 2.0 * np.pi * np.arange(sections) / sections
    ring = np.column_stack([radius * libm.cos(ang), radius * libm.sin(ang)])
    half = height / 2.0
    verts = np.concatenate(
        [
            [[0.0, 0.0, -half], [0.0, 0.0, half]],
            np.column_stack([ring, np.full(sections, -half)]),
            np.column_stack([ring, np.full(sections, half)]),
        ]
    )
    i = np.arange(sections)
    j = (i + 1) % sections
    lo, hi = 2 + i, 2 + sections + i
    lo_next, hi_next = 2 + j, 2 + sections + j
    faces = np.concatenate(
        [
            np.column_stack([np.zeros(sections, np.int64), lo_next, lo]),  # bottom cap
            np.column_stack([np.ones(sections, np.int64), hi, hi_next]),  # top cap
            np.column_stack([lo, lo_next, hi_next]),  # side
            np.column_stack([lo, hi_next, hi]),
        ]
    )
    return verts, faces


def body_mesh(scale: float) -> tuple[np.ndarray, np.ndarray]:
    """A T-posed body (head, torso, arms, legs, feet, neck) of boxes, cylinders and an
    icosphere, in metres; exact arithmetic and :mod:`pipeline.geometry.libm` only, so that its
    bytes are the same on every CPU."""
    import trimesh

    def box(extents) -> tuple[np.ndarray, np.ndarray]:
        m = trimesh.creation.box(extents=extents)
        return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)

    # exact quarter turns of a cylinder along z
    def along_x(mesh):
        return mesh[0][:, [2, 1, 0]] * [1.0, 1.0, -1.0], mesh[1]

    def along_y(mesh):
        return mesh[0][:, [0, 2, 1]] * [1.0, -1.0, 1.0], mesh[1]

    head = trimesh.creation.icosphere(subdivisions=2, radius=HEAD_RADIUS * 0.97)
    leg, foot = along_y(_cylinder(0.065, 0.85, 10)), box((0.1, 0.06, 0.24))
    parts = [
        (np.asarray(head.vertices, float), np.asarray(head.faces, np.int64)),
        box((0.3, 0.45, 0.18)),
        along_x(_cylinder(0.05, 1.3, 10)),  # arms, T-pose
        leg,
        leg,
        foot,
        foot,
        along_y(_cylinder(0.04, 0.12, 10)),  # neck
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
    verts, faces = trimesh.util.append_faces(
        [v + move for (v, _), move in zip(parts, moves, strict=True)], [f for _, f in parts]
    )
    return verts * scale, faces.astype(np.int64)


def scalp_cap(scale: float):
    import trimesh

    cap = trimesh.creation.icosphere(subdivisions=3, radius=HEAD_RADIUS * 1.03)
    keep = cap.vertices[cap.faces].mean(1)[:, 1] > -0.02
    cap = trimesh.Trimesh(cap.vertices, cap.faces[keep], process=False)
    cap.remove_unreferenced_vertices()
    return (cap.vertices + HEAD_CENTER) * scale, cap.faces.astype(np.int64)


def rot_y180(x: np.ndarray) -> np.ndarray:
    return x * np.array([-1.0, 1.0, -1.0])


def skeleton_world(scale: float) -> dict[str, np.ndarray]:
    return {name: np.array(pos) * scale for name, _, _, pos in SKELETON}


def write_vrm(
    char: Character, hair_parts, body, cap, texture: bytes, meta: dict
) -> tuple[bytes, dict]:
    """Assemble the VRM; returns the bytes and facts the truth needs."""
    w = GlbWriter()
    scale = char.height / BODY_HEIGHT
    joints = skeleton_world(scale)
    turn = rot_y180 if char.vrm0 else (lambda a: a)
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
        "asset": {"version": "2.0", "generator": GENERATOR},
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
            hair_node["rotation"] = [0.0, math.sin(0.1), 0.0, math.cos(0.1)]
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
                "meta": meta,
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
                "meta": meta,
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


def retexture(data: bytes, *, seed) -> bytes:
    """Same GLB with other texture bytes (a recoloured character)."""
    from pipeline.formats.gltf import load_document

    doc = load_document("x.glb", data)
    view = doc.json["bufferViews"][doc.json["images"][0]["bufferView"]]
    start = 20 + len(json.dumps(doc.json, separators=(",", ":"), sort_keys=True).encode())
    start += -start % 4 + 8 + view["byteOffset"]
    rng = np.random.default_rng(list(seed))
    new = bytearray(data)
    new[start + 8 : start + view["byteLength"]] = rng.bytes(view["byteLength"] - 8)
    return bytes(new)
