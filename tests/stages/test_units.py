"""Ring walk and card validation on constructed cards, the real files, and an oracle."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from pipeline.dataset.records import HairMesh, Identity
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.rings import analyze_cards, ring_layers, ring_measures
from pipeline.run.params import default_params
from schemas import CARD_CAUSES
from stages.extract import extract_file
from stages.merge import merge_mesh, merge_vertices
from stages.split import split_components
from stages.units import find_units
from tests.conftest import REAL_FILES

IDENT = Identity("h0", "x", "0" * 64, np.zeros(3), 1.0, "hair")


def _card(n=10, k=4, apex=(False, False), offset=0.0):
    s = np.linspace(0, 1, n)
    pts = np.stack([0.05 * np.sin(2 * s) + offset, -0.3 * s, 0.05 * np.cos(2 * s)], 1)
    w = np.full(n, 0.02)
    t = np.full(n, 0.006)
    if apex[0]:
        w[0] = t[0] = 0
    if apex[1]:
        w[-1] = t[-1] = 0
    mesh = build_mesh(pts, w, t, np.array([n]), card_k=np.array([k]), apex_side=np.array([1]))
    return mesh.vertices, mesh.faces


def _analyze(vertices, faces):
    v, f = merge_vertices(vertices, faces)
    comps = split_components(HairMesh(IDENT, v, f))
    return comps, analyze_cards(
        comps.vertices, comps.faces, comps.face_component, comps.component_watertight
    )


def _cause_names(res):
    names = ("valid", *(c.value for c in CARD_CAUSES))
    return [names[int(x)] for x in res["cause"]]


@pytest.mark.parametrize("k", [3, 4])
@pytest.mark.parametrize("apex", [(False, False), (False, True), (True, True)])
def test_valid_cards(k, apex):
    _, res = _analyze(*_card(12, k, apex))
    assert _cause_names(res) == ["valid"]
    assert res["card_length"].tolist() == [12]
    assert res["card_k"].tolist() == [k]


def test_defects_get_their_cause():
    v, f = _card(12)
    cases = {
        "open": (v, f[:-3]),
        "too_short": _card(2),  # two rings: no interior vertex at all
        "irregular_ring": _card(12, 5, (True, True)),
    }
    # an extra vertex in the middle of a face: a third end region
    tri = f[len(f) // 2]
    v2 = np.vstack([v, v[tri].mean(0)])
    extra = len(v)
    f2 = np.vstack(
        [
            np.delete(f, len(f) // 2, axis=0),
            [[tri[0], tri[1], extra], [tri[1], tri[2], extra], [tri[2], tri[0], extra]],
        ]
    )
    cases["bad_ends"] = (v2, f2)
    for want, (vv, ff) in cases.items():
        _, res = _analyze(vv, ff)
        assert _cause_names(res) == [want], want


def test_rings_of_two_and_one_ring_cards_do_not_raise():
    # one ring closed on both sides by different diagonals: a flat tetrahedron
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.01], [0, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [1, 0, 3], [1, 3, 2]])
    _, res = _analyze(v, f)
    assert _cause_names(res) == ["too_short"]
    # a lone triangle (open) and a zero-area face
    _, res = _analyze(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    assert _cause_names(res) == ["open"]


def test_cards_sharing_a_tip_vertex_are_separate_valid_cards():
    parts = [_card(10, 4, (False, True), offset=dx) for dx in (0.0, 0.03, 0.06)]
    tips = []
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        tips.append(off + len(v) - 1)  # the apex is the last vertex built
        off += len(v)
    v = np.vstack(verts)
    f = np.vstack(faces)
    v[tips] = v[tips[0]]  # all tips at one point: merged into one vertex
    comps, res = _analyze(v, f)
    assert len(comps.component_watertight) == 3
    assert _cause_names(res) == ["valid"] * 3


def test_ring_layers_are_the_hop_counts_of_a_multi_source_walk():
    """Against scipy's unweighted Dijkstra from all sources (the walk it replaced), on
    random sparse graphs with one-way edges (read both ways), isolated vertices and
    vertices no source reaches."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(8)
    for n in (1, 2, 10, 300, 2000):
        for _ in range(5):
            m = int(rng.integers(0, 2 * n + 1))
            src, dst = rng.integers(0, n, m), rng.integers(0, n, m)
            sources = np.unique(rng.integers(0, n, int(rng.integers(1, 4))))
            graph = coo_matrix((np.ones(m), (src, dst)), shape=(n, n)).tocsr()
            dist = dijkstra(graph, directed=False, indices=sources, unweighted=True, min_only=True)
            ref = np.where(np.isfinite(dist), dist, -1).astype(np.int64)
            assert np.array_equal(ring_layers(src, dst, n, sources), ref)


