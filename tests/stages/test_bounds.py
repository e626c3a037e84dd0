"""Bounded work per file: the inputs that would make a step quadratic, recursive or unbounded
are capped, each with a reject reason, and the linear paths stay linear.
"""

from __future__ import annotations

import dataclasses
import tracemalloc

import numpy as np

from pipeline.dataset.records import HairMesh, Rejected, placeholder_identity
from pipeline.formats.glb import GlbWriter
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.rings import analyze_cards
from pipeline.run.params import default_params
from schemas import CARD_CAUSES
from stages.extract import extract_file
from stages.merge import merge_mesh
from stages.split import split_components

P = default_params()
IDENT = placeholder_identity("x.vrm", "0" * 64)


def _write(tmp_path, doc, w, name="f.glb"):
    path = tmp_path / name
    path.write_bytes(w.finish(doc))
    return path


def _hair_doc(w, n_nodes=1, extra_nodes=None):
    pos = w.add_accessor(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), "VEC3")
    idx = w.add_accessor(np.array([[0], [1], [2]], np.uint32), "SCALAR")
    prim = {"attributes": {"POSITION": pos}, "indices": idx, "material": 0}
    nodes = [{"name": f"n{i}", "mesh": 0} for i in range(n_nodes)]
    return {
        "asset": {"version": "2.0"},
        "materials": [{"name": "Hair"}],
        "meshes": [{"primitives": [prim]}],
        "nodes": nodes + (extra_nodes or []),
        "scenes": [{"nodes": list(range(n_nodes))}],
        "scene": 0,
    }


def test_a_pile_of_distinct_vertices_is_rejected_not_searched():
    """50,000 distinct vertices within 1e-7 of a point, over two node transforms: every
    pair would be 1.25e9 pairs."""
    rng = np.random.default_rng(0)
    pile = 0.1 + rng.uniform(-5e-8, 5e-8, size=(50_001, 3))
    faces = np.arange(len(pile) - len(pile) % 3).reshape(-1, 3)
    pile = np.vstack([pile, [[-0.2, 0.1, 0.1], [0.2, 0.1, 0.1]]])  # the rest of the hair
    # two node transforms, so that the seam stitch looks for near pairs
    runs = np.array([len(pile) // 2, len(pile) - len(pile) // 2])
    tracemalloc.start()
    out = merge_mesh(HairMesh(IDENT, pile, faces, transform_runs=runs), P.merge)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert isinstance(out, Rejected) and out.reason == "invalid_geometry"
    assert "pile" in out.message and str(P.merge.max_cell_vertices) in out.message
    assert peak < 100 * 2**20, peak  # a few arrays of the input's size, not the pairs


def test_exact_copies_of_one_point_collapse_in_one_step():
    pile = np.tile([[0.1, 0.2, 0.3]], (200_000, 1))
    faces = np.arange(len(pile) - len(pile) % 3).reshape(-1, 3)
    out = merge_mesh(HairMesh(IDENT, pile, faces), P.merge)
    assert isinstance(out, Rejected) and "no non-degenerate" in out.message


def test_unit_bookkeeping_is_linear_in_components_times_layers():
    """20,000 small closed components beside one tube of 10,000 rings: a components x
    layers table would hold 2e8 cells; the ragged one holds one slot per layer."""
    s = np.linspace(0.0, 1.0, 10_000)
    pts = np.stack([0.1 * np.sin(6 * s), 0.5 - s, 0.1 * np.cos(6 * s)], axis=1)
    tube = build_mesh(pts, np.full(len(s), 0.002), np.full(len(s), 0.001), [len(s)])
    tet_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 1e-3
    tet_f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    n_tet = 20_000
    offsets = np.arange(n_tet)[:, None, None] * np.array([0.01, 0, 0])
    verts = np.vstack([tube.vertices, (tet_v[None] + offsets).reshape(-1, 3)])
    faces = np.vstack(
        [
            tube.faces,
            (tet_f[None] + 4 * np.arange(n_tet)[:, None, None]).reshape(-1, 3) + len(tube.vertices),
        ]
    )
    comps = split_components(HairMesh(IDENT, verts, faces))
    tracemalloc.start()
    res = analyze_cards(
        comps.vertices, comps.faces, comps.face_component, comps.component_watertight
    )
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert res["card_length"].tolist() == [10_000]
    names = ("valid", *(c.value for c in CARD_CAUSES))
    causes = [names[c] for c in res["cause"]]
    assert causes.count("valid") == 1 and causes.count("too_short") == n_tet
    assert peak < 400 * 2**20, peak


def test_a_node_chain_thousands_deep_does_not_recurse(tmp_path):
    w = GlbWriter()
    depth = 5000
    doc = _hair_doc(w, n_nodes=0)
    doc["nodes"] = [{"name": f"j{i}", "children": [i + 1]} for i in range(depth)]
    doc["nodes"].append({"name": "Hair", "mesh": 0})
    doc["scenes"] = [{"nodes": [0]}]
    out = extract_file(_write(tmp_path, doc, w), "deep.glb", P.extract)
    assert len(out.faces) == 1, out


def test_a_cyclic_node_graph_is_unreadable(tmp_path):
    w = GlbWriter()
    doc = _hair_doc(w)
    doc["nodes"][0]["children"] = [1]
    doc["nodes"].append({"name": "loop", "children": [0]})
    out = extract_file(_write(tmp_path, doc, w), "cycle.glb", P.extract)
    assert isinstance(out, Rejected) and out.reason == "unreadable" and "twice" in out.message


def test_caps_on_nodes_primitive_instances_file_and_json_size(tmp_path):
    small = dataclasses.replace(
        P.extract, max_nodes=50, max_primitives=20, max_file_bytes=10_000, max_json_bytes=5000
    )
    w = GlbWriter()
    many = _write(tmp_path, _hair_doc(w, n_nodes=60), w, "nodes.glb")
    out = extract_file(many, "nodes.glb", small)
    assert out.reason == "unreadable" and "60 nodes" in out.message
    # 30 nodes instancing one mesh: 30 primitive instances, more than 20
    w = GlbWriter()
    inst = _write(tmp_path, _hair_doc(w, n_nodes=30), w, "inst.glb")
    out = extract_file(inst, "inst.glb", small)
    assert out.reason == "unreadable" and "30 mesh primitive instances" in out.message
    big = tmp_path / "big.glb"
    big.write_bytes(b"glTF" + bytes(20_000))
    out = extract_file(big, "big.glb", small)
    assert out.reason == "unreadable" and "file-size cap" in out.message
    w = GlbWriter()
    doc = _hair_doc(w)
    doc["asset"]["pad"] = "x" * 6000
    out = extract_file(_write(tmp_path, doc, w, "json.glb"), "json.glb", small)
    assert out.reason == "unreadable" and "too large" in out.message


def test_vertex_and_face_caps_are_checked_before_reading(tmp_path):
    """Counts far beyond the bytes present are refused from the JSON alone."""
    for field, accessor in (("vertices", 0), ("triangles", 1)):
        w = GlbWriter()
        doc = _hair_doc(w)
        w.accessors[accessor]["count"] = 10**12
        out = extract_file(_write(tmp_path, doc, w, "claim.glb"), "claim.glb", P.extract)
        assert isinstance(out, Rejected) and out.reason == "invalid_geometry", out
        assert f"hair {field} exceed the cap" in out.message
