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


def _designs(**scales):
    """40 clean characters under params.yaml's grammar with ``scales``."""
    import dataclasses

    from stages.synthesize import design_character

    p = dataclasses.replace(small_params(n=40, seed=9).synthesize, **scales)
    rngs = (np.random.default_rng([p.seed, i]) for i in range(40))
    return [design_character(rng, i, Kind.CLEAN, p) for i, rng in enumerate(rngs)]


def _turning(d):
    seg = np.diff(d.points, axis=0)
    length = np.linalg.norm(seg, axis=1)
    u = seg / length[:, None]
    return np.arccos(np.clip((u[:-1] * u[1:]).sum(1), -1, 1)).sum() / length.sum()


#: per card (metres): the quantity each scale must move
PER_CARD = {
    "arc": lambda d: np.linalg.norm(np.diff(d.points, axis=0), axis=1).sum(),
    "turning": _turning,
    "points": lambda d: len(d.points),
    "root_y": lambda d: d.points[0, 1],
}
#: per character
PER_CHAR = {
    "cards": lambda c: len(c.cards),
    "x_extent": lambda c: np.ptp(np.concatenate([d.points[:, 0] for d in c.cards])),
}


def _median(chars, what):
    if what in PER_CHAR:
        return float(np.median([PER_CHAR[what](c) for c in chars]))
    return float(np.median([PER_CARD[what](d) for c in chars for d in c.cards]))


@pytest.mark.parametrize(
    ("scale", "value", "what", "bound"),
    [
        ("length_scale", 1.4, "arc", 1.08),  # the part on the scalp stays
        ("curl_scale", 1.6, "turning", 1.02),  # droop and take-off bend cards too
        ("spacing_scale", 1.3, "points", 0.85),
        ("cards_scale", 1.3, "cards", 1.15),
        ("head_scale", 1.15, "x_extent", 1.05),
    ],
)
def test_a_grammar_scale_moves_what_it_names(scale, value, what, bound):
    """Each ``synthesize.*_scale`` (the fit of ``benchmarks.realism --folds`` moves them)
    moves its own quantity the way its name says: the median's ratio passes ``bound``
    (above a bound over 1, below one under 1)."""
    base = _median(_designs(**{scale: 1.0}), what)
    scaled = _median(_designs(**{scale: value}), what)
    ratio = scaled / base
    assert ratio > bound if bound > 1 else ratio < bound, (base, scaled)


def test_the_width_and_crown_scales():
    base = _designs(width_scale=1.0, crown_scale=1.0)
    # the same draws: only the widths change, by the factor exactly
    for a, b in zip(base, _designs(width_scale=1.2, crown_scale=1.0), strict=True):
        assert [len(d.points) for d in a.cards] == [len(d.points) for d in b.cards]
        for da, db in zip(a.cards, b.cards, strict=True):
            np.testing.assert_array_equal(da.points, db.points)
            np.testing.assert_allclose(db.width, 1.2 * da.width, rtol=1e-12)
    # roots further down the crown
    lower = _designs(width_scale=1.0, crown_scale=1.5)
    assert _median(lower, "root_y") < _median(base, "root_y") - 0.005


def test_a_scale_out_of_range_is_refused(tmp_path):
    from pipeline.run.errors import UserError
    from pipeline.run.params import load_params

    (tmp_path / "params.yaml").write_text("synthesize:\n  curl_scale: 0\n")
    with pytest.raises(UserError, match=r"synthesize.curl_scale.*a scale in \(0, 10\]"):
        load_params(tmp_path / "params.yaml")


def test_a_lean_moves_hair_back_by_what_it_falls():
    """``Strand.lean``: below the hair line the card drifts back (-z) ``lean`` metres per
    metre it falls; on the scalp, and across, it moves nothing."""
    import dataclasses

    from stages.synthesize.strands import Head, Strand, centreline

    head = Head(np.zeros(3), 0.1, 1.0)
    st = Strand(theta0=0.3, phi0=np.pi / 2, length=0.6, theta_exit=1.7, fall=0.2)
    plain, leaning = centreline(head, st), centreline(head, dataclasses.replace(st, lean=0.4))
    np.testing.assert_array_equal(plain[:, :2], leaning[:, :2])
    # the arc on the scalp: its radius times the polar angle it runs, 0.3 to 1.7
    on_scalp = np.linspace(0.0, st.length, len(plain)) <= 0.1 * (1.7 - 0.3)
    drift = leaning[:, 2] - plain[:, 2]
    np.testing.assert_array_equal(drift[on_scalp], 0.0)
    y_exit = plain[on_scalp, 1][-1]
    assert np.all(np.diff(plain[~on_scalp, 1]) < 0)  # it falls all the way
    np.testing.assert_allclose(drift[~on_scalp], -0.4 * (y_exit - plain[~on_scalp, 1]))
