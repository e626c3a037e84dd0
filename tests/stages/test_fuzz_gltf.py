"""A structural fuzzer of the glTF JSON: whatever the document says, extract answers with a
hair mesh or a reject reason, never an exception.

Documents are drawn by hypothesis from the glTF keys extract reads, each holding values of
any JSON type (well-formed and not), over one small valid binary chunk: accessors with
odd counts, offsets, strides and types, buffer views past their buffer, dangling indices,
node graphs with cycles and shared children, primitives of any mode.
"""

from __future__ import annotations

import json
import struct

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.dataset.records import HairMesh, Rejected
from pipeline.run.params import default_params
from schemas import Reason
from stages.extract import extract_file

P = default_params().extract
#: 3 positions (float32) then 3 indices (uint32): 48 bytes
BINARY = (
    np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    + np.array([0, 1, 2], np.uint32).tobytes()
)

scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
small_int = st.one_of(st.integers(-3, 12), scalar)
junk = st.recursive(
    scalar, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3)
)

accessor = st.fixed_dictionaries(
    {},
    optional={
        "bufferView": small_int,
        "byteOffset": st.one_of(st.integers(-8, 64), scalar),
        "componentType": st.one_of(st.sampled_from([5120, 5121, 5122, 5123, 5125, 5126]), scalar),
        "count": st.one_of(st.integers(-2, 10), st.integers(0, 2**62), scalar),
        "type": st.one_of(st.sampled_from(["SCALAR", "VEC2", "VEC3", "VEC4", "MAT4"]), scalar),
        "min": junk,
        "max": junk,
        "normalized": st.booleans(),
        "sparse": junk,
    },
)
buffer_view = st.fixed_dictionaries(
    {},
    optional={
        "buffer": small_int,
        "byteOffset": st.one_of(st.integers(-4, 64), scalar),
        "byteLength": st.one_of(st.integers(-4, 96), scalar),
        "byteStride": st.one_of(st.integers(-4, 64), scalar),
    },
)
primitive = st.fixed_dictionaries(
    {},
    optional={
        "attributes": st.one_of(st.fixed_dictionaries({"POSITION": small_int}), junk),
        "indices": small_int,
        "material": small_int,
        "mode": st.one_of(st.integers(0, 6), scalar),
    },
)
node = st.fixed_dictionaries(
    {},
    optional={
        "name": st.one_of(st.sampled_from(["Hair001", "Body", "J_Bip_C_Head"]), scalar),
        "mesh": small_int,
        "children": st.one_of(st.lists(small_int, max_size=4), scalar),
        "matrix": st.one_of(st.lists(st.floats(-2, 2), min_size=16, max_size=16), junk),
        "translation": st.one_of(st.lists(st.floats(-2, 2), min_size=3, max_size=3), junk),
        "rotation": st.one_of(st.lists(st.floats(-1, 1), min_size=4, max_size=4), junk),
        "scale": junk,
        "skin": small_int,
    },
)
document = st.fixed_dictionaries(
    {"asset": st.one_of(st.just({"version": "2.0"}), junk)},
    optional={
        "buffers": st.one_of(st.just([{"byteLength": len(BINARY)}]), st.lists(junk, max_size=2)),
        "bufferViews": st.lists(buffer_view, max_size=3),
        "accessors": st.lists(accessor, max_size=4),
        "meshes": st.lists(
            st.one_of(st.fixed_dictionaries({"primitives": st.lists(primitive, max_size=3)}), junk),
            max_size=3,
        ),
        "materials": st.lists(
            st.one_of(st.fixed_dictionaries({"name": st.sampled_from(["Hair_01", "Skin"])}), junk),
            max_size=3,
        ),
        "nodes": st.lists(node, max_size=6),
        "scenes": st.lists(st.one_of(st.fixed_dictionaries({"nodes": st.lists(small_int)}), junk)),
        "scene": small_int,
        "extensions": junk,
        "extensionsRequired": st.one_of(st.lists(st.text(max_size=6), max_size=2), junk),
        "skins": junk,
    },
)


def _glb(doc: dict) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(BINARY)
    return (
        struct.pack("<4sII", b"glTF", 2, total)
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(BINARY), 0x004E4942)
        + BINARY
    )


@settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(doc=document)
def test_any_document_gives_a_mesh_or_a_reason(tmp_path, doc):
    path = tmp_path / "fuzz.glb"
    path.write_bytes(_glb(doc))
    out = extract_file(path, "fuzz.glb", P)
    assert isinstance(out, HairMesh | Rejected)
    if isinstance(out, Rejected):
        assert out.reason in {r.value for r in Reason} and out.message
    else:
        assert np.isfinite(out.vertices).all() and out.faces.max() < len(out.vertices)
