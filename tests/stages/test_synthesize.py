"""The embedded corpus: deterministic, labelled, and shaped like VRoid exports."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from animehair.build import render_preview
from pipeline.formats.gltf import load_document
from stages.synthesize import Kind, corpus_plan, synthesize, synthesize_character
from stages.synthesize.strands import MAX_POINTS, MIN_POINTS
from stages.synthesize.styles import STYLES
from stages.synthesize.vrm import BODY_NAME, HAIR_NODE, HAIRBACK_NAME
from tests.conftest import small_params
from tests.truth import card_errors, load_truths, read_shards

#: the pipeline's control points against the truth's (normalized units)
TRUTH_TOL = 1e-5


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_same_seed_same_bytes(tmp_path):
    p = small_params(n=6, seed=3)
    synthesize(tmp_path / "a", p.synthesize)
    synthesize(tmp_path / "b", p.synthesize)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    other = small_params(n=6, seed=4)
    synthesize(tmp_path / "c", other.synthesize)
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_bytes_do_not_depend_on_numpy_transcendentals(monkeypatch):
    # numpy's float64 sin, cos, exp and power give other last bits on an AVX-512 CPU than
    # elsewhere (pipeline.geometry.libm): the corpus, and every DVC hash after it, must not see
    # them. Standing in for the other CPU, a numpy whose results are all a little off;
    # the characters (irregular cards' polygons included) must come out byte for byte.
    p = small_params(n=22, seed=5).synthesize
    plan = corpus_plan(p)  # every kind, irregular cards among the defects
    want = [synthesize_character(i, kind, p) for i, kind in enumerate(plan)]
    assert {t["vrm_version"] for _, t in want} == {"0.x", "1.0"}
    assert {t["skinned"] for _, t in want} == {True, False}
    for name in ("sin", "cos", "tan", "exp", "log", "power", "arcsin", "arccos"):
        orig = getattr(np, name)
        monkeypatch.setattr(np, name, lambda *a, _f=orig, **k: _f(*a, **k) * (1 + 1e-6))
    got = [synthesize_character(i, kind, p) for i, kind in enumerate(plan)]
    for (data, truth), (data2, truth2) in zip(want, got, strict=True):
        assert data == data2 and truth == truth2, truth["file"]


def test_shares_set_the_kinds():
    p = small_params(n=22)
    plan = corpus_plan(p.synthesize)
    assert len(plan) == 22 and plan.count("clean") == 22 - 9
    assert len(set(plan)) == 10


def test_vroid_structure(corpus):
    for truth_path in sorted(corpus.glob("*.truth.json"))[:8]:
        truth = json.loads(truth_path.read_text())
        if truth["kind"] in ("truncated", "random_bytes"):
            continue
        doc = load_document(corpus / truth["file"])
        names = {n.get("name") for n in doc.json["nodes"]}
        assert {BODY_NAME, HAIRBACK_NAME} <= names
        assert (HAIR_NODE in names) == (truth["kind"] != "no_hair")
        ext = "VRM" if truth["vrm_version"] == "0.x" else "VRMC_vrm"
        assert ext in doc.json["extensions"]
        mats = [m["name"] for m in doc.json["materials"]]
        assert any(m.startswith("N00_000_Hair_00_HAIR_0") for m in mats) == (
            truth["kind"] != "no_hair"
        )


def test_hairstyles_look_like_vroid_hair(corpus):
    for truth_path in sorted(corpus.glob("*.truth.json")):
        truth = json.loads(truth_path.read_text())
        if truth["kind"] != "clean":
            continue
        cards = truth["cards"]
        assert 25 <= len(cards) <= 160
        lengths = [len(c["points"]) for c in cards]
        assert min(lengths) >= MIN_POINTS and max(lengths) <= MAX_POINTS
        assert truth["style"] in STYLES
        assert {c["shape"] for c in cards} <= {"diamond", "triangle"}
        assert truth["recall"] == 1.0


def test_preview_renders(corpus, tmp_path):
    names = [
        json.loads(p.read_text())["file"]
        for p in sorted(corpus.glob("*.truth.json"))
        if json.loads(p.read_text())["kind"] == Kind.CLEAN
    ][:2]
    out = render_preview(corpus, names, tmp_path / "preview.png", small_params())
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_stage_skips_when_input_is_real_data(tmp_path):
    from pipeline.run.params import default_params
    from stages.synthesize import main

    p = default_params().replace(
        input={"dir": str(tmp_path / "real")}, synthesize={"out": str(tmp_path / "c")}
    )
    main(p)
    assert (tmp_path / "c" / "SKIPPED").exists() and not list((tmp_path / "c").glob("*.vrm"))


@pytest.mark.parametrize("style", STYLES)
def test_every_style_is_found_exactly_by_the_data_path(style, tmp_path):
    """Two clean characters of one style (and each bang variant across the styles):
    the data path finds exactly the truth's cards, points, widths and shapes."""
    from animehair.build import build

    p = small_params(n=2, seed=STYLES.index(style))
    only = {f"style_{s}": float(s == style) for s in STYLES}
    zero = {f"share_{k}": 0.0 for k in Kind if k != Kind.CLEAN}
    p = p.replace(synthesize={**only, **zero}, shards={"test_size": 0, "val_size": 0})
    synthesize(tmp_path / "c", p.synthesize)
    truths = load_truths(tmp_path / "c")
    assert {t["style"] for t in truths.values()} == {style}
    build(tmp_path / "c", tmp_path / "b", p, pointclouds=False)
    shards = read_shards(tmp_path / "b")
    assert sorted(shards) == sorted(s for s, t in truths.items() if t["status"] == "accepted")
    assert shards, "no character of the style was accepted"
    for src, h in shards.items():
        err = card_errors(h, truths[src])
        assert max(err["position"], err["width"], err["thickness"]) < TRUTH_TOL, (src, err)
        assert err["shapes_match"] and err["apex_match"], (src, err)
