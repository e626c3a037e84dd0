"""Hair-only files (no body, no skeleton) in the frame of a standard character."""

from __future__ import annotations

import numpy as np
import pytest

from animehair.build import chain
from pipeline.dataset.records import Rejected
from pipeline.formats.gltf import load_document
from pipeline.run.params import default_params
from pipeline.run.runner import SourceFile, apply_chain
from stages.extract import extract_file

P = default_params().extract


def test_hair_only_files_take_a_standard_characters_frame(real_vroid):
    """No body, no skeleton: the hair is placed by its metres, its top centre where a
    VRoid character's is, so its cards keep their real widths (about 0.02 m)."""
    params = default_params()
    for name in ("kalinkonta.glb", "vita_vroid_0_11.glb"):
        path = real_vroid / "unity" / name
        mesh = extract_file(path, name, P)
        assert mesh.ident.norm_source == "standard", name
        assert mesh.ident.norm_scale == pytest.approx(1 / P.hair_only_extent)
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        assert hi[1] == pytest.approx(0.5)
        assert (lo[0] + hi[0]) / 2 == pytest.approx(0.0, abs=1e-9)
        assert (lo[2] + hi[2]) / 2 == pytest.approx(P.hair_only_top_z, abs=1e-9)
        # back to metres: the file's own coordinates
        metres = mesh.vertices / mesh.ident.norm_scale + mesh.ident.norm_center
        doc = load_document(path)
        assert metres.max(0)[1] == pytest.approx(max(a["max"][1] for a in _positions(doc)))
        out = apply_chain(SourceFile(path, name), chain(), params)
        # accepted, or rejected for what its cards are, never as an outlier of the frame
        assert getattr(out, "reason", None) != "outlier_width_thickness", (name, out)
        if not isinstance(out, Rejected):
            width_m = np.median(out.width) / out.ident.norm_scale
            assert 0.01 < width_m < 0.03, (name, width_m)
    assert not isinstance(
        apply_chain(
            SourceFile(real_vroid / "unity" / "kalinkonta.glb", "kalinkonta.glb"), chain(), params
        ),
        Rejected,
    )


def test_no_hair_only_file_is_an_outlier_of_its_frame(real_vroid):
    params = default_params()
    for path in sorted((real_vroid / "unity").glob("*.glb")):
        out = apply_chain(SourceFile(path, path.name), chain(), params)
        assert getattr(out, "reason", None) != "outlier_width_thickness", (path.name, out)


def _positions(doc):
    return [
        doc.json["accessors"][p["attributes"]["POSITION"]]
        for m in doc.json["meshes"]
        for p in m["primitives"]
    ]
