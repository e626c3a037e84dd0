"""Provenance and license terms, carried into the report and the shards; the license gate."""

from __future__ import annotations

import pytest

import schemas
from animehair.build import build
from pipeline.formats.provenance import license_refusal, read_provenance
from stages.extract import extract_file
from stages.synthesize.terms import VRM0_LICENSES, VRM1_COMMERCIAL, VRM1_MODIFICATION
from tests.conftest import REAL_FILES
from tests.truth import load_truths, read_shards

UNREADABLE_KINDS = ("truncated", "random_bytes")


@pytest.mark.parametrize("name", sorted(VRM0_LICENSES))
@pytest.mark.parametrize("commercial", ["Allow", "Disallow"])
def test_vrm0_meta(name, commercial):
    redist, modify, credit, url = VRM0_LICENSES[name]
    meta = {
        "title": "T",
        "author": "A",
        "licenseName": name,
        "commercialUssageName": commercial,
        "otherLicenseUrl": url if name == "Other" else "undefined",
    }
    prov = read_provenance({"asset": {"generator": "g"}, "extensions": {"VRM": {"meta": meta}}})
    assert (prov.title, prov.authors, prov.license, prov.generator) == ("T", "A", name, "g")
    assert prov.allow_redistribution is redist and prov.allow_modification is modify
    assert prov.credit_required is credit and prov.license_url == url
    assert prov.allow_commercial is (False if "_NC" in name else commercial == "Allow")


@pytest.mark.parametrize("redist", [True, False])
@pytest.mark.parametrize("modification", sorted(VRM1_MODIFICATION))
@pytest.mark.parametrize("commercial", sorted(VRM1_COMMERCIAL))
@pytest.mark.parametrize("credit", ["required", "unnecessary"])
def test_vrm1_meta(redist, modification, commercial, credit):
    meta = {
        "name": "T",
        "authors": ["A", "B"],
        "licenseUrl": "https://vrm.dev/licenses/1.0/",
        "allowRedistribution": redist,
        "modification": modification,
        "commercialUsage": commercial,
        "creditNotation": credit,
    }
    prov = read_provenance({"asset": {}, "extensions": {"VRMC_vrm": {"meta": meta}}})
    assert (prov.title, prov.authors, prov.license) == ("T", "A; B", "VRM Public License 1.0")
    assert prov.allow_redistribution is redist
    assert prov.allow_modification is VRM1_MODIFICATION[modification]
    assert prov.allow_commercial is VRM1_COMMERCIAL[commercial]
    assert prov.credit_required is (credit == "required")


def test_plain_gltf_and_junk_meta():
    prov = read_provenance({"asset": {"generator": "Blender", "copyright": "Someone"}})
    assert (prov.generator, prov.authors, prov.license, prov.allow_redistribution) == (
        "Blender",
        "Someone",
        None,
        None,
    )
    junk = read_provenance({"asset": 3, "extensions": {"VRM": {"meta": {"licenseName": {}}}}})
    assert junk.license is None and junk.allow_redistribution is None


def test_the_gate_fails_unknown_and_forbidden_terms():
    meta = {"licenseName": "Other", "commercialUssageName": "Allow"}
    prov = read_provenance({"asset": {}, "extensions": {"VRM": {"meta": meta}}})
    assert license_refusal(prov, ()) is None
    assert "redistribution not stated" in license_refusal(prov, ("redistribution",))
    assert license_refusal(prov, ("commercial",)) is None


def test_report_and_shards_carry_the_terms(corpus, built):
    truths = load_truths(corpus)
    rows = schemas.read_table(built / "report.parquet", schemas.REPORT_SCHEMA).to_pylist()
    readable = 0
    for row in rows:
        truth = truths[row["source"]]
        if truth["kind"] in UNREADABLE_KINDS:
            assert row["license"] is None
            continue
        readable += 1
        for key, value in truth["terms"].items():
            assert row[key] == value, (row["source"], key)
    assert readable >= 15
    for source, h in read_shards(built).items():
        assert h.ident.prov.row() == {
            k: truths[source]["terms"][k] for k in schemas.PROVENANCE_NAMES
        }


def test_real_files_are_redistribution_prohibited(real_vroid):
    from pipeline.run.params import default_params

    for name in REAL_FILES:
        out = extract_file(real_vroid / name, name, default_params().extract)
        prov = out.ident.prov
        assert prov.license == "Redistribution_Prohibited" and prov.allow_redistribution is False
        assert prov.title is None and prov.generator.startswith("saturday06_blender_vrm")
        refused = extract_file(
            real_vroid / name, name, default_params().extract, require=("redistribution",)
        )
        assert refused.reason == "license" and "not allowed" in refused.message


def test_the_gate_rejects_exactly_the_files_that_do_not_grant_it(corpus, params, tmp_path):
    strict = params.replace(license={"require": ["redistribution"]})
    build(corpus, tmp_path / "out", strict, pointclouds=False)
    truths = load_truths(corpus)
    rows = schemas.read_table(tmp_path / "out" / "report.parquet", schemas.REPORT_SCHEMA)
    by_source = {r["source"]: r for r in rows.to_pylist()}
    refused = {s for s, r in by_source.items() if r["reason"] == "license"}
    want = {
        s
        for s, t in truths.items()
        if t["kind"] not in UNREADABLE_KINDS and t["terms"]["allow_redistribution"] is not True
    }
    assert refused == want and refused and len(refused) < len(truths)
    for s in refused:  # the report keeps the terms, so a user sees what was dropped
        assert by_source[s]["stage"] == "extract" and by_source[s]["license"] is not None
    assert all(h.ident.prov.allow_redistribution for h in read_shards(tmp_path / "out").values())
