"""The official CHARM data format: export read back by the official parsing rules, import,
the round trip, and the official train list fixing the split."""

from __future__ import annotations

import json

import numpy as np
import pytest

from animehair.charm_format import HAIR_JSON, HAIR_PLY, import_charm, read_hair_json
from animehair.cli import main
from model.charm_ply import read_cloud
from pipeline.dataset.readers import find_cloud, iter_hairstyles
from pipeline.run.layout import default_clouds
from stages.shards import holds_listed_id
from tests.conftest import small_params


def parse_json(path):
    """The official ``HairDataset.parse_json`` as the reference fixture states it: each
    strand root first, strands sorted by atan2(mean x, mean z), then one row per point
    with a split row (-2) between strands."""
    strands = [np.asarray(s["seq"], dtype=np.float32) for s in json.loads(path.read_text())]
    assert all(s["shape"] == "square" for s in json.loads(path.read_text()))
    order = sorted(range(len(strands)), key=lambda i: np.arctan2(*strands[i][:, [0, 2]].mean(0)))
    rows = []
    for n, i in enumerate(order):
        if n:
            rows.append(np.full(5, -2.0, np.float32))
        rows.extend(strands[i])
    return np.array(rows)


@pytest.fixture(scope="module")
def exported(built, tmp_path_factory):
    out = tmp_path_factory.mktemp("charm")
    assert main(["export", "--format", "charm", str(built), str(out)]) == 0
    return out


def test_export_is_read_by_the_official_rules(built, exported):
    lists = {
        s: json.loads((exported / f"{s}_list.json").read_text()) for s in ("train", "val", "test")
    }
    truths = list(iter_hairstyles(built))
    assert sorted(sum(lists.values(), [])) == sorted(h.ident.hairstyle_id for h in truths)
    for h in truths:
        assert h.ident.hairstyle_id in lists[h.split]
        rows = parse_json(exported / h.ident.hairstyle_id / HAIR_JSON)
        # the shards' card order is the official one, root first: the same rows
        want, ends = [], np.cumsum(h.card_length)
        values = np.column_stack([h.points, h.width, h.thickness]).astype(np.float32)
        for n, card in enumerate(np.split(values, ends[:-1])):
            if n:
                want.append(np.full(5, -2.0, np.float32))
            want.extend(card)
        np.testing.assert_array_equal(rows, np.array(want))
        # the official dataset doubles the cloud's coordinates
        cloud = read_cloud(exported / h.ident.hairstyle_id / HAIR_PLY, n_points=10**6)[0].numpy()
        ours = find_cloud(default_clouds(built), h.ident.hairstyle_id)
        np.testing.assert_allclose(cloud[:, :3], 2 * ours[:, :3], atol=1e-6)


def test_round_trip_keeps_every_control_point(built, exported, tmp_path):
    params = small_params()
    back = tmp_path / "back"
    metrics = import_charm(exported, back, params)
    assert metrics["accepted"] == len(list(iter_hairstyles(built)))
    ours = {h.ident.hairstyle_id: h for h in iter_hairstyles(built)}
    got = list(iter_hairstyles(back))
    assert len(got) == len(ours)
    for g in got:
        h = ours[g.ident.source.split("/")[0]]
        np.testing.assert_array_equal(g.card_length, h.card_length)
        for a, b in ((g.points, h.points), (g.width, h.width), (g.thickness, h.thickness)):
            np.testing.assert_allclose(a, b, atol=1e-6, rtol=0)


def test_import_rejects_what_is_no_hair_json_and_goes_on(tmp_path):
    good = [{"shape": "square", "seq": [[0.0, 0.4, 0.1, 0.02, 0.01], [0.0, 0.3, 0.12, 0.02, 0.01]]}]
    for name, body in {
        "a": json.dumps(good),
        "b": "{",
        "c": json.dumps([{"seq": [[1, 2]]}]),
    }.items():
        (tmp_path / "in" / name).mkdir(parents=True)
        (tmp_path / "in" / name / HAIR_JSON).write_text(body)
    params = small_params()
    import_charm(tmp_path / "in", tmp_path / "out", params)
    import schemas

    rows = schemas.read_table(
        tmp_path / "out" / "report.parquet", schemas.REPORT_SCHEMA
    ).to_pylist()
    status = {r["source"]: (r["status"], r["reason"]) for r in rows}
    assert status == {
        "a/hair.json": ("accepted", None),
        "b/hair.json": ("rejected", "unreadable"),
        "c/hair.json": ("rejected", "unreadable"),
    }
    with pytest.raises(ValueError, match="strand 0"):
        read_hair_json(json.dumps([{"seq": [[1, 2]]}]).encode(), "c")


def test_the_official_train_list_fixes_the_split(tmp_path):
    seqs = {}
    rng = np.random.default_rng(0)
    for d, i in [
        ("0", "111"),
        ("0", "222"),
        ("1", "333"),
        ("1", "444"),
        ("2", "555"),
        ("2", "666"),
    ]:
        pts = np.column_stack(
            [
                rng.uniform(-0.3, 0.3, 4),
                np.linspace(0.4, 0.1, 4),
                rng.uniform(-0.3, 0.3, 4),
                np.full(4, 0.02),
                np.full(4, 0.01),
            ]
        )
        folder = tmp_path / "in" / d / i
        folder.mkdir(parents=True)
        (folder / HAIR_JSON).write_text(json.dumps([{"shape": "square", "seq": pts.tolist()}]))
        seqs[f"{d}/{i}"] = pts
    listed = ["0/111", "1/333", "2/555", "2/666"]
    (tmp_path / "train_list.json").write_text(json.dumps(listed))
    params = small_params().replace(
        shards={"train_list": str(tmp_path / "train_list.json"), "test_size": 1, "val_size": 1}
    )
    import_charm(tmp_path / "in", tmp_path / "out", params)
    split = {h.ident.source.rsplit("/", 1)[0]: h.split for h in iter_hairstyles(tmp_path / "out")}
    assert all(split[i] == "train" for i in listed)
    assert sorted(split[i] for i in ("0/222", "1/444")) == ["test", "val"]
    assert holds_listed_id("vroid/3/123.vrm", {"3/123"})
    assert not holds_listed_id("vroid/3/1234.vrm", {"3/123"})
