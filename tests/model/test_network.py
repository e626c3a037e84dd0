"""The transformer: causality, padding, overfitting one batch, checkpoints."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from model import checkpoint
from model.config import cpu_tiny
from model.data import Sample, collate
from model.network import HairTransformer, LossWeights, card_structure, parameter_count
from model.tokenizer import (
    ATTRIBUTES,
    EOS,
    MOS,
    PAD,
    POINT,
    SOS,
    build_sequence,
    encode_points,
)

torch.set_num_threads(2)
#: the official positive weights
W = LossWeights(mos_pos_weight=40.0, eos_pos_weight=2000.0)


def _samples(n=2, seed=0, n_points=64):
    rng = np.random.default_rng(seed)
    cfg = cpu_tiny().model
    out = []
    for i in range(n):
        lens = rng.integers(3, 8, size=rng.integers(2, 4))
        levels = np.stack([rng.integers(0, m, lens.sum()) for m in cfg.tokenizer.n_levels], 1)
        seq = build_sequence(levels, lens, cfg.tokenizer)
        cloud = rng.normal(size=(n_points, 6)).astype(np.float32)
        out.append(Sample(f"h{i}", seq, cloud))
    return out


def _model(seed=0):
    torch.manual_seed(seed)
    return HairTransformer(cpu_tiny().model).eval()


def test_attention_is_causal():
    model = _model()
    batch = collate(_samples(1))
    base = model.run_blocks(
        torch.cat(
            [model.encode_condition(batch.cloud)[0], model.embed_tokens(batch.kind, batch.levels)],
            1,
        )
    )
    changed = batch.levels.clone()
    changed[0, -2] = (changed[0, -2] + 7) % 100
    after = model.run_blocks(
        torch.cat(
            [model.encode_condition(batch.cloud)[0], model.embed_tokens(batch.kind, changed)], 1
        )
    )
    n_cond = model.cfg.condition.n_latents
    t = batch.kind.shape[1]
    torch.testing.assert_close(base[:, : n_cond + t - 2], after[:, : n_cond + t - 2])
    assert not torch.allclose(base[:, -2:], after[:, -2:])


def test_padding_does_not_change_the_loss_of_a_sample():
    model = _model()
    s = _samples(3, seed=1)
    alone = collate([s[0]])
    padded = collate(s)
    assert (padded.kind[0] == PAD).any() or len(s[0].seq) == padded.kind.shape[1]
    logits_a, l_alone = model(alone, W)
    logits_b, _ = model(padded, W)
    # every head's outputs for the first sample are the same alone and padded in a batch
    for head in ("x", "y", "z", "width", "thickness", "mos", "eos"):
        n = logits_a[head].shape[0]
        torch.testing.assert_close(logits_a[head], logits_b[head][:n], rtol=1e-4, atol=1e-4)
    # and so is its loss: the mean over a batch of the sample twice
    twice = collate([s[0], s[0]])
    _, l_twice = model(twice, W)
    torch.testing.assert_close(l_twice, l_alone, rtol=1e-5, atol=1e-5)


def test_one_batch_overfits():
    torch.manual_seed(0)
    model = HairTransformer(cpu_tiny().model)
    batch = collate(_samples(2, seed=3))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for _ in range(250):
        _, loss = model(batch, W)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < first / 10, (first, float(loss.detach()))


def test_checkpoint_round_trip(tmp_path):
    model = _model(seed=5)
    cfg = cpu_tiny()
    path = checkpoint.save(tmp_path / "m.safetensors", model, cfg, step=7)
    again, cfg2, step = checkpoint.load(path)
    again.eval()
    batch = collate(_samples(2))
    torch.testing.assert_close(model(batch, W)[0]["x"], again(batch, W)[0]["x"])
    assert step == 7 and cfg2 == cfg
    assert checkpoint.read_metadata(path)["family"] == "animehair"


def test_the_same_weights_give_the_same_checkpoint_bytes(tmp_path):
    """safetensors writes its metadata in a hash map's order, new at every call: without
    the sorted header, DVC saw a new model after every retraining of the same weights."""
    model, cfg = _model(seed=5), cpu_tiny()
    extra = {"note": "é", "n": 1}  # a non-ASCII value goes through the header as written
    paths = [
        checkpoint.save(tmp_path / f"m{i}.safetensors", model, cfg, step=7, extra=extra)
        for i in range(4)
    ]
    first = paths[0].read_bytes()
    assert all(p.read_bytes() == first for p in paths[1:])
    n = int.from_bytes(first[:8], "little")
    assert n % 8 == 0
    meta = json.loads(first[8 : 8 + n])["__metadata__"]
    assert list(meta) == sorted(meta)
    assert checkpoint.read_metadata(paths[0]) == meta
    assert json.loads(meta["extra"]) == extra
    again, cfg2, step = checkpoint.load(paths[-1])
    for name, tensor in model.state_dict().items():
        assert torch.equal(tensor, again.state_dict()[name]), name
    assert (cfg2, step) == (cfg, 7)


def test_paper_config_size():
    from model.config import gpu_large

    model = HairTransformer(gpu_large().model)
    n = parameter_count(model)
    blocks = sum(parameter_count(b) for b in model.blocks)
    assert 40e6 < blocks < 45e6  # 6 layers x 768 hidden
    assert n > blocks


def test_pretrained_encoder_weights_load_from_a_local_file(tmp_path):
    import dataclasses

    import pytest
    from safetensors.torch import save_file

    src = _model(seed=9)
    path = tmp_path / "encoder.safetensors"
    save_file({k: v.contiguous() for k, v in src.condition.state_dict().items()}, str(path))
    cfg = cpu_tiny().model
    cfg = dataclasses.replace(
        cfg, condition=dataclasses.replace(cfg.condition, pretrained=str(path))
    )
    torch.manual_seed(1)
    model = HairTransformer(cfg)
    for k, v in src.condition.state_dict().items():
        torch.testing.assert_close(model.condition.state_dict()[k], v)
    save_file({"latents": torch.zeros(3, 3)}, str(tmp_path / "bad.safetensors"))
    bad = dataclasses.replace(
        cfg,
        condition=dataclasses.replace(cfg.condition, pretrained=str(tmp_path / "bad.safetensors")),
    )
    with pytest.raises((ValueError, RuntimeError)):
        HairTransformer(bad)
    missing = dataclasses.replace(
        cfg,
        condition=dataclasses.replace(cfg.condition, pretrained=str(tmp_path / "no.safetensors")),
    )
    with pytest.raises(FileNotFoundError):
        HairTransformer(missing)


def test_card_structure_counts_points_within_cards_and_cards_before():
    kind = torch.tensor([[SOS, POINT, POINT, POINT, MOS, POINT, POINT, EOS, PAD]])
    position, number = card_structure(kind)
    assert position.tolist() == [[0, 1, 2, 3, 0, 1, 2, 0, 0]]
    assert number.tolist() == [[0, 0, 0, 0, 1, 1, 1, 1, 1]]


def test_silhouettes_are_the_clouds_occupancy_seen_along_each_axis_in_runs_of_levels():
    g = 16  # every interval junction of x, y and z is a cell boundary at 16
    cfg = dataclasses.replace(cpu_tiny().model, silhouettes=g)
    torch.manual_seed(0)
    model = HairTransformer(cfg).train()
    n_levels = cfg.tokenizer.n_levels[:3]
    rng = np.random.default_rng(0)
    # anywhere in the box, and close either side of each interval junction, where levels
    # of two sizes meet and a boundary halfway between level centres would be 1e-3 off
    junctions = [np.asarray(cfg.tokenizer.attribute(a).edges[1:-1]) for a in ATTRIBUTES[:3]]
    near = [
        rng.choice(j, 40) + rng.choice([-1, 1], 40) * rng.uniform(1e-5, 8e-4, 40) for j in junctions
    ]
    xyz = (
        np.stack([np.concatenate([rng.uniform(-0.55, 0.55, 60), near[i]]) for i in range(3)], -1)
        .reshape(2, 50, 3)
        .astype(np.float32)
    )
    cloud = torch.from_numpy(np.concatenate([xyz, np.zeros_like(xyz)], -1))
    # a point at level L (the tokenizer's) of an axis with n levels lies in cell L * g // n
    flat = xyz.reshape(-1, 3).astype(np.float64)
    zeros = np.zeros(len(flat))
    levels = encode_points(flat, zeros, zeros, cfg.tokenizer)[:, :3].reshape(2, 50, 3)
    cell = levels * g // np.array(n_levels)
    expect = np.zeros((2, 3, g, g))
    for b in range(2):
        for k, (i, j) in enumerate(((1, 2), (0, 2), (0, 1))):
            expect[b, k, cell[b, :, i], cell[b, :, j]] = 1.0
    got = model.silhouette_features(cloud).numpy().reshape(2, 3, g, g)
    np.testing.assert_array_equal(got, expect)
    # the map starts at zero, so the first loss is that of the pooled condition alone, and
    # the silhouettes get a gradient from the first step on
    batch = collate(_samples(2))
    batch.cloud[..., :3] *= 0.1
    glob = model.encode_condition(batch.cloud)[1]
    latents = model.condition(batch.cloud)
    torch.testing.assert_close(glob, model.cond_global(latents.mean(1)))
    _, loss = model(batch, W)
    loss.backward()
    assert model.silhouette_proj.weight.grad.abs().sum() > 0


def test_a_checkpoint_config_with_a_removed_option_loads_only_when_it_was_off():
    from model.config import ModelConfig

    d = cpu_tiny().model.to_dict()
    assert ModelConfig.from_dict({**d, "root_pointer": False}) == cpu_tiny().model
    with pytest.raises(ValueError, match="cloud_grid"):
        ModelConfig.from_dict({**d, "cloud_grid": 8})


def test_an_option_that_became_the_only_behaviour_loads_only_when_it_was_on():
    from model.config import ModelConfig, TrainConfig

    d = cpu_tiny().model.to_dict()
    on = {k: True for k in ("global_condition", "ordinal_output", "card_structure")}
    assert ModelConfig.from_dict({**d, **on, "position_cascade": True}) == cpu_tiny().model
    with pytest.raises(ValueError, match="position_cascade"):
        ModelConfig.from_dict({**d, "position_cascade": False})
    # a removed training option: off loads, on is refused
    t = cpu_tiny().to_dict()
    assert TrainConfig.from_dict({**t, "ema_decay": 0.0, "label_sigma": 0.0}) == cpu_tiny()
    with pytest.raises(ValueError, match="restart_prob"):
        TrainConfig.from_dict({**t, "restart_prob": 0.2})
