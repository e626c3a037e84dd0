"""The build benchmark's distinct real copies: the same cards as the original, no duplicate."""

from __future__ import annotations

import schemas
from animehair.build import build
from benchmarks.common import warped_copy
from pipeline.run.layout import report_path
from tests.conftest import in_process, small_params


def test_warped_copies_keep_every_card_and_are_no_duplicates(real_vroid, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    data = (real_vroid / "hair_Vita.vrm").read_bytes()
    (src / "orig.vrm").write_bytes(data)
    for k in (1, 2):
        copy = warped_copy(data, k)
        assert copy != data
        (src / f"copy{k}.vrm").write_bytes(copy)
    params = in_process(small_params()).replace(gates={"min_recall": 0.0})
    build(src, tmp_path / "out", params, pointclouds=False)
    report = schemas.read_table(report_path(tmp_path / "out"), schemas.REPORT_SCHEMA)
    rows = {r["source"]: r for r in report.to_pylist()}
    assert len(rows) == 3
    assert {r["status"] for r in rows.values()} == {"accepted"}  # none is a duplicate
    cards = {r["n_cards_valid"] for r in rows.values()}
    assert cards == {65}, cards


def test_a_file_without_valid_cards_is_rejected_even_with_the_recall_gate_off(real_vroid, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for name in ("hair_AvatarSample_C.vrm", "hair_Vita.vrm"):  # 0 and 65 valid cards
        (src / name).write_bytes((real_vroid / name).read_bytes())
    params = in_process(small_params()).replace(gates={"min_recall": 0.0})
    build(src, tmp_path / "out", params)  # point clouds on: an empty hairstyle broke them
    report = schemas.read_table(report_path(tmp_path / "out"), schemas.REPORT_SCHEMA)
    rows = {r["source"]: r for r in report.to_pylist()}
    assert rows["hair_Vita.vrm"]["status"] == "accepted"
    bad = rows["hair_AvatarSample_C.vrm"]
    assert (bad["status"], bad["reason"], bad["stage"]) == ("rejected", "low_recall", "gates")
    assert "no valid card" in bad["message"]
