"""Extract on synthesized and real files, and on every kind of bad input."""

from __future__ import annotations

import base64
import dataclasses
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.dataset.records import HairMesh, Rejected, hair_meshes_from_table
from pipeline.formats.glb import GlbWriter
from pipeline.formats.gltf import (
    Document,
    humanoid_nodes,
    load_document,
    node_matrix,
    world_matrices,
)
from pipeline.run.io import read_report
from pipeline.run.layout import stage_parts
from pipeline.run.params import default_params
from pipeline.run.runner import run_files
from schemas import HAIR_MESH_SCHEMA, read_table
from stages.extract import SPEC as EXTRACT
from stages.extract import _transform, extract_file
from tests.conftest import REAL_FILES
from tests.truth import load_truths

P = default_params().extract


def _hair_files(corpus):
    return {s: t for s, t in load_truths(corpus).items() if t["kind"] in ("clean", "minor_defects")}


def test_extract_recovers_exactly_the_hair_triangles(corpus):
    for src, truth in _hair_files(corpus).items():
        mesh = extract_file(corpus / src, src, P)
        assert isinstance(mesh, HairMesh), src
        assert len(mesh.faces) == truth["n_hair_triangles"], src  # HairBack and body excluded
        assert np.abs(mesh.vertices).max() <= 0.5 + 1e-9
        assert mesh.ident.norm_source == "character"
        assert mesh.ident.norm_scale == pytest.approx(truth["norm_scale"], rel=1e-6)
        np.testing.assert_allclose(mesh.ident.norm_center, truth["norm_center"], atol=1e-6)
        # the hair's box is where the truth's control points are
        pts = np.concatenate([np.asarray(c["points"])[:, :3] for c in truth["cards"]])
        assert np.abs(mesh.vertices.min(0) - pts.min(0)).max() < 0.03
        assert np.abs(mesh.vertices.max(0) - pts.max(0)).max() < 0.03


def test_vrm0_characters_are_turned_to_face_plus_z(corpus):
    truths = _hair_files(corpus)
    vrm0 = [s for s, t in truths.items() if t["vrm_version"] == "0.x"]
    vrm1 = [s for s, t in truths.items() if t["vrm_version"] == "1.0"]
    assert vrm0 and vrm1
    for src in vrm0 + vrm1:
        mesh = extract_file(corpus / src, src, P)
        truth = truths[src]
        pts = np.concatenate([np.asarray(c["points"])[:, :3] for c in truth["cards"]])
        # the same hair in the same canonical place, whatever the file's facing
        np.testing.assert_allclose(mesh.vertices.mean(0), pts.mean(0), atol=0.01)
        # bangs hang in front: the lowest front hair is at +z
        front = mesh.vertices[mesh.vertices[:, 2] > 0.03]
        assert len(front) > 0


def test_skinned_hair_ignores_its_node_transform(corpus):
    truths = _hair_files(corpus)
    skinned = [s for s, t in truths.items() if t["skinned"]]
    plain = [s for s, t in truths.items() if not t["skinned"]]
    assert skinned and plain
    for src in skinned + plain:
        mesh = extract_file(corpus / src, src, P)
        assert mesh.vertices[:, 1].max() <= 0.5 + 1e-9 and mesh.vertices[:, 1].min() > -0.2


