"""Extract: hair triangles of a VRM/GLB/glTF character, in the canonical normalized frame.

Canonical frame: y up, the character facing +z, centred on its whole bounding box (all
mesh vertices and all node positions) and scaled so its largest extent is 1. VRM 0.x
characters face -z and are turned 180 degrees about y; humanoid bones, where mapped,
decide over the version. A file of hair alone, without body or skeleton, is placed by
its metres (glTF's unit) in the frame of a standard character: ``extract.hair_only_extent``
for the extent, the hair's top centre at (0, 0.5, ``extract.hair_only_top_z``).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import (
    HairMesh,
    Identity,
    Rejected,
    empty_stats,
    hairstyle_id,
    placeholder_identity,
)
from pipeline.formats.gltf import (
    MODE_TRIANGLES,
    Document,
    GltfError,
    accessor_count,
    humanoid_nodes,
    load_document,
    read_accessor,
    vrm_version,
    world_matrices,
)
from pipeline.formats.provenance import UNKNOWN, Provenance, license_refusal, read_provenance
from pipeline.run.claims import geometry_key
from pipeline.run.errors import stage_entry
from pipeline.run.io import sha256_bytes
from pipeline.run.params import ExtractParams, LicenseParams, Params
from pipeline.run.runner import SourceFile, StageSpec, run_stage
from schemas import NormSource, Reason

log = logging.getLogger(__name__)

STAGE = "extract"
#: humanoid bone pairs whose left - right x difference tells the facing
FACING_BONES = (
    ("leftEye", "rightEye"),
    ("leftUpperArm", "rightUpperArm"),
    ("leftHand", "rightHand"),
    ("leftUpperLeg", "rightUpperLeg"),
)
ROT_Y180 = np.diag([-1.0, 1.0, -1.0])
_EYE3 = np.eye(3)


@dataclass(frozen=True)
class _Prim:
    node: int
    node_name: str
    material: str
    spec: dict
    world: np.ndarray  # (4, 4)


def _primitives(doc: Document, worlds: dict[int, np.ndarray]) -> list[_Prim]:
    nodes, meshes = doc.json.get("nodes", []), doc.json.get("meshes", [])
    materials = doc.json.get("materials", [])
    out = []
    for idx, world in sorted(worlds.items()):
        node = nodes[idx]
        if "mesh" not in node:
            continue
        mesh_i = node["mesh"]
        if not isinstance(mesh_i, int) or not 0 <= mesh_i < len(meshes):
            raise GltfError(
                Reason.UNREADABLE, f"node {idx} names mesh {mesh_i!r}, which does not exist"
            )
        # a skinned mesh is taken in its bind pose: glTF ignores the node's transform
        m = np.eye(4) if "skin" in node else world
        for prim in meshes[mesh_i].get("primitives", []):
            mat_i = prim.get("material")
            mat = (
                materials[mat_i].get("name", "")
                if isinstance(mat_i, int) and 0 <= mat_i < len(materials)
                else ""
            )
            out.append(_Prim(idx, str(node.get("name", "")), str(mat), prim, m))
    return out


def _is_hair(prim: _Prim, include: re.Pattern, exclude: re.Pattern) -> bool:
    names = (prim.material, prim.node_name)
    return any(include.search(n) for n in names) and not any(exclude.search(n) for n in names)


def _box_corners(lo, hi) -> np.ndarray:
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def _transform(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    shift = m[:3, 3]
    if np.array_equal(m[:3, :3], _EYE3) and not (np.signbit(shift) & (shift == 0)).any():
        # a pure translation (every hair node of the real files): the product with the
        # identity gives each coordinate back exactly (x * 1 + y * 0 + z * 0; a -0.0 that
        # it may turn into +0.0 becomes +0.0 by any shift but -0.0), so one pass, not two
        return points + shift
    # one coordinate at a time, by ufuncs: equal points give equal bits (a matrix
    # product's kernel may round rows differently), so the seam copies of a file stay
    # exact copies for the weld
    x, y, z = np.ascontiguousarray(points.T)
    r = m[:3, :3]
    return np.stack([x * r[i, 0] + y * r[i, 1] + z * r[i, 2] + shift[i] for i in range(3)], axis=1)


def _positions_bounds(doc: Document, prim: _Prim) -> np.ndarray | None:
    """World-space box corners of a (non-hair) primitive from its accessor bounds."""
    acc_i = prim.spec.get("attributes", {}).get("POSITION")
    if not isinstance(acc_i, int):
        return None
    acc = doc.json["accessors"][acc_i] if 0 <= acc_i < len(doc.json.get("accessors", [])) else {}
    lo, hi = acc.get("min"), acc.get("max")
    if isinstance(lo, list) and isinstance(hi, list) and len(lo) == 3 and len(hi) == 3:
        corners = _box_corners(np.asarray(lo, float), np.asarray(hi, float))
    else:
        corners = read_accessor(doc, acc_i).astype(np.float64)
    return _transform(corners, prim.world)


def _decode_hair(
    doc: Document, prims: list[_Prim], caps: ExtractParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hair positions and triangles of the primitives, and the vertices of each run of
    primitives that share a node transform; the declared counts are checked against the
    caps before anything is read."""
    counts, n_index = [], 0
    for p in prims:
        if p.spec.get("mode", MODE_TRIANGLES) != MODE_TRIANGLES:
            raise GltfError(
                Reason.INVALID_GEOMETRY,
                f"primitive of {p.node_name!r} is not triangles (mode {p.spec.get('mode')})",
            )
        acc_i = p.spec.get("attributes", {}).get("POSITION")
        if not isinstance(acc_i, int):
            raise GltfError(
                Reason.INVALID_GEOMETRY, f"primitive of {p.node_name!r} has no POSITION"
            )
        counts.append(accessor_count(doc, acc_i))
        idx_i = p.spec.get("indices")
        n_index += accessor_count(doc, idx_i) if isinstance(idx_i, int) else counts[-1]
    if sum(counts) > caps.max_vertices:
        raise GltfError(
            Reason.INVALID_GEOMETRY,
            f"{sum(counts)} hair vertices exceed the cap of {caps.max_vertices}",
        )
    if n_index // 3 > caps.max_faces:
        raise GltfError(
            Reason.INVALID_GEOMETRY,
            f"{n_index // 3} hair triangles exceed the cap of {caps.max_faces}",
        )
    verts, faces, offset = [], [], 0
    for p, n in zip(prims, counts, strict=True):
        pos = read_accessor(doc, p.spec["attributes"]["POSITION"])
        if pos.shape[1] != 3 or pos.dtype.kind != "f":
            raise GltfError(Reason.INVALID_GEOMETRY, "POSITION is not a float VEC3")
        if not np.isfinite(pos).all():
            raise GltfError(Reason.INVALID_GEOMETRY, f"NaN or Inf coordinates in {p.material!r}")
        if "indices" in p.spec:
            idx = read_accessor(doc, p.spec["indices"])
            if idx.shape[1] != 1 or idx.dtype.kind not in "iu":
                raise GltfError(Reason.INVALID_GEOMETRY, "indices are not integer scalars")
            idx = idx.ravel().astype(np.int64)
        else:
            idx = np.arange(n, dtype=np.int64)
        if len(idx) == 0 or len(idx) % 3:
            raise GltfError(
                Reason.INVALID_GEOMETRY,
                f"primitive {p.material!r} has {len(idx)} indices (empty or not triangles)",
            )
        if idx.min() < 0 or idx.max() >= n:
            raise GltfError(
                Reason.INVALID_GEOMETRY,
                f"index {int(idx.max())} out of range for {n} vertices in {p.material!r}",
            )
        verts.append(_transform(pos.astype(np.float64), p.world))
        faces.append(idx.reshape(-1, 3) + offset)
        offset += n
    # a new run wherever the transform changes (the seam copies of one run are exact)
    change = [
        i for i in range(1, len(prims)) if not np.array_equal(prims[i].world, prims[i - 1].world)
    ]
    bounds = np.cumsum([0, *counts])[[0, *change, len(prims)]]
    runs = np.diff(bounds) if change else np.zeros(0, dtype=np.int64)
    return np.concatenate(verts), np.concatenate(faces), runs.astype(np.int64)


