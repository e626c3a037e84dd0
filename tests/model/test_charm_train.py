"""The official CHARM network in this project's trainer and evaluation: its batches are the
official ones, it learns on a real build with its encoder frozen, a shape VAE's weights
start it, and ``animehair evaluate`` scores both its checkpoints and official ones."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from animehair.cli import main
from model import checkpoint
from model.charm_config import SPLIT_ID
from model.charm_data import charm_collate, charm_encoder, charm_floor, charm_rows
from model.config import charm_tiny, load_config
from model.sample import Generated, to_hairstyle
from tests.conftest import SHARED

REFERENCE = SHARED / "charm-reference"


def _hairstyles_of(rows: np.ndarray):
    """The hairstyles of an official batch (split rows between cards, pad rows after)."""
    out = []
    for sample in rows:
        sample = sample[sample[:, 0] != -1.0]
        cards = np.split(sample, np.flatnonzero(sample[:, 0] == SPLIT_ID))
        cards = [c[1:] if i else c for i, c in enumerate(cards)]
        pts = np.concatenate(cards)
        lengths = np.array([len(c) for c in cards])
        g = Generated(pts[:, :3], pts[:, 3], pts[:, 4], lengths, len(pts), {})
        out.append(to_hairstyle(g))
    return out


def test_a_hairstyle_becomes_the_official_batch():
    """The fixture's batch (the official ``parse_json`` and ``custom_collate2``) back as
    hairstyles, then through this project's batching: the same tensors, bit for bit."""
    if not SHARED.exists():
        pytest.skip("../shared is absent (a user's clone); CI has it")
    from safetensors.torch import load_file

    inputs = load_file(str(REFERENCE / "tiny_inputs.safetensors"))
    rows = torch.cat(
        [inputs["translation"], inputs["width"][..., None], inputs["thickness"][..., None]], -1
    ).numpy()
    cfg = charm_tiny().model
    encode = charm_encoder(cfg)
    cloud = np.zeros((4, 6), np.float32)
    batch = charm_collate([encode(h, cloud) for h in _hairstyles_of(rows)])
    for name in ("translation", "width", "thickness"):
        assert torch.equal(getattr(batch, name), inputs[name]), name
    assert batch.n_points == int((inputs["width"] >= 0).sum())


def test_values_outside_the_bins_are_clamped_into_them():
    """A width at the top edge (the gate lets 0.1 through) is a bin past the last in the
    official code; here it is the last bin, and training does not stop."""
    cfg = charm_tiny().model
    g = Generated(
        np.array([[0.0, 0.6, 0.0], [0.1, 0.2, -0.7]]),
        np.array([0.1, 0.0]),
        np.array([0.05, 0.1]),
        np.array([1, 1]),
        2,
        {},
    )
    rows = charm_rows(to_hairstyle(g), cfg)
    assert rows.shape == (3, 5) and (rows[1] == SPLIT_ID).all()
    assert rows[0, 1] < 0.501 and rows[2, 2] == np.float32(-0.501) and rows[0, 3] < 0.1
    from model.charm import CharmNetwork

    net = CharmNetwork(cfg)
    loss, _, _ = net(
        *charm_collate([charm_encoder(cfg)(to_hairstyle(g), np.ones((8, 6)))]).tensors()
    )
    assert torch.isfinite(loss)
    floor = charm_floor(to_hairstyle(g), cfg)
    assert np.abs(floor.width - np.array([0.1, 0.0])).max() < 0.1 / 128


def _train(built, out, *more) -> dict:
    args = ["train", "--shards", str(built / "shards"), "--out", str(out), "--precision", "fp32"]
    assert main([*args, *more]) == 0
    return json.loads((out / "metrics.json").read_text())


def test_the_official_network_learns_here_with_its_encoder_frozen(built, tmp_path):
    metrics = _train(built, tmp_path / "m", "--config", "charm_tiny", "--steps", "8")
    assert metrics["steps"] == 8 and metrics["val_loss"] < metrics["val_loss_first"]
    net, cfg, step = checkpoint.load(tmp_path / "m" / "model.safetensors")
    assert step == 8 and cfg == load_config("charm_tiny", {"max_steps": 8, "precision": "fp32"})
    torch.manual_seed(cfg.seed)
    fresh = checkpoint.build(cfg.model)
    trained = net.state_dict()
    for name, value in fresh.state_dict().items():
        same = torch.equal(value, trained[name])
        assert same == name.startswith("conditioner."), name  # frozen; all else trains

    ev = tmp_path / "ev"
    args = ["--shards", str(built), "--out", str(ev), "--max-hairstyles", "2"]
    assert main(["evaluate", "--checkpoint", str(tmp_path / "m" / "model.safetensors"), *args,
                 "--max-tokens", "200"]) == 0  # fmt: skip
    m = json.loads((ev / "metrics.json").read_text())
    assert m["hairstyles"] == 2
    for method in ("model", "random_train", "retrieval", "floor"):
        assert m[method]["chamfer"]["median"] > 0, method
    assert m["floor"]["chamfer"]["median"] < m["retrieval"]["chamfer"]["median"]


def test_a_shape_vae_starts_the_frozen_encoder(built, tmp_path):
    """``shape_vae``: Michelangelo's checkpoint (here the fixture's encoder, which has
    charm_tiny's shape) in the encoder before the first step, and still there after."""
    if not SHARED.exists():
        pytest.skip("../shared is absent (a user's clone); CI has it")
    from safetensors.torch import load_file

    state = load_file(str(REFERENCE / "tiny_model.safetensors"))
    prefix = "conditioner.model."
    vae = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    torch.save({"state_dict": vae}, tmp_path / "shapevae-256.ckpt")
    config = tmp_path / "c.json"
    config.write_text(
        json.dumps({"preset": "charm_tiny", "shape_vae": str(tmp_path / "shapevae-256.ckpt")})
    )
    _train(built, tmp_path / "m", "--config", str(config), "--steps", "1")
    net = checkpoint.load(tmp_path / "m" / "model.safetensors")[0]
    for k, v in net.state_dict().items():
        if k.startswith("conditioner."):
            assert torch.equal(v, state[k]), k


def test_evaluate_scores_an_official_checkpoint_beside_the_baselines(built, tmp_path):
    if not SHARED.exists():
        pytest.skip("../shared is absent (a user's clone); CI has it")
    ev = tmp_path / "ev"
    args = ["evaluate", "--checkpoint", str(REFERENCE / "tiny_model.safetensors"), "--config",
            str(REFERENCE / "tiny_config.json"), "--shards", str(built), "--out", str(ev),
            "--max-hairstyles", "2", "--max-tokens", "60"]  # fmt: skip
    assert main(args) == 0
    m = json.loads((ev / "metrics.json").read_text())
    assert m["hairstyles"] == 2 and m["retrieval"]["chamfer"]["median"] > 0
    rows = [json.loads(line) for line in (ev / "rows.jsonl").read_text().splitlines()]
    assert all(r["tokens"] <= 60 for r in rows)


def test_the_charm_familys_stop_weights_are_its_model_blocks():
    """The official loss reads the MOS / EOS weights of its model block; a training-level
    weight that would be ignored is refused with the key to set instead."""
    assert load_config("charm_tiny", {"model": {"mos_pos_weight": 10.0}}).model.mos_pos_weight == 10
    with pytest.raises(ValueError, match=r"model\.mos_pos_weight"):
        load_config("charm_tiny", {"mos_pos_weight": 10.0})
    assert load_config("cpu_tiny", {"mos_pos_weight": 10.0}).mos_pos_weight == 10
