"""Merge welds every UV seam and never joins two cards; split separates cards by edges.

The real files are held against the official CHARM preprocessing's counts
(``../shared/real-vroid/official_counts.json``): its trimesh weld at 1e-8 m, its
watertight components.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import trimesh

from benchmarks.geometry import merge_vertices_pymeshlab
from pipeline.formats.glb import GlbWriter
from pipeline.formats.gltf import load_document, world_matrices
from pipeline.run.io import input_files
from pipeline.run.params import default_params
from stages import extract as ex
from stages.extract import extract_file
from stages.merge import clean_faces, exact_groups, merge_mesh, merge_vertices, seam_pairs
from stages.split import face_components, split_components
from stages.units import find_units

P = default_params()

#: files where the merge has fewer components than the official weld, and why. The
#: official code keeps every face and joins faces only across edges of exactly two faces
#: (trimesh's ``split``); the merge drops faces that the weld makes index-degenerate or
#: repeats of one vertex set, and joins faces across any shared edge. Neither loses a card.
FEWER_COMPONENTS = {
    "hair_Vita.vrm": "246 single faces on three copies of one point: the official weld keeps "
    "each as a component, the merge drops them",
    "hair_Vivi.vrm": "126 such single faces; two open strips joined at an edge of three faces",
    "hair_Sakurada_Fumiriya.vrm": "6 faces on copies of one point",
    "unity/annie0329_staff2.glb": "repeated faces and open pieces joined at edges of three faces",
    "unity/vivetta.glb": "1,288 repeated faces, mostly of zero area",
    "unity/vita_vroid_0_11.glb": "the official weld rounds to 1e-8 m and so joins two tip "
    "points of one card that are distinct in the file: a 2-face sliver at that tip becomes a "
    "component of its own there (not a card); here it stays in its card's tube",
}
#: where the official rounding welds points that are distinct in the file
ROUNDING_DIFFERS = {"unity/vita_vroid_0_11.glb"}


@pytest.fixture(scope="module")
def real_counts(real_vroid):
    """Per file: the project's counts, and the components of its exact weld as the
    official code counts them (every face kept, trimesh's ``split``)."""
    out = {}
    for name in input_files(real_vroid):
        mesh = extract_file(real_vroid / name, name, P.extract)
        stats = find_units(split_components(merge_mesh(mesh, P.merge)), P.units).stats
        first, group = exact_groups(mesh.vertices)
        every_face = trimesh.Trimesh(mesh.vertices[first], group[mesh.faces], process=False)
        out[name] = (stats, len(every_face.split(only_watertight=False)))
    return out


def test_every_shared_file_has_the_official_cards(real_vroid, real_counts):
    official = json.loads((real_vroid / "official_counts.json").read_text())["files"]
    assert set(official) == set(real_counts), "official_counts.json and the folder differ"
    short, fewer, weld = [], [], []
    for name, (stats, official_style) in sorted(real_counts.items()):
        o = official[name]
        valid, comps = stats["n_cards_valid"], stats["n_components"]
        if valid < o["watertight_cards"]:
            short.append(f"{name}: {valid} valid cards, official {o['watertight_cards']}")
        if comps < o["components"] and name not in FEWER_COMPONENTS:
            fewer.append(f"{name}: {comps} components, official {o['components']}")
        # the weld itself is the official one: the same components, counted the same way
        if (official_style == o["components"]) == (name in ROUNDING_DIFFERS):
            weld.append(f"{name}: {official_style} components counted as there, {o['components']}")
    assert not short, short
    assert not fewer, fewer
    assert not weld, weld
    for name in FEWER_COMPONENTS:  # every named exception is still one
        assert real_counts[name][0]["n_components"] < official[name]["components"], name


def test_the_same_hair_in_two_frames_gives_the_same_cards(real_counts):
    """With a skeleton (a frame of 1.7 m) and without (the standard frame)."""
    a = real_counts["hair_AvatarSample_A.vrm"][0]
    b = real_counts["unity/alex1151212_avatarsample_a.glb"][0]
    assert a["n_cards_valid"] == b["n_cards_valid"] == 33
    assert a["n_components"] == b["n_components"] == 74


def test_cards_that_touch_stay_apart(real_counts):
    valid = {n: s["n_cards_valid"] for n, (s, _) in real_counts.items()}
    assert valid["unity/dorislin_cici.glb"] >= 113
    assert valid["unity/annie0329_staff2.glb"] >= 72
    assert valid["unity/ygdelta_mymodel.glb"] >= 90
    assert valid["unity/bedreams_boy.glb"] >= 90
    assert valid["unity/kalinkonta.glb"] == 108
    assert all(s["n_cards_fused"] == 0 for s, _ in real_counts.values())


def _matrix(rng, scale):
    """A random rotation, uniform scale and shift as a glTF column-major matrix."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q * np.sign(np.linalg.det(q)) * scale
    m[:3, 3] = rng.uniform(-0.3, 0.3, size=3)
    return m


def _hair_over_nodes(path, out, seed=0):
    """The file's hair cut in two by a plane, each half in a node of its own transform:
    every seam of the cut is split by float32 noise."""
    doc = load_document(path)
    include, exclude = (
        re.compile(s, re.IGNORECASE) for s in (P.extract.include, P.extract.exclude)
    )
    prims = [
        q for q in ex._primitives(doc, world_matrices(doc)) if ex._is_hair(q, include, exclude)
    ]
    vertices, faces, _ = ex._decode_hair(doc, prims, P.extract)
    side = vertices[faces].mean(axis=1)[:, 0] < np.median(vertices[:, 0]) + 0.0123
    rng = np.random.default_rng(seed)
    w = GlbWriter()
    nodes, meshes = [], []
    for k, (half, scale) in enumerate(((side, 0.01), (~side, 1.7))):
        m = _matrix(rng, scale)
        used, local = np.unique(faces[half], return_inverse=True)
        pts = (vertices[used] - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
        pos = w.add_accessor(pts.astype(np.float32), "VEC3")
        idx = w.add_accessor(local.reshape(-1, 1).astype(np.uint32), "SCALAR")
        meshes.append(
            {"primitives": [{"attributes": {"POSITION": pos}, "indices": idx, "material": 0}]}
        )
        nodes.append({"name": f"Hair{k}", "mesh": k, "matrix": m.T.ravel().tolist()})
    gltf = {
        "asset": {"version": "2.0"},
        "materials": [{"name": "Hair"}],
        "meshes": meshes,
        "nodes": nodes,
        "scenes": [{"nodes": [0, 1]}],
        "scene": 0,
    }
    out.write_bytes(w.finish(gltf))
    return out


def _cards(path, name):
    mesh = extract_file(path, name, P.extract)
    cards = find_units(split_components(merge_mesh(mesh, P.merge)), P.units)
    return mesh, cards


@pytest.mark.parametrize(
    "name",
    [
        "unity/kalinkonta.glb",
        "hair_Vita.vrm",  # a skeleton there, the standard frame here
        "hair_AvatarSample_A.vrm",  # open strips too: every one stitched whole
        "unity/annie0329_vivi.glb",
    ],
)
def test_seams_split_by_node_transforms_are_stitched(real_vroid, tmp_path, name):
    """(Where two cards meet within the float noise of the cut, as at the shared tips of
    dorislin_cici, the stitch cannot tell them apart: docs/experiments.md.)"""
    mesh0, want = _cards(real_vroid / name, name)
    moved = _hair_over_nodes(real_vroid / name, tmp_path / "moved.glb")
    mesh1, got = _cards(moved, "moved.glb")
    first, group = exact_groups(mesh1.vertices)
    cut = len(first) - len(exact_groups(mesh0.vertices)[0])
    assert cut > 100  # the copies along the cut are no longer exact
    for key in ("n_watertight", "n_cards_valid"):
        assert got.stats[key] == want.stats[key], (key, got.stats[key], want.stats[key])
    # open strips may keep a few copies apart where a fan of them meets the cut
    assert got.stats["n_components"] >= want.stats["n_components"]
    assert got.stats["recall"] == pytest.approx(want.stats["recall"], abs=2e-3)
    assert sorted(got.card_length.tolist()) == sorted(want.card_length.tolist())
    # the same rings to float32 noise, in metres: their distances from the rings' mean
    # (the frames may differ by a rotation: a VRM 0.x file faces -z)
    a, b = (c.points / m.ident.norm_scale for c, m in ((want, mesh0), (got, mesh1)))
    ra, rb = (np.sort(np.linalg.norm(x - x.mean(axis=0), axis=1)) for x in (a, b))
    np.testing.assert_allclose(ra, rb, atol=2e-6)


def test_seam_stitch_never_welds_onto_a_closed_card():
    """Two closed tubes whose ends touch within a nanometre, and an open strip lying on
    one of them: the exact weld joins nothing, and the stitch leaves the closed tubes."""
    from pipeline.geometry.cards import build_mesh

    s = np.linspace(0, 1, 12)
    pts = np.stack([0.1 * s, 0.3 - 0.2 * s, 0 * s], axis=1)
    a = build_mesh(pts, np.full(12, 0.02), np.full(12, 0.01), [12])
    b = build_mesh(pts[::-1] * [1, 1, 1] + [0, 0, 1e-9], np.full(12, 0.02), np.full(12, 0.01), [12])
    strip_v = a.vertices[:8] + [0, 0, 1e-9]
    strip_f = np.array([[0, 1, 4], [1, 5, 4]])
    v = np.vstack([a.vertices, b.vertices, strip_v])
    f = np.vstack([a.faces, b.faces + len(a.vertices), strip_f + 2 * len(a.vertices)])
    runs = [len(a.vertices), len(b.vertices) + len(strip_v)]  # tube b and the strip moved
    mv, mf = merge_vertices(v, f, transform_runs=runs, seam_tolerance=1e-6)
    comp, watertight = face_components(mf, len(mv))
    assert len(mv) == len(np.unique(f))  # nothing welded
    assert watertight.sum() == 2 and len(watertight) == 3
    part = np.repeat([0, 1], runs)
    assert len(seam_pairs(v, f, part, 1e-6)) == 0


def test_seam_stitch_closes_a_noisy_seam_and_only_that():
    from pipeline.geometry.cards import build_mesh

    s = np.linspace(0, 1, 20)
    pts = np.stack([0.1 * s, 0.3 - 0.2 * s, 0.05 * s**2], axis=1)
    tube = build_mesh(pts, np.full(20, 0.02), np.full(20, 0.01), [20])
    v, f = tube.vertices, tube.faces
    # the faces of one side get their own copies of the vertices, moved by noise
    side = v[f].mean(axis=1)[:, 0] > np.median(v[:, 0])
    shared = np.unique(f[side])
    copy = np.arange(len(v))
    copy[shared] = len(v) + np.arange(len(shared))
    rng = np.random.default_rng(1)
    v2 = np.vstack([v, v[shared] + rng.uniform(-3e-8, 3e-8, size=(len(shared), 3))])
    f2 = np.where(side[:, None], copy[f], f)
    runs = [len(v), len(shared)]
    mv, mf = merge_vertices(v2, f2, seam_tolerance=1e-6)
    assert not face_components(mf, len(mv))[1].all()  # one transform: exact copies only
    mv, mf = merge_vertices(v2, f2, transform_runs=runs, seam_tolerance=1e-6)
    assert (len(mv), len(mf)) == (len(v), len(f))
    assert face_components(mf, len(mv))[1].all()
    # the same noise within one transform is two distinct points
    mv, mf = merge_vertices(v2, f2, transform_runs=[len(v2)], seam_tolerance=1e-6)
    assert len(mv) == len(np.unique(f2))


def test_synthetic_seams_weld_and_match_pymeshlab(corpus):
    for name in ("vroid_00001.vrm", "vroid_00002.vrm"):
        mesh = extract_file(corpus / name, name, P.extract)
        v, f = merge_vertices(mesh.vertices, mesh.faces)
        v2, f2 = merge_vertices_pymeshlab(mesh.vertices, mesh.faces, tolerance=1e-12)
        assert len(v) < len(mesh.vertices)  # the seam copies are gone
        assert (len(v), len(f)) == (len(v2), len(f2))
        comp, watertight = face_components(f, len(v))
        assert watertight.all()


def test_clean_faces_drops_index_degenerate_and_repeated_faces_only():
    f = np.array([[0, 1, 2], [2, 1, 0], [0, 0, 1], [0, 1, 3], [1, 2, 0]])
    # a face of zero area on distinct vertices stays: it may be a tube's tip
    assert clean_faces(f).tolist() == [[0, 1, 2], [0, 1, 3]]


def test_tiny_faces_at_a_tip_keep_the_tube_closed():
    """hair_AvatarSample_A's tips: points 0.3-1 um apart, faces of 1e-15 m^2."""
    from pipeline.geometry.cards import build_mesh

    s = np.linspace(0, 1, 10)
    pts = np.stack([0 * s, 0.3 - 0.2 * s, 0 * s], axis=1)
    w = np.full(10, 0.02)
    w[-1] = 1e-6
    tube = build_mesh(pts, w, w / 2, [10])
    half = len(tube.vertices) // 2
    runs = [half, len(tube.vertices) - half]
    v, f = merge_vertices(tube.vertices, tube.faces, transform_runs=runs, seam_tolerance=1e-3)
    assert len(f) == len(tube.faces)
    assert face_components(f, len(v))[1].all()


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
    mesh = extract_file(corpus / "vroid_00003.vrm", "x", P.extract)
    v, f = merge_vertices(mesh.vertices, mesh.faces)
    comp, _ = face_components(f, len(v))
    oracle = np.array(_components_oracle(f.tolist()))
    # same partition: a bijection between labels
    pairs = set(zip(comp.tolist(), oracle.tolist(), strict=True))
    assert len(pairs) == len(set(comp.tolist())) == len(set(oracle.tolist()))


def test_components_end_on_repeated_and_degenerate_faces():
    """Faces on the same three vertices share two or three edges: the walk still ends,
    and agrees with the oracle."""
    cases = [
        [[0, 1, 2], [0, 1, 2]],
        [[0, 1, 2], [2, 1, 0], [0, 1, 3]],
        [[0, 1, 2], [0, 2, 1], [1, 2, 3], [3, 4, 5]],
        [[0, 0, 1], [0, 1, 2], [1, 1, 1]],
    ]
    for faces in cases:
        comp, _ = face_components(np.array(faces), 6)
        oracle = np.array(_components_oracle(faces))
        pairs = set(zip(comp.tolist(), oracle.tolist(), strict=True))
        assert len(pairs) == len(set(comp.tolist())) == len(set(oracle.tolist())), faces


def test_cards_meeting_at_a_vertex_are_split():
    # two triangles fans sharing only vertex 0
    f = np.array([[0, 1, 2], [0, 3, 4]])
    comp, watertight = face_components(f, 5)
    assert comp.tolist() == [0, 1] and not watertight.any()
