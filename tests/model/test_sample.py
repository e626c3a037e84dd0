"""Sampling: cache equivalence, each inference rule on a constructed case, the CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import trimesh

from model.config import tiny
from model.network import HairTransformer
from model.sample import SampleConfig, generate
from model.tokenizer import TokenizerConfig, discretize

TOK = TokenizerConfig()


@pytest.mark.parametrize("option", [{}, {"local_neighbours": 8}, {"root_pointer": True}])
def test_cached_equals_uncached_at_temperature_zero(option):
    torch.manual_seed(0)
    model_cfg = dataclasses.replace(tiny().model, **option)
    model = HairTransformer(model_cfg).eval()
    cloud = torch.randn(2, 64, 6)
    cfg = SampleConfig(temperature=0.0, max_tokens=40, root_check=False)
    a = generate(model, cloud, cfg)
    b = generate(model, cloud, dataclasses.replace(cfg, use_cache=False))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.card_length, y.card_length)
        np.testing.assert_array_equal(x.points, y.points)


def test_root_pointer_keeps_every_root_near_the_cloud_point_it_picks():
    torch.manual_seed(0)
    model = HairTransformer(dataclasses.replace(tiny().model, root_pointer=True)).eval()
    cloud = torch.rand(2, 64, 6) * 0.6 - 0.3
    # an MOS after every point: each point starts a card
    cfg = SampleConfig(temperature=0.0, max_tokens=60, mos_threshold=0.0, eos_threshold=1.0)
    # the widest level of x, y and z: a level's centre is within half of it of any value
    step = max(
        float(np.max(np.diff(pw.edges) / np.array(pw.levels)))
        for pw in (TOK.attribute(a) for a in "xyz")
    )
    for pointer, near in ((True, True), (False, False)):
        out = generate(model, cloud, dataclasses.replace(cfg, root_pointer=pointer))
        for g, c in zip(out, cloud, strict=True):
            assert len(g.card_length) > 20 and (g.card_length == 1).all()
            # the largest per-axis offset from each root to its nearest cloud point
            box = np.abs(g.points[:, None] - c[None, :, :3].numpy()).max(-1).min(-1)
            assert (box <= cfg.root_window + step / 2).all() == near, box.max()


class Scripted(HairTransformer):
    """The real decoding interface with scripted heads: f carries the step number."""

    def __init__(self, *, path, mos_at=(), eos_from=None):
        super().__init__(tiny().model)
        self.path, self.mos_at, self.eos_from = path, set(mos_at), eos_from

    def start(self, cloud, *, use_cache=True, capacity=None):
        self.t = 0
        return torch.zeros(cloud.shape[0], 1), {}

    def step(self, state, kind, levels):
        self.t += 1
        return torch.full((kind.shape[0], 1), float(self.t))

    def stop_logits(self, f):
        mos = torch.tensor([9.0 if int(v) in self.mos_at else -9.0 for v in f[:, 0]])
        on = self.eos_from is not None and int(f[0, 0]) >= self.eos_from
        return mos, torch.full((f.shape[0],), 9.0 if on else -9.0)

    def position_logits(self, f):
        xyz = self.path(int(f[0, 0]))
        out = []
        for axis, name in enumerate("xyz"):
            pw = TOK.attribute(name)
            lg = torch.full((f.shape[0], pw.n_levels), -20.0)
            lg[:, int(discretize(np.array([xyz[axis]]), edges=pw.edges, levels=pw.levels)[0])] = 5.0
            if len(xyz) > 3:  # a second choice for root verification
                lg[
                    :,
                    int(discretize(np.array([xyz[3 + axis]]), edges=pw.edges, levels=pw.levels)[0]),
                ] = 4.0
            out.append(lg)
        return out

    def width_logits(self, f, levels):
        lg = torch.full((f.shape[0], 128), -20.0)
        lg[:, 10] = 5.0
        return lg

    def thickness_logits(self, f, levels):
        return self.width_logits(f, levels)


def _line(t):
    return (0.0, 0.3 - 0.004 * (t % 1000), 0.0)


CLOUD = torch.zeros(1, 16, 6)
POINTS = [np.array([[0.0, 0.3, 0.0]])]
BASE = SampleConfig(temperature=0.0, max_tokens=60, root_check=False, spline_stop=False)


def _run(model, cfg, points=POINTS):
    return generate(model, CLOUD, cfg, input_points=points)[0]


def test_mos_rule():
    model = Scripted(path=_line, mos_at={5, 12})
    assert _run(model, BASE).card_length.tolist()[:2] == [5, 6]
    assert _run(model, dataclasses.replace(BASE, mos=False)).card_length.tolist() == [59]


def test_spline_rule_ends_a_card_at_a_jump():
    def jump(t):
        return (0.0, 0.3 - 0.004 * t, 0.0) if t < 9 else (0.1, 0.3 - 0.004 * t, 0.0)

    model = Scripted(path=jump)
    with_rule = _run(model, dataclasses.replace(BASE, spline_stop=True, max_tokens=20))
    without = _run(model, dataclasses.replace(BASE, max_tokens=20))
    assert with_rule.card_length[0] == 9 and with_rule.events["spline_stop"] >= 1
    assert without.card_length[0] == 19


def test_surface_rule_ends_a_card_where_the_cloud_ends():
    # the cloud: the line's first 10 points; the card goes on down past them
    cloud = [np.array([_line(t) for t in range(1, 11)])]
    rule = dataclasses.replace(BASE, surface_stop=True, max_tokens=30)
    g = _run(Scripted(path=_line), rule, points=cloud)
    # 0.004 per step: points 0-20 lie within 0.04 of the cloud, whose end is point 10
    assert g.card_length[0] == 21 and g.events["surface_stop"] >= 1
    assert (
        _run(
            Scripted(path=_line), dataclasses.replace(rule, surface_stop=False), cloud
        ).card_length[0]
        == 29
    )


def test_eos_waits_until_the_cloud_is_covered():
    cloud = [np.array([_line(t) for t in range(30)])]  # 0.004 apart
    gate = dataclasses.replace(BASE, eos_after_cards=0, eos_coverage=0.9, max_tokens=60)
    g = _run(Scripted(path=_line, eos_from=1), gate, points=cloud)
    # each point covers the cloud points within 0.02 (5 either side): 90% of 30 is
    # covered once point 21 is drawn
    assert g.ended == "eos" and 20 <= g.card_length[0] <= 24, g.card_length
    assert g.events["eos_ignored"] > 0
    plain = dataclasses.replace(gate, eos_coverage=0.0)
    assert _run(Scripted(path=_line, eos_from=1), plain, cloud).card_length.tolist() == [1]


def test_eos_only_after_ten_cards():
    model = Scripted(path=_line, mos_at=set(range(2, 100, 2)), eos_from=1)
    g = _run(model, dataclasses.replace(BASE, max_tokens=200))
    assert len(g.card_length) == 11 and g.events["eos_ignored"] > 0
    g0 = _run(model, dataclasses.replace(BASE, max_tokens=200, eos_after_cards=0))
    assert len(g0.card_length) == 1


def test_root_verification_takes_the_candidate_near_the_cloud():
    far, near = (0.3, -0.3, 0.3), (0.0, 0.3, 0.0)
    model = Scripted(path=lambda t: far + near, mos_at={2})
    fixed = _run(model, dataclasses.replace(BASE, root_check=True, max_tokens=3))
    plain = _run(model, dataclasses.replace(BASE, max_tokens=3))
    assert np.abs(fixed.points[0] - near).max() < 0.01 and fixed.events["root_fixed"] == 1
    assert np.abs(plain.points[0] - far).max() < 0.01


def test_length_normalization():
    model = Scripted(path=_line)
    g = _run(model, dataclasses.replace(BASE, max_tokens=130))
    assert g.card_length[0] == BASE.resample_to and g.events["hard_stop"] == 1
    paper = dataclasses.replace(BASE, max_tokens=130, resample_over=80, resample_to=80)
    assert _run(model, paper).card_length[0] == 80
    raw = _run(model, dataclasses.replace(BASE, max_tokens=130, length_norm=False))
    assert raw.card_length[0] == 129


def test_sample_and_evaluate_cli(built, tmp_path):
    from model import checkpoint
    from pipeline.cli import main

    torch.manual_seed(0)
    ckpt = checkpoint.save(
        tmp_path / "m.safetensors", HairTransformer(tiny().model), tiny(), step=0
    )
    import pyarrow.parquet as pq

    hid = pq.read_table(
        next((built / "shards").glob("*.parquet")), columns=["hairstyle_id"]
    ).column(0)[0]
    out = tmp_path / "s.glb"
    assert (
        main(
            [
                "sample",
                "--checkpoint",
                str(ckpt),
                "--shards",
                str(built / "shards"),
                "--id",
                str(hid),
                "--out",
                str(out),
                "--max-tokens",
                "40",
                "--temperature",
                "0",
            ]
        )
        == 0
    )
    scene = trimesh.load(out, force="scene")
    assert len(scene.geometry) >= 1
    assert out.with_suffix(".parquet").exists()
    ev = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                "--checkpoint",
                str(ckpt),
                "--shards",
                str(built / "shards"),
                "--out",
                str(ev),
                "--max-hairstyles",
                "1",
                "--max-tokens",
                "30",
            ]
        )
        == 0
    )
    metrics = json.loads((ev / "metrics.json").read_text())
    assert metrics["hairstyles"] == 1
    # the baselines and the representation's floor, scored on the same hairstyle
    for method in ("random_train", "retrieval", "floor"):
        assert metrics[method]["chamfer"]["median"] > 0, method
    assert metrics["floor"]["chamfer"]["median"] < metrics["random_train"]["chamfer"]["median"]
    assert set(metrics["model_beats"]) == {"random_train", "retrieval"}
    assert (ev / "per_hairstyle.parquet").exists()