def _faces_minus_z(doc: Document, worlds: dict[int, np.ndarray]) -> bool:
    """Whether the character faces -z: humanoid left/right bones if mapped, else VRM version."""
    bones = humanoid_nodes(doc)
    for left, right in FACING_BONES:
        if left in bones and right in bones and bones[left] in worlds and bones[right] in worlds:
            dx = worlds[bones[left]][0, 3] - worlds[bones[right]][0, 3]
            if abs(dx) > 1e-6:
                return bool(dx < 0)  # facing +z puts the left side at +x
    return vrm_version(doc) == "0.x"


#: the extents (metres) a hair-only file may have and still be read as metres: from a
#: short cut's 0.15 m to hair longer than a tall character; outside, the hair's own box
HAIR_METRES = (0.05, 3.0)


def extract_document(
    doc: Document, source: str, sha256: str, p: ExtractParams, prov: Provenance = UNKNOWN
) -> HairMesh:
    include = re.compile(p.include, re.IGNORECASE)
    exclude = re.compile(p.exclude, re.IGNORECASE)
    worlds = world_matrices(doc, max_nodes=p.max_nodes)
    # primitive instances: one per primitive of the mesh of every node that has one (many
    # nodes may instance one large mesh, so the meshes alone do not bound the work)
    meshes, nodes = doc.json.get("meshes", []), doc.json.get("nodes", [])
    per_mesh = [len(m.get("primitives", [])) if isinstance(m, dict) else 0 for m in meshes]
    n_prims = sum(
        per_mesh[m]
        for i in worlds
        if isinstance(m := nodes[i].get("mesh"), int) and 0 <= m < len(per_mesh)
    )
    if n_prims > p.max_primitives:
        raise GltfError(
            Reason.UNREADABLE,
            f"{n_prims} mesh primitive instances exceed the cap of {p.max_primitives}",
        )
    prims = _primitives(doc, worlds)
    hair = [q for q in prims if _is_hair(q, include, exclude)]
    if not hair:
        raise GltfError(Reason.NO_HAIR, f"no primitive's material or node matches {p.include!r}")
    vertices, faces, runs = _decode_hair(doc, hair, p)

    rest = [q for q in prims if q not in hair]
    others = [c for q in rest if (c := _positions_bounds(doc, q)) is not None]
    # node positions: joints and empties; a mesh node's geometry speaks for it
    nodes = doc.json.get("nodes", [])
    joints = np.array([w[:3, 3] for i, w in worlds.items() if "mesh" not in nodes[i]]).reshape(
        -1, 3
    )
    # a body: any mesh that is not hair at all (the scalp cap does not count)
    if any(not include.search(q.material) and not include.search(q.node_name) for q in rest):
        source_kind = NormSource.CHARACTER
    elif doc.json.get("skins") or humanoid_nodes(doc):
        source_kind = NormSource.SKELETON
    else:
        source_kind = NormSource.HAIR
    cloud = [vertices]
    if source_kind != NormSource.HAIR:
        cloud += others + [joints]
    pts = np.concatenate(cloud).T.copy()  # (3, n): numpy reduces along rows far faster
    if not np.isfinite(pts).all():
        raise GltfError(Reason.INVALID_GEOMETRY, "NaN or Inf in node transforms or mesh bounds")
    lo, hi = pts.min(1), pts.max(1)
    extent = float((hi - lo).max())
    if extent <= 0:
        raise GltfError(Reason.INVALID_GEOMETRY, "the character has zero extent")
    center = (lo + hi) / 2.0
    scale = 1.0 / extent
    faces_minus_z = _faces_minus_z(doc, worlds)
    rot = ROT_Y180 if faces_minus_z else np.eye(3)
    if source_kind == NormSource.HAIR and HAIR_METRES[0] <= extent <= HAIR_METRES[1]:
        # hair alone, in glTF's metres: the frame of a standard character whose hair's
        # top centre is where a VRoid character's is
        source_kind = NormSource.STANDARD
        scale = 1.0 / p.hair_only_extent
        top = np.array([center[0], hi[1], center[2]])
        center = top - rot.T @ np.array([0.0, 0.5, p.hair_only_top_z]) / scale
    normalized = (vertices - center) * scale
    if faces_minus_z:  # (the identity's product would only cost a pass)
        normalized = normalized @ rot.T
    ident = Identity(
        hairstyle_id(sha256), source, sha256, rot @ center, scale, source_kind.value, prov
    )
    stats = empty_stats()
    return HairMesh(ident, normalized, faces.astype(np.int64, copy=False), stats, runs)


