"""A small, defensive glTF 2.0 / GLB / VRM reader and a GLB writer.

Reads only what the pipeline needs: the node tree, mesh primitives' POSITION and
indices, accessor bounds, and the VRM humanoid mapping. Images and textures are never
decoded. Every size a file declares is checked against the bytes actually present
before anything is allocated; external URIs must stay inside the input folder.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from schemas import Reason

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
TYPE_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
MODE_TRIANGLES = 4
#: required extensions that do not change how positions and indices are stored
SUPPORTED_REQUIRED = {
    "KHR_materials_unlit",
    "KHR_texture_transform",
    "KHR_materials_emissive_strength",
}
#: the largest JSON chunk parsed unless the caller says otherwise
MAX_JSON_BYTES = 16 * 1024 * 1024


class GltfError(Exception):
    """A file that cannot be used; ``reason`` is a report reason value."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason
        self.message = message


def _unreadable(msg: str) -> GltfError:
    return GltfError(Reason.UNREADABLE, msg)


@dataclass
class Document:
    """Parsed glTF JSON and its buffers (raw bytes, never copied)."""

    json: dict
    buffers: list[bytes | None]
    path: Path


def _parse_glb(data: bytes, path: Path, max_json: int) -> tuple[dict, memoryview | None]:
    if len(data) < 20:
        raise _unreadable(f"{path.name}: {len(data)} bytes, too short for a GLB header")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC:
        raise _unreadable(f"{path.name}: not a GLB file (magic {magic!r})")
    if version != 2:
        raise _unreadable(f"{path.name}: GLB version {version}, only 2 is supported")
    if length > len(data):
        raise _unreadable(f"{path.name}: header declares {length} bytes, file has {len(data)}")
    offset, doc, binary = 12, None, None
    while offset + 8 <= length:
        clen, ctype = struct.unpack_from("<II", data, offset)
        offset += 8
        if clen > length - offset:
            raise _unreadable(f"{path.name}: chunk of {clen} bytes runs past the end of the file")
        chunk = memoryview(data)[offset : offset + clen]  # no copy of the binary chunk
        offset += clen + (-clen % 4 if ctype == CHUNK_BIN else 0)
        if ctype == CHUNK_JSON and doc is None:
            if clen > max_json:
                raise _unreadable(f"{path.name}: JSON chunk of {clen} bytes is too large")
            doc = _parse_json(bytes(chunk), path)
        elif ctype == CHUNK_BIN and binary is None:
            binary = chunk
    if doc is None:
        raise _unreadable(f"{path.name}: GLB without a JSON chunk")
    return doc, binary


def _parse_json(raw: bytes, path: Path) -> dict:
    """The document of a glTF's JSON text (NaN and Infinity read as json reads them)."""
    raw = raw.rstrip(b" \x00")  # the chunk's padding
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise _unreadable(f"{path.name}: glTF JSON does not parse ({exc})") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise _unreadable(f"{path.name}: not a glTF document (no asset object)")
    return doc


def _resolve_uri(uri: str, path: Path) -> bytes:
    """Bytes of a buffer URI: a data URI, or a relative file inside the input's folder."""
    if uri.startswith("data:"):
        head, _, payload = uri.partition(",")
        if not head.endswith(";base64"):
            raise _unreadable(f"{path.name}: data URI is not base64")
        try:
            return base64.b64decode(payload, validate=True)
        except ValueError as exc:
            raise _unreadable(f"{path.name}: bad base64 in data URI") from exc
    if ":" in uri.split("/")[0] or uri.startswith(("/", "\\")):
        raise _unreadable(f"{path.name}: external URI {uri!r} names a scheme or absolute path")
    folder = path.parent.resolve()
    target = (folder / unquote(uri)).resolve()
    if not target.is_relative_to(folder):
        raise _unreadable(f"{path.name}: external URI {uri!r} leaves the input folder")
    if not target.is_file():
        raise _unreadable(f"{path.name}: external buffer {uri!r} is missing")
    return target.read_bytes()