def test_ring_measures_diamond_and_triangle():
    ring = np.array([[[1.0, 0, 0], [0, 0.5, 0], [-1, 0, 0], [0, -0.5, 0]]])
    c, a, b = ring_measures(ring[:, [0, 2, 1, 3]])  # any vertex order
    np.testing.assert_allclose(c, 0, atol=1e-15)
    assert sorted([np.linalg.norm(a), np.linalg.norm(b)]) == [1.0, 2.0]
    tri = np.array([[[1.0, 0, 0], [0, 0.3, 0], [-1, 0, 0]]])
    c, base, height = ring_measures(tri)
    np.testing.assert_allclose(np.linalg.norm(base), 2.0)
    np.testing.assert_allclose(height[0], [0, 0.3, 0], atol=1e-15)


def _oracle_layers(n, edges, sources):
    """Plain BFS with a queue: the layer of every vertex from a set of sources."""
    nbrs = [[] for _ in range(n)]
    for a, b in edges:
        nbrs[a].append(b)
        nbrs[b].append(a)
    layer = [-1] * n
    q = deque()
    for s in sources:
        layer[s] = 0
        q.append(s)
    while q:
        u = q.popleft()
        for w in nbrs[u]:
            if layer[w] < 0:
                layer[w] = layer[u] + 1
                q.append(w)
    return layer


def _oracle_card(verts, faces, watertight, min_rings=3):
    """One component, plain Python: the validity rules one vertex at a time.

    Returns (cause, ring centres from the end the walk starts at).
    """
    nbrs = {}
    for f in faces:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            nbrs.setdefault(a, set()).add(b)
            nbrs.setdefault(b, set()).add(a)
    if not watertight:
        return "open", None
    ends = {v for v, n in nbrs.items() if len(n) != 6}
    if len(ends) == len(nbrs):
        return "too_short", None
    regions, seen = [], set()
    for v in sorted(ends):
        if v in seen:
            continue
        region, queue = set(), deque([v])
        seen.add(v)
        while queue:
            u = queue.popleft()
            region.add(u)
            for w in nbrs[u]:
                if w in ends and w not in seen:
                    seen.add(w)
                    queue.append(w)
        regions.append(region)
    if len(regions) != 2:
        return "bad_ends", None

    def apex_of(region):
        for v in region:
            if nbrs[v] == region - {v}:
                return v
        return None

    first, second = sorted(regions, key=min)
    apex_a, apex_b = apex_of(first), apex_of(second)
    sources = [apex_a] if apex_a is not None else sorted(first)
    layers = _oracle_layers(max(nbrs) + 1, [(a, b) for a in nbrs for b in nbrs[a]], sources)
    by_layer = {}
    for v in nbrs:
        by_layer.setdefault(layers[v], []).append(v)
    top = max(by_layer)
    rings = [by_layer[i] for i in range(top + 1)]
    lo = 1 if apex_a is not None else 0
    hi = top - 1 if apex_b is not None else top
    tail = set(rings[hi]) | (set(rings[top]) if apex_b is not None else set())
    head = set(rings[0]) | (set(rings[1]) if apex_a is not None else set())
    if head != first or tail != second or hi <= lo:
        return "bad_ends", None
    k = len(rings[lo])
    if k not in (3, 4) or any(len(r) != k for r in rings[lo : hi + 1]):
        return "irregular_ring", None
    for i in range(top):
        band = [f for f in faces if {layers[v] for v in f} == {i, i + 1}]
        want = k if (i == 0 and apex_a is not None) or (i == hi and apex_b is not None) else 2 * k
        if len(band) != want:
            return "bad_band", None
    if hi - lo + 1 < min_rings:
        return "too_short", None
    centres = [np.mean([verts[v] for v in r], axis=0) for r in rings]
    return "valid", np.array(centres)