def test_bad_files_get_their_reason_and_the_run_goes_on(corpus, params, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    good = next(iter(_hair_files(corpus)))
    data = (corpus / good).read_bytes()
    (folder / "good.vrm").write_bytes(data)
    (folder / "truncated.glb").write_bytes(data[: len(data) // 3])
    (folder / "random.vrm").write_bytes(np.random.default_rng(0).bytes(3000))
    (folder / "empty.gltf").write_bytes(b"")
    (folder / "notjson.gltf").write_text("{ not json")
    out = run_files(params.replace(input={"dir": str(folder)}), tmp_path / "out", [EXTRACT])
    rows = {r["source"]: r for r in read_report(out)}
    assert set(rows) == {"truncated.glb", "random.vrm", "empty.gltf", "notjson.gltf"}
    assert {r["reason"] for r in rows.values()} == {"unreadable"}
    assert all(r["stage"] == "extract" and r["message"] for r in rows.values())
    kept = [
        m for p in stage_parts(out) for m in hair_meshes_from_table(read_table(p, HAIR_MESH_SCHEMA))
    ]
    assert [m.ident.source for m in kept] == ["good.vrm"]


def _tiny_gltf(positions, indices, *, material="HairCard", mode=4, nan=False):
    """A minimal glTF document (JSON + binary) with one hair primitive."""
    w = GlbWriter()
    pos = np.asarray(positions, dtype=np.float32)
    if nan:
        pos = pos.copy()
        pos[0, 0] = np.nan
    prim = {"attributes": {"POSITION": w.add_accessor(pos, "VEC3")}, "material": 0, "mode": mode}
    if indices is not None:
        prim["indices"] = w.add_accessor(np.asarray(indices, np.uint32).reshape(-1, 1), "SCALAR")
    doc = {
        "asset": {"version": "2.0"},
        "materials": [{"name": material}],
        "meshes": [{"primitives": [prim]}],
        "nodes": [{"name": "n", "mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    return w, doc


TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


@pytest.mark.parametrize(
    "case,reason",
    [
        ("nan", "invalid_geometry"),
        ("index_out_of_range", "invalid_geometry"),
        ("points_mode", "invalid_geometry"),
        ("no_hair", "no_hair"),
        ("empty", "invalid_geometry"),
    ],
)
def test_geometry_defects(tmp_path, case, reason):
    kwargs = {
        "nan": case == "nan",
        "mode": 0 if case == "points_mode" else 4,
        "material": "Body" if case == "no_hair" else "HairCard",
    }
    indices = {"index_out_of_range": [0, 1, 7], "empty": []}.get(case, [0, 1, 2])
    w, doc = _tiny_gltf(TRI, indices, **kwargs)
    path = tmp_path / f"{case}.glb"
    path.write_bytes(w.finish(doc))
    out = extract_file(path, path.name, P)
    assert isinstance(out, Rejected) and out.reason == reason, (case, out)


def test_compressed_geometry_is_unreadable_with_a_reason(tmp_path):
    w, doc = _tiny_gltf(TRI, [0, 1, 2])
    doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    path = tmp_path / "draco.glb"
    path.write_bytes(w.finish(doc))
    out = extract_file(path, path.name, P)
    assert isinstance(out, Rejected) and out.reason == "unreadable" and "draco" in out.message


def test_vertex_cap_and_oversized_accessors_are_rejected_before_reading(tmp_path):
    w, doc = _tiny_gltf(TRI, [0, 1, 2])
    path = tmp_path / "cap.glb"
    path.write_bytes(w.finish(doc))
    out = extract_file(path, path.name, dataclasses.replace(P, max_vertices=2))
    assert isinstance(out, Rejected) and out.reason == "invalid_geometry" and "cap" in out.message
    doc["accessors"] = [dict(a) for a in w.accessors]
    w2, doc2 = _tiny_gltf(TRI, [0, 1, 2])
    data = w2.finish(doc2)
    # claim 10^12 vertices: the reader must refuse without allocating them
    js_len = struct.unpack_from("<I", data, 12)[0]
    js = json.loads(data[20 : 20 + js_len])
    js["accessors"][0]["count"] = 10**12
    js["accessors"][0].pop("min")
    js["accessors"][0].pop("max")
    raw = json.dumps(js).encode()
    raw += b" " * (-len(raw) % 4)
    binary = data[20 + js_len :]
    big = (
        struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(raw) + len(binary))
        + struct.pack("<II", len(raw), 0x4E4F534A)
        + raw
        + binary
    )
    path2 = tmp_path / "huge.glb"
    path2.write_bytes(big)
    out = extract_file(path2, path2.name, P)
    assert isinstance(out, Rejected) and out.reason in ("unreadable", "invalid_geometry")


def _gltf_json(tmp_path, name, uri):
    w, doc = _tiny_gltf(TRI, [0, 1, 2])
    glb = w.finish(doc)
    js_len = struct.unpack_from("<I", glb, 12)[0]
    js = json.loads(glb[20 : 20 + js_len])
    binary = glb[20 + js_len + 8 :]
    js["buffers"] = [{"byteLength": len(binary), "uri": uri(binary)}]
    path = tmp_path / name
    path.write_text(json.dumps(js))
    return path, binary


def test_gltf_with_bin_file_and_data_uri(tmp_path):
    path, binary = _gltf_json(tmp_path, "sep.gltf", lambda b: "sep.bin")
    (tmp_path / "sep.bin").write_bytes(binary)
    assert isinstance(extract_file(path, path.name, P), HairMesh)
    path, _ = _gltf_json(
        tmp_path,
        "data.gltf",
        lambda b: "data:application/octet-stream;base64," + base64.b64encode(b).decode(),
    )
    assert isinstance(extract_file(path, path.name, P), HairMesh)


@pytest.mark.parametrize(
    "uri", ["../outside.bin", "http://example.invalid/x.bin", "file:///etc/passwd", "/etc/passwd"]
)
def test_external_uris_that_leave_the_folder_are_never_opened(tmp_path, uri):
    inner = tmp_path / "in"
    inner.mkdir()
    path, binary = _gltf_json(inner, "evil.gltf", lambda b: uri)
    (tmp_path / "outside.bin").write_bytes(binary)  # exists, yet must not be read
    out = extract_file(path, path.name, P)
    assert isinstance(out, Rejected) and out.reason == "unreadable"
    assert uri in out.message


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_fuzzed_glb_never_raises(tmp_path, data):
    w, doc = _tiny_gltf(TRI * 3, list(range(9)))
    raw = bytearray(w.finish(doc))
    op = data.draw(st.sampled_from(["truncate", "flip", "length"]))
    if op == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    elif op == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
    else:
        off = data.draw(st.sampled_from([8, 12, 16]))
        raw[off : off + 4] = struct.pack("<I", data.draw(st.integers(0, 2**32 - 1)))
    path = tmp_path / "fuzz.glb"
    path.write_bytes(bytes(raw))
    out = extract_file(path, path.name, P)
    assert isinstance(out, (HairMesh, Rejected))


def test_real_vroid_files(real_vroid):
    for name in REAL_FILES:
        mesh = extract_file(real_vroid / name, name, P)
        assert isinstance(mesh, HairMesh), name
        assert mesh.ident.norm_source == "skeleton"
        y = mesh.vertices[:, 1]
        assert y.max() == pytest.approx(0.5, abs=1e-6)  # hair on top of the character
        assert 0.1 < y.min() < 0.4
        # every hair primitive is taken (all materials of the Hair001 mesh)
        doc = load_document(real_vroid / name)
        n_faces = sum(
            doc.json["accessors"][p["indices"]]["count"] // 3
            for m in doc.json["meshes"]
            for p in m["primitives"]
        )
        assert len(mesh.faces) == n_faces


def test_real_files_are_turned_by_their_bones(real_vroid):
    """eye.L sits at x < 0 in the file: the character faces -z and is turned."""
    for name in REAL_FILES:
        doc = load_document(real_vroid / name)
        worlds = world_matrices(doc)
        bones = humanoid_nodes(doc)
        eye_l = worlds[bones["leftEye"]][:3, 3]
        assert eye_l[0] < 0
        mesh = extract_file(real_vroid / name, name, P)
        centre, scale = mesh.ident.norm_center, mesh.ident.norm_scale
        # in the canonical frame (turned) the left eye is at +x and in front
        eye_canon = (np.diag([-1.0, 1.0, -1.0]) @ eye_l - centre) * scale
        assert eye_canon[0] > 0 and eye_canon[2] > mesh.vertices[:, 2].min()


def _worlds_by_products(doc) -> dict[int, np.ndarray]:
    """The oracle: every world matrix as the product of its chain of local matrices, in
    the walk's visiting order (a stack, last child first)."""
    nodes, out = doc.json["nodes"], {}
    stack = [(r, np.eye(4)) for r in doc.json["scenes"][doc.json.get("scene", 0)]["nodes"]]
    while stack:
        i, parent = stack.pop()
        out[i] = parent @ node_matrix(nodes[i])
        stack.extend((c, out[i]) for c in nodes[i].get("children", []))
    return out


def test_world_matrices_equal_the_products_of_local_matrices(real_vroid):
    """Translation-only chains are summed, not multiplied: the same bits, the same order."""
    q = [0.0, np.sin(0.3), 0.0, np.cos(0.3)]
    nodes = [
        {"translation": [0.5, 1.25, -0.0], "children": [1, 2, 4]},
        {"translation": [1, 2, 3]},  # integers
        {"rotation": q, "scale": [2.0, 2.0, 2.0], "children": [3]},
        {"translation": [0.1, 0.2, 0.3]},  # translation-only under a turned parent
        {"matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 7, 8, 9, 1], "children": [5]},
        {"translation": [1e-3, -2e-3, 3e-3], "children": [6]},
        {},  # no transform at all
    ]
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes}
    docs = [Document(json=gltf, buffers=[], path=Path("synthetic.gltf"))]
    docs += [load_document(real_vroid / name) for name in REAL_FILES]
    for doc in docs:
        got, want = world_matrices(doc), _worlds_by_products(doc)
        assert list(got) == list(want)
        for i in want:
            assert got[i].tobytes() == want[i].tobytes(), (doc.path.name, i)


@pytest.mark.parametrize(
    "extra",
    [
        '"x": [0.1, 1e-7, 5e-324, 1.7976931348623157e308, 123456789.123456789, -0.0]',
        '"x": NaN, "y": Infinity, "z": 1e400',  # json's extensions to the standard
        '"x": 123456789012345678901234567890',  # past 64 bits: an int, not a float
        '"x": 0.12345678901234567890123',
        '"x": "\\ud800", "x2": "\\u00e9"',  # a lone surrogate
        '"x": 1, "x": 2',  # the last of a repeated key
    ],
)
def test_gltf_json_reads_as_the_json_module_does(tmp_path, extra):
    text = '{"asset": {"version": "2.0"}, ' + extra + "}"
    path = tmp_path / "doc.gltf"
    path.write_bytes(text.encode("utf-8") + b"  \x00")
    got, want = load_document(path).json, json.loads(text)
    assert repr(got) == repr(want)  # repr: NaN is not equal to itself


def test_gltf_json_that_does_not_parse_is_unreadable(tmp_path):
    from pipeline.formats.gltf import GltfError

    for i, raw in enumerate([b'{"asset": {}, "x": "\xff"}', b"[" * 5000 + b"]" * 5000, b"{"]):
        path = tmp_path / f"bad{i}.gltf"
        path.write_bytes(raw)
        with pytest.raises(GltfError) as err:
            load_document(path)
        assert err.value.reason == "unreadable"


def test_node_transforms_keep_equal_points_equal_bit_for_bit():
    """A node's points are moved one coordinate at a time: equal points come out with
    equal bits wherever they lie in the array (the weld welds exact copies), the values
    are the matrix product's, and a translation-only node gives the shifted bits."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 3))
    points[rng.random((500, 3)) < 0.2] = 0.0
    copies = np.vstack([points, points[::-1], points[7:8].repeat(33, axis=0)])
    angle = 0.7
    rot = np.eye(4)
    rot[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    rot[:3, 3] = [0.1, 1.3, -0.02]
    got = _transform(copies, rot)
    n = len(points)
    bits = got.view(np.uint64)
    assert np.array_equal(bits[:n], bits[n : 2 * n][::-1])
    assert (bits[2 * n :] == bits[7]).all()
    np.testing.assert_allclose(got, copies @ rot[:3, :3].T + rot[:3, 3], rtol=0, atol=1e-15)
    for shift in ([0.0, 0.0, 0.0], [0.0, -1.25, 0.0], [3.5, 2.0, -0.0]):
        m = np.eye(4)
        m[:3, 3] = shift
        assert np.array_equal(_transform(points, m), points + np.array(shift)), shift