def load_document(
    path: str | Path, data: bytes | None = None, *, max_json_bytes: int = MAX_JSON_BYTES
) -> Document:
    """Parse a .glb/.vrm (binary) or .gltf (JSON) file.

    Raises
    ------
    GltfError
        ``unreadable`` for anything that is not a usable glTF container.
    """
    path = Path(path)
    data = path.read_bytes() if data is None else data
    if data[:4] == GLB_MAGIC:
        doc, binary = _parse_glb(data, path, max_json_bytes)
    elif path.suffix.lower() == ".gltf":
        if len(data) > max_json_bytes:
            raise _unreadable(f"{path.name}: glTF JSON of {len(data)} bytes is too large")
        doc, binary = _parse_json(data, path), None
    else:
        raise _unreadable(f"{path.name}: neither a GLB container nor glTF JSON")
    required = doc.get("extensionsRequired") or []
    unsupported = sorted(set(required) - SUPPORTED_REQUIRED) if isinstance(required, list) else []
    if unsupported:
        raise _unreadable(f"{path.name}: requires unsupported glTF extensions {unsupported}")
    buffers: list[bytes | None] = []
    specs = doc.get("buffers", [])
    if not isinstance(specs, list):
        raise _unreadable(f"{path.name}: 'buffers' is not a list")
    for i, spec in enumerate(specs):
        if not isinstance(spec, dict):
            raise _unreadable(f"{path.name}: buffer {i} is not an object")
        uri = spec.get("uri")
        if uri is None:
            buf = binary if i == 0 else None
        elif isinstance(uri, str):
            buf = None  # resolved lazily: only buffers that hold needed geometry are read
        else:
            raise _unreadable(f"{path.name}: buffer {i} has a non-string uri")
        declared = spec.get("byteLength")
        if not isinstance(declared, int) or declared < 0:
            raise _unreadable(f"{path.name}: buffer {i} has no valid byteLength")
        if buf is not None and declared > len(buf):
            raise _unreadable(
                f"{path.name}: buffer {i} declares {declared} bytes, only {len(buf)} present"
            )
        buffers.append(buf)
    return Document(json=doc, buffers=buffers, path=path)


def _buffer(doc: Document, index: int) -> bytes:
    if not 0 <= index < len(doc.buffers):
        raise _unreadable(f"{doc.path.name}: buffer {index} does not exist")
    buf = doc.buffers[index]
    if buf is None:
        uri = doc.json["buffers"][index].get("uri")
        if uri is None:
            raise _unreadable(f"{doc.path.name}: buffer {index} has no data")
        buf = _resolve_uri(uri, doc.path)
        declared = doc.json["buffers"][index]["byteLength"]
        if declared > len(buf):
            raise _unreadable(
                f"{doc.path.name}: buffer {index} declares {declared} bytes, has {len(buf)}"
            )
        doc.buffers[index] = buf
    return buf


def _get(items: list, index, what: str, doc: Document) -> dict:
    if (
        not isinstance(index, int)
        or not 0 <= index < len(items)
        or not isinstance(items[index], dict)
    ):
        raise _unreadable(f"{doc.path.name}: {what} {index!r} does not exist")
    return items[index]


def accessor_count(doc: Document, index: int) -> int:
    acc = _get(doc.json.get("accessors", []), index, "accessor", doc)
    count = acc.get("count")
    if not isinstance(count, int) or count < 0:
        raise _unreadable(f"{doc.path.name}: accessor {index} has no valid count")
    return count


