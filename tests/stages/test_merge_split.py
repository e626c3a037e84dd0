"""Merge welds UV seams the way pymeshlab does; split separates cards by edges."""

from __future__ import annotations

import numpy as np

from pipeline.run.params import default_params
from stages.extract import extract_file
from stages.merge import clean_faces, merge_vertices, merge_vertices_pymeshlab
from stages.split import face_components


def test_seams_weld_and_match_pymeshlab(corpus):
    p = default_params()
    for name in ("vroid_00001.vrm", "vroid_00002.vrm"):
        mesh = extract_file(corpus / name, name, p.extract)
        v, f = merge_vertices(mesh.vertices, mesh.faces, tolerance=p.merge.tolerance)
        v2, f2 = merge_vertices_pymeshlab(mesh.vertices, mesh.faces, tolerance=p.merge.tolerance)
        assert len(v) < len(mesh.vertices)  # the seam copies are gone
        assert (len(v), len(f)) == (len(v2), len(f2))
        comp, watertight = face_components(f, len(v))
        assert watertight.all()


def test_clean_faces_drops_degenerate_and_duplicates():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0.0]])
    f = np.array([[0, 1, 2], [2, 1, 0], [0, 0, 1], [0, 1, 3]])  # dup, repeated index, zero area
    assert clean_faces(v, f, min_area=0.0).tolist() == [[0, 1, 2]]


def _components_oracle(faces):
    """Union-find over faces sharing an edge, one edge at a time."""
    parent = list(range(len(faces)))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    owner = {}
    for i, f in enumerate(faces):
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            e = (min(a, b), max(a, b))
            if e in owner:
                parent[find(i)] = find(owner[e])
            else:
                owner[e] = i
    return [find(i) for i in range(len(faces))]


def test_components_equal_union_find_oracle(corpus):
    p = default_params()
    mesh = extract_file(corpus / "vroid_00003.vrm", "x", p.extract)
    v, f = merge_vertices(mesh.vertices, mesh.faces, tolerance=p.merge.tolerance)
    comp, _ = face_components(f, len(v))
    oracle = np.array(_components_oracle(f.tolist()))
    # same partition: a bijection between labels
    pairs = set(zip(comp.tolist(), oracle.tolist(), strict=True))
    assert len(pairs) == len(set(comp.tolist())) == len(set(oracle.tolist()))


def test_cards_meeting_at_a_vertex_are_split():
    # two triangles fans sharing only vertex 0
    f = np.array([[0, 1, 2], [0, 3, 4]])
    comp, watertight = face_components(f, 5)
    assert comp.tolist() == [0, 1] and not watertight.any()