def extract_file(
    path: str | Path,
    source: str,
    p: ExtractParams,
    *,
    require: tuple[str, ...] = (),
    strict: bool = False,
):
    """One input file -> :class:`HairMesh` or :class:`Rejected`; never raises unless strict.

    ``require``: permissions the file's terms must grant (:mod:`pipeline.formats.provenance`),
    else it is rejected with reason ``license`` before any geometry is read.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > p.max_file_bytes:
            return Rejected(
                placeholder_identity(source, "0" * 64),
                Reason.UNREADABLE,
                STAGE,
                f"{size} bytes exceed the file-size cap of {p.max_file_bytes}",
            )
        data = path.read_bytes()
    except OSError as exc:
        if strict:
            raise
        return Rejected(
            placeholder_identity(source, "0" * 64), Reason.UNREADABLE, STAGE, f"cannot read: {exc}"
        )
    sha = sha256_bytes(data)
    prov = UNKNOWN
    try:
        doc = load_document(path, data, max_json_bytes=p.max_json_bytes)
        prov = read_provenance(doc.json)
        refusal = license_refusal(prov, require)
        if refusal:
            return Rejected(placeholder_identity(source, sha, prov), Reason.LICENSE, STAGE, refusal)
        return extract_document(doc, source, sha, p, prov)
    except GltfError as exc:
        if strict:
            raise
        return Rejected(placeholder_identity(source, sha, prov), exc.reason, STAGE, exc.message)
    except (
        ValueError,
        TypeError,
        KeyError,
        IndexError,
        AttributeError,
        OverflowError,
        MemoryError,
        RecursionError,
    ) as exc:
        # a malformed document the checks above did not name: still one report row
        if strict:
            raise
        log.warning("%s: unreadable (%s: %s)", source, type(exc).__name__, exc)
        return Rejected(
            placeholder_identity(source, sha, prov),
            Reason.UNREADABLE,
            STAGE,
            f"malformed glTF ({type(exc).__name__}: {exc})",
        )


@dataclass(frozen=True)
class ExtractInputs:
    """The params extract reads: its own section and the license requirement."""

    extract: ExtractParams
    license: LicenseParams


def extract_inputs(params: Params) -> ExtractInputs:
    return ExtractInputs(params.extract, params.license)


def extract_source(src: SourceFile, p: ExtractInputs) -> HairMesh | Rejected:
    return extract_file(src.path, src.source, p.extract, require=p.license.require)


def mesh_key(mesh: HairMesh) -> str:
    """The exact geometry the rest of the chain sees: a file whose key an earlier file
    has is that file's duplicate, whatever else (textures, metadata, name) differs."""
    # vertex indices fit 32 bits (extract.max_vertices): half the bytes to hash
    return geometry_key(mesh.vertices, mesh.faces.astype(np.uint32))


SPEC = StageSpec(
    name=STAGE,
    upstream=None,
    in_schema=None,
    out_schema=schemas.HAIR_MESH_SCHEMA,
    read=None,
    write=rec.hair_meshes_to_table,
    fn=extract_source,
    section=extract_inputs,
    key=mesh_key,
)


@stage_entry("extract")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