def read_accessor(doc: Document, index: int) -> np.ndarray:
    """Decode one accessor to an (count, width) array; sizes are checked first.

    Returns
    -------
    values : (count, width) array of the accessor's component type
        ``normalized`` integer accessors are returned as float32 in [0, 1] / [-1, 1].
    """
    acc = _get(doc.json.get("accessors", []), index, "accessor", doc)
    if "sparse" in acc:
        raise _unreadable(f"{doc.path.name}: sparse accessor {index} is not supported")
    ctype, atype = acc.get("componentType"), acc.get("type")
    if ctype not in COMPONENT_DTYPES or atype not in TYPE_WIDTH:
        raise _unreadable(f"{doc.path.name}: accessor {index} has type {atype}/{ctype}")
    dtype = np.dtype(COMPONENT_DTYPES[ctype]).newbyteorder("<")
    width = TYPE_WIDTH[atype]
    count = accessor_count(doc, index)
    if "bufferView" not in acc:
        return np.zeros((count, width), dtype=dtype)
    view = _get(doc.json.get("bufferViews", []), acc["bufferView"], "bufferView", doc)
    buf = _buffer(doc, view.get("buffer", -1))
    v_off = view.get("byteOffset", 0)
    v_len = view.get("byteLength")
    a_off = acc.get("byteOffset", 0)
    if not all(isinstance(x, int) and x >= 0 for x in (v_off, v_len, a_off)):
        raise _unreadable(f"{doc.path.name}: bufferView of accessor {index} has bad offsets")
    if v_off + v_len > len(buf):
        raise _unreadable(
            f"{doc.path.name}: bufferView {acc['bufferView']} runs past its buffer "
            f"({v_off + v_len} > {len(buf)} bytes)"
        )
    elem = dtype.itemsize * width
    stride = view.get("byteStride") or elem
    if not isinstance(stride, int) or stride < elem:
        raise _unreadable(f"{doc.path.name}: accessor {index} has byteStride {stride}")
    need = a_off + (stride * (count - 1) + elem if count else 0)
    if need > v_len:
        raise _unreadable(
            f"{doc.path.name}: accessor {index} needs {need} bytes, its bufferView has {v_len}"
        )
    start = v_off + a_off
    if stride == elem:
        out = np.frombuffer(buf, dtype=dtype, count=count * width, offset=start).reshape(
            count, width
        )
    else:
        raw = np.frombuffer(buf, dtype=np.uint8, count=need - a_off, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
        out = rows.copy().view(dtype).reshape(count, width)
    if acc.get("normalized") and dtype.kind in "iu":
        info = np.iinfo(dtype)
        out = np.maximum(out.astype(np.float32) / info.max, -1.0)
    return out


def node_matrix(node: dict) -> np.ndarray:
    """A node's local 4x4 matrix from ``matrix`` or translation/rotation/scale."""
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,):
            raise _unreadable("node matrix is not 16 numbers")
        return m.reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), dtype=np.float64)
    if "rotation" not in node and "scale" not in node:  # most nodes of a VRoid file
        if t.shape != (3,):
            raise _unreadable("node TRS has the wrong number of components")
        m = np.eye(4)
        m[:3, 3] = t
        return m
    q = np.asarray(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
        raise _unreadable("node TRS has the wrong number of components")
    x, y, z, w = q / max(np.linalg.norm(q), 1e-12)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


#: nodes read unless the caller says otherwise (VRoid characters have a few hundred)
MAX_NODES = 65_536


def world_matrices(doc: Document, *, max_nodes: int = MAX_NODES) -> dict[int, np.ndarray]:
    """World matrix of every node reachable from the default scene (or all roots).

    The walk keeps its own stack (no recursion, however deep the chain) and refuses a
    node reached twice (a cycle or a shared child), so its work is linear in the nodes.
    """
    nodes = doc.json.get("nodes", [])
    if not isinstance(nodes, list):
        raise _unreadable(f"{doc.path.name}: 'nodes' is not a list")
    if len(nodes) > max_nodes:
        raise _unreadable(f"{doc.path.name}: {len(nodes)} nodes exceed the cap of {max_nodes}")
    scenes = doc.json.get("scenes") or []
    scene_idx = doc.json.get("scene", 0)
    if scenes and isinstance(scene_idx, int) and 0 <= scene_idx < len(scenes):
        roots = scenes[scene_idx].get("nodes", [])
    else:
        children = {c for n in nodes if isinstance(n, dict) for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out: dict[int, np.ndarray | None] = {}
    # A node with only a translation under a parent whose world is one too (nearly every
    # node of a VRoid file) gets its world as three additions: what the 4x4 product
    # gives it, without the product's ~7 us per node. Stack entries: (node, the parent's
    # world matrix, or None with the parent's world translation).
    shifts: dict[int, tuple[float, float, float]] = {}
    stack: list = [(r, None, (0.0, 0.0, 0.0)) for r in roots]
    while stack:
        idx, parent, shift = stack.pop()
        if idx in out:
            raise _unreadable(f"{doc.path.name}: node {idx} appears twice in the scene graph")
        node = _get(nodes, idx, "node", doc)
        t = _translation_only(node) if parent is None else None
        if t is not None:
            shift = (shift[0] + t[0], shift[1] + t[1], shift[2] + t[2])
            shifts[idx] = shift
            out[idx] = None  # its place in the visiting order; filled below
            below = (None, shift)
        else:
            if parent is None:
                parent = np.eye(4)
                parent[:3, 3] = shift
            world = parent @ node_matrix(node)
            out[idx] = world
            below = (world, None)
        stack.extend((c, *below) for c in node.get("children", []))
    if shifts:
        batch = np.tile(np.eye(4), (len(shifts), 1, 1))
        batch[:, :3, 3] = list(shifts.values())
        out.update(zip(shifts, batch, strict=True))
    return out


def _translation_only(node: dict) -> tuple[float, float, float] | None:
    """A node's translation when it has nothing else (no matrix, rotation or scale)."""
    if "matrix" in node or "rotation" in node or "scale" in node:
        return None
    t = node.get("translation", (0.0, 0.0, 0.0))
    if not isinstance(t, list | tuple) or len(t) != 3:
        return None  # node_matrix says what is wrong with it
    if not all(type(x) in (int, float) for x in t):
        return None
    return (float(t[0]), float(t[1]), float(t[2]))


def humanoid_nodes(doc: Document) -> dict[str, int]:
    """VRM humanoid bone -> node index (VRM 0.x ``VRM`` or VRM 1.0 ``VRMC_vrm``)."""
    ext = doc.json.get("extensions") or {}
    out: dict[str, int] = {}
    vrm1 = (ext.get("VRMC_vrm") or {}).get("humanoid", {}).get("humanBones", {})
    if isinstance(vrm1, dict):
        for bone, spec in vrm1.items():
            if isinstance(spec, dict) and isinstance(spec.get("node"), int):
                out[bone] = spec["node"]
    vrm0 = (ext.get("VRM") or {}).get("humanoid", {}).get("humanBones", [])
    if isinstance(vrm0, list):
        for spec in vrm0:
            if isinstance(spec, dict) and isinstance(spec.get("node"), int):
                out.setdefault(str(spec.get("bone")), spec["node"])
    return out


def vrm_version(doc: Document) -> str | None:
    ext = doc.json.get("extensions") or {}
    if "VRMC_vrm" in ext:
        return "1.0"
    if "VRM" in ext:
        return "0.x"
    return None
