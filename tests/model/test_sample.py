"""Sampling: cache equivalence, each inference rule on a constructed case, the CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import trimesh

from model.config import cpu_tiny
from model.metrics import WORST
from model.network import HairTransformer
from model.sample import (
    SampleConfig,
    card_prefix,
    generate,
    root_candidates,
)
from model.tokenizer import (
    POINT,
    TokenizerConfig,
    build_sequence,
    decode_points,
    discretize,
    encode_points,
)

TOK = TokenizerConfig()


@pytest.mark.parametrize("silhouettes", [0, 16])
def test_cached_equals_uncached_at_temperature_zero(silhouettes):
    torch.manual_seed(0)
    model = HairTransformer(dataclasses.replace(cpu_tiny().model, silhouettes=silhouettes)).eval()
    cloud = torch.randn(2, 64, 6)
    cfg = SampleConfig(temperature=0.0, max_tokens=40, root_check=False)
    a = generate(model, cloud, cfg)
    b = generate(model, cloud, dataclasses.replace(cfg, use_cache=False))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.card_length, y.card_length)
        np.testing.assert_array_equal(x.points, y.points)


class Scripted(HairTransformer):
    """The real decoding interface with scripted heads: f carries the step number."""

    def __init__(self, *, path, mos_at=(), eos_from=None):
        super().__init__(cpu_tiny().model)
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

    def position_logits(self, f, levels=None, axes=(0, 1, 2)):
        xyz = self.path(int(f[0, 0]))
        out = []
        for axis in axes:
            name = "xyz"[axis]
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


def test_a_copy_of_an_earlier_card_ends_at_once_is_dropped_and_the_next_root_is_drawn():
    # every 10 steps the same card of 9 points from the same root: greedy decoding's loop.
    # Each position's second choice lies 0.02 along x: what a drawn root can take instead
    def same_card(t):
        y = 0.3 - 0.004 * (t % 10)
        return (0.0, y, 0.0, 0.02, y, 0.0)

    model = Scripted(path=same_card, mos_at=set(range(9, 400, 10)))
    cfg = dataclasses.replace(BASE, max_tokens=400, copy_points=6, copy_temperature=1.0, seed=3)
    g = _run(model, cfg)
    plain = _run(model, dataclasses.replace(cfg, copy_points=0))
    plain_starts = np.cumsum(plain.card_length) - plain.card_length
    assert plain.events["copy"] == 0 and len(plain.card_length) > 30
    assert len({tuple(p) for p in plain.points[plain_starts]}) == 1
    # with the rule: no two kept cards of 6 points or more open alike
    starts = np.cumsum(g.card_length) - g.card_length
    openings = [
        g.points[s : s + 6].tobytes() for s, n in zip(starts, g.card_length, strict=True) if n >= 6
    ]
    assert len(set(openings)) == len(openings) >= 1
    assert g.events["copy"] >= 5
    # the roots after a copy are drawn: some took the second choice; greedy elsewhere
    assert (np.abs(g.points[starts, 0] - 0.02) < 0.002).any()
    assert (np.abs(plain.points[:, 0]) < 0.002).all()
    assert g.card_length[0] == plain.card_length[0] == 9


def test_length_normalization():
    model = Scripted(path=_line)
    g = _run(model, dataclasses.replace(BASE, max_tokens=130))
    assert g.card_length[0] == BASE.resample_to and g.events["hard_stop"] == 1
    paper = dataclasses.replace(BASE, max_tokens=130, resample_over=80, resample_to=80)
    assert _run(model, paper).card_length[0] == 80
    raw = _run(model, dataclasses.replace(BASE, max_tokens=130, length_norm=False))
    assert raw.card_length[0] == 129


def test_sample_and_evaluate_cli(built, tmp_path):
    from animehair.cli import main
    from model import checkpoint

    torch.manual_seed(0)
    ckpt = checkpoint.save(
        tmp_path / "m.safetensors", HairTransformer(cpu_tiny().model), cpu_tiny(), step=0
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
    assert (ev / "contact_sheet.png").exists() and (ev / "roots.png").exists()


def test_evaluate_draws_the_baselines_from_another_build(built, real_vroid, params, tmp_path):
    """Real hair scored against a generated training split (``--train-shards``): the
    baselines are that build's training hairstyles, the reference the real file's mesh."""
    import pyarrow.parquet as pq

    from animehair.build import build
    from animehair.cli import main
    from model import checkpoint
    from pipeline.dataset.readers import iter_hairstyles
    from tests.conftest import REAL_FILES

    files = tmp_path / "files"  # the four VRM files (not the hair-only ones below them)
    files.mkdir()
    for name in REAL_FILES:
        (files / name).symlink_to(real_vroid / name)
    real = tmp_path / "real"
    build(files, real, params.replace(shards={"test_size": 4, "val_size": 0}))
    tests = [h.ident.source for h in iter_hairstyles(real, split="test")]
    assert tests == ["hair_Vita.vrm"]  # the one of them the recall gate lets through
    torch.manual_seed(0)
    ckpt = checkpoint.save(
        tmp_path / "m.safetensors", HairTransformer(cpu_tiny().model), cpu_tiny(), step=0
    )
    ev = tmp_path / "ev"
    argv = ["evaluate", "--checkpoint", str(ckpt), "--shards", str(real / "shards")]
    argv += ["--train-shards", str(built / "shards"), "--input-dir", str(files)]
    assert main([*argv, "--out", str(ev), "--max-tokens", "30"]) == 0
    train_ids = {h.ident.hairstyle_id for h in iter_hairstyles(built, split="train")}
    row = pq.read_table(ev / "per_hairstyle.parquet").to_pylist()[0]
    assert row["source"] == "hair_Vita.vrm"
    assert {row["random_train_id"], row["retrieval_id"]} <= train_ids
    metrics = json.loads((ev / "metrics.json").read_text())
    assert metrics["reference"] == {"source": 1, "cloud": 0}  # Vita's own mesh
    # an untrained model within 30 tokens fails, and the failure is scored, not dropped
    assert sum(metrics["failures"].values()) == 1 and row["failed"] in metrics["failures"]
    assert metrics["model"]["chamfer"]["median"] == WORST["chamfer"]
    assert [json.loads(x)["hairstyle_id"] for x in (ev / "rows.jsonl").open()] == [
        row["hairstyle_id"]
    ]
    floor, retrieval = (metrics[m]["chamfer"]["median"] for m in ("floor", "retrieval"))
    assert 0 < floor < retrieval  # no generated hairstyle is Vita
    assert (ev / "contact_sheet.png").stat().st_size > 0


def test_root_temperature_draws_the_roots_only():
    torch.manual_seed(0)
    model = HairTransformer(cpu_tiny().model).eval()
    cloud = torch.randn(2, 64, 6)
    greedy = SampleConfig(
        temperature=0.0, max_tokens=60, root_check=False, mos=False, spline_stop=False
    )
    base = generate(model, cloud, greedy)
    # the same temperature for roots: the greedy samples, to the bit
    same = generate(model, cloud, dataclasses.replace(greedy, root_temperature=0.0))
    for a, b in zip(base, same, strict=True):
        np.testing.assert_array_equal(a.points, b.points)
    drawn = [
        generate(model, cloud, dataclasses.replace(greedy, root_temperature=5.0, seed=s))
        for s in (0, 1)
    ]
    # with no MOS and no spline stop every sample is one card, whose root differs between
    # seeds
    roots = [[g.points[0] for g in d] for d in drawn]
    assert any(not np.array_equal(r0, r1) for r0, r1 in zip(*roots, strict=True))
    # every point after the root is the greedy one: teacher-forced through the model, each
    # is the argmax of its position logits
    g = drawn[1][0]
    lv = torch.from_numpy(encode_points(g.points, g.width, g.thickness, TOK))
    with torch.no_grad():
        f, state = model.start(cloud[:1])
        for k in range(len(lv) - 1):
            f = model.step(state, torch.tensor([POINT]), lv[k][None])
            # (each axis given the ones before it, when the decoder cascades)
            best = [int(lg.argmax()) for lg in model.position_logits(f, lv[k + 1][None])]
            assert best == lv[k + 1, :3].tolist(), k


def _hairstyle_sequence(n_cards=12, n_points=6):
    """A constructed hairstyle: straight cards hanging from a ring, as a token sequence."""
    ang = np.linspace(-np.pi, np.pi, n_cards, endpoint=False)
    t = np.linspace(0.0, 0.2, n_points)
    pts = np.concatenate(
        [
            np.stack(
                [np.full_like(t, 0.1 * np.sin(a)), 0.25 - t, np.full_like(t, 0.1 * np.cos(a))], 1
            )
            for a in ang
        ]
    )
    levels = encode_points(pts, np.full(len(pts), 0.02), np.full(len(pts), 0.01), TOK)
    return build_sequence(levels, np.full(n_cards, n_points), TOK), decode_points(levels, TOK)


def test_prefix_cards_are_kept_and_the_model_goes_on_from_them():
    torch.manual_seed(0)
    model = HairTransformer(cpu_tiny().model).eval()
    cloud = torch.randn(1, 64, 6)
    seq, values = _hairstyle_sequence()
    cfg = SampleConfig(temperature=0.0, max_tokens=120)
    assert len(card_prefix(seq, 0)) == 0
    two = generate(model, cloud, cfg, prefix=[card_prefix(seq, 2)])[0]
    # the first two cards are the given ones, to the level; then the model's own
    assert two.card_length[:2].tolist() == [6, 6]
    np.testing.assert_allclose(two.points[:12], values[:12, :3])
    np.testing.assert_allclose(two.width[:12], values[:12, 3])
    assert len(two.card_length) > 2
    free = generate(model, cloud, cfg)[0]
    assert not np.allclose(free.points[:12], values[:12, :3])
    # the whole sequence given: the hairstyle itself, ended by its EOS, no rule fired
    whole = generate(model, cloud, cfg, prefix=[card_prefix(seq, 100)])[0]
    assert whole.ended == "eos" and whole.card_length.tolist() == [6] * 12
    np.testing.assert_allclose(whole.points, values[:, :3])
    assert not any(whole.events.values())


def test_position_cascade_decodes_each_axis_given_the_ones_before():
    torch.manual_seed(0)
    model = HairTransformer(cpu_tiny().model).eval()
    f = torch.randn(2, cpu_tiny().model.d_model)
    a = torch.tensor([[10, 20, 30, 0, 0], [10, 20, 30, 0, 0]])
    b = torch.tensor([[10, 21, 31, 0, 0], [11, 20, 31, 0, 0]])
    with torch.no_grad():
        la, lb = model.position_logits(f, a), model.position_logits(f, b)
    assert torch.equal(la[0], lb[0])  # x depends on f alone
    assert torch.equal(la[1][0], lb[1][0]) and not torch.equal(la[1][1], lb[1][1])  # y on x
    assert not torch.equal(la[2][0], lb[2][0])  # z on y
    # the beam's candidates are ordered by their joint log-probability, all distinct
    with torch.no_grad():
        cands = torch.from_numpy(root_candidates(model, f, 10))
        for i in range(2):
            lv = torch.zeros((10, 5), dtype=torch.long)
            lv[:, :3] = cands[i]
            logp = [lg.log_softmax(-1) for lg in model.position_logits(f[i].expand(10, -1), lv)]
            joint = sum(lp.gather(1, lv[:, j : j + 1])[:, 0] for j, lp in enumerate(logp))
            assert torch.all(joint[:-1] >= joint[1:] - 1e-5)
            assert len({tuple(c) for c in cands[i].tolist()}) == 10


def test_greedy_cascade_takes_each_axis_argmax_given_the_axes_before():
    torch.manual_seed(0)
    model = HairTransformer(cpu_tiny().model).eval()
    cloud = torch.randn(1, 64, 6)
    cfg = SampleConfig(
        temperature=0.0, max_tokens=12, root_check=False, mos=False, spline_stop=False
    )
    g = generate(model, cloud, cfg)[0]
    lv = torch.from_numpy(encode_points(g.points, g.width, g.thickness, TOK))
    with torch.no_grad():
        f, state = model.start(cloud)
        for k in range(len(lv)):
            for axis in range(3):
                (lg,) = model.position_logits(f, lv[k][None], (axis,))
                assert int(lg.argmax()) == int(lv[k, axis]), (k, axis)
            f = model.step(state, torch.tensor([POINT]), lv[k][None])