def _assert_walk_equals_oracle(paths) -> None:
    """Every component of each file: the vectorized walk's cause and rings equal the loop
    oracle's."""
    p = default_params()
    names = ("valid", *(c.value for c in CARD_CAUSES))
    for path in paths:
        comps = split_components(merge_mesh(extract_file(path, path.name, p.extract), p.merge))
        res = analyze_cards(
            comps.vertices, comps.faces, comps.face_component, comps.component_watertight
        )
        offsets = np.concatenate([[0], np.cumsum(res["card_length"])])
        valid_seen = 0
        for c in range(len(comps.component_watertight)):
            faces = comps.faces[comps.face_component == c].tolist()
            cause, centres = _oracle_card(
                comps.vertices, faces, bool(comps.component_watertight[c])
            )
            assert names[res["cause"][c]] == cause, (path.name, c)
            if cause == "valid":
                got = res["points"][offsets[valid_seen] : offsets[valid_seen + 1]]
                np.testing.assert_allclose(got, centres, atol=1e-12)
                valid_seen += 1
        assert valid_seen == len(res["card_length"]), path.name


def test_vectorized_walk_equals_the_loop_oracle_on_generated_files(corpus):
    """A clean and a defective (low recall) generated character; runs without ../shared."""
    defective = [
        f
        for f in sorted(corpus.glob("*.vrm"))
        if "low_recall" in f.with_suffix(".truth.json").read_text()
    ][:1]
    assert defective
    _assert_walk_equals_oracle([corpus / "vroid_00001.vrm", *defective])


def test_vectorized_walk_equals_the_loop_oracle_on_real_files(real_vroid):
    _assert_walk_equals_oracle(
        [real_vroid / "hair_HairSample_Male.vrm", real_vroid / "hair_Vita.vrm"]
    )


@pytest.fixture(scope="module")
def real_units(real_vroid):
    p = default_params()
    out = {}
    for name in REAL_FILES:
        mesh = extract_file(real_vroid / name, name, p.extract)
        out[name] = find_units(split_components(merge_mesh(mesh, p.merge)), p.units)
    return out


def test_real_files_match_the_reference_table(real_units):
    vita = real_units["hair_Vita.vrm"].stats
    assert (vita["n_components"], vita["n_cards_valid"], vita["recall"]) == (65, 65, 1.0)
    shino = real_units["hair_Sendagaya_Shino.vrm"].stats
    assert (shino["n_components"], shino["n_watertight"], shino["n_cards_valid"]) == (48, 47, 47)
    assert shino["n_cards_open"] == 1
    assert shino["recall"] == pytest.approx(0.973, abs=0.002)
    male = real_units["hair_HairSample_Male.vrm"].stats
    assert (male["n_components"], male["n_watertight"]) == (114, 67)
    assert 60 <= male["n_cards_valid"] <= 67
    assert 0.6 < male["recall"] < 0.75
    avatar = real_units["hair_AvatarSample_C.vrm"].stats
    assert (avatar["n_components"], avatar["n_watertight"], avatar["n_cards_valid"]) == (118, 0, 0)
    assert avatar["recall"] == 0.0


def test_non_manifold_edge_is_not_a_card():
    """Two tubes glued along one edge: that edge has four faces, the component is no
    card, and it is counted as two closed cards fused, not as an open strip."""
    v1, f1 = _card(8)
    v2, f2 = _card(8, offset=0.001)
    v2[0], v2[1] = v1[0], v1[1]  # share the first ring's first edge
    comps, res = _analyze(np.vstack([v1, v2]), np.vstack([f1, f2 + len(v1)]))
    assert len(res["cause"]) == 1 and _cause_names(res) == ["fused"]
