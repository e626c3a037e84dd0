"""The official CHARM network, held against the reference fixture of the official code
(``../shared/charm-reference``: random weights, a fixed batch, every intermediate output
and a greedy generation)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from model.charm import PIECEWISE, CharmConfig, CharmNetwork, discretize, undiscretize
from model.charm_generate import generate
from model.charm_io import CheckpointError, hair_json, load_network, read_config
from tests.conftest import SHARED

REFERENCE = SHARED / "charm-reference"
TOL = 1e-5


@pytest.fixture(scope="module")
def reference():
    if not SHARED.exists():
        pytest.skip("../shared is absent (a user's clone); CI has it")
    from safetensors.torch import load_file

    assert REFERENCE.is_dir(), f"{REFERENCE} is missing although ../shared exists"
    return {
        "config": REFERENCE / "tiny_config.json",
        "weights": REFERENCE / "tiny_model.safetensors",
        "inputs": load_file(str(REFERENCE / "tiny_inputs.safetensors")),
        "outputs": load_file(str(REFERENCE / "tiny_outputs.safetensors")),
        "losses": json.loads((REFERENCE / "tiny_outputs.json").read_text()),
        "generate": json.loads((REFERENCE / "tiny_generate.json").read_text()),
    }


@pytest.fixture(scope="module")
def tiny(reference):
    net = load_network(reference["weights"], config=reference["config"])
    assert not net.training
    return net


def test_full_network_has_the_official_names_and_shapes(reference):
    want = json.loads((REFERENCE / "full_state_dict.json").read_text())
    with torch.device("meta"):
        net = CharmNetwork(CharmConfig())
    got = [(k, list(v.shape)) for k, v in net.state_dict().items()]
    assert got == [(k["name"], k["shape"]) for k in want["keys"]]
    grads = {k: v.requires_grad for k, v in net.named_parameters()}
    assert all(grads[k["name"]] == k["requires_grad"] for k in want["keys"] if k["name"] in grads)
    assert sum(p.numel() for p in net.parameters()) == want["num_params_total"]
    assert (
        sum(p.numel() for p in net.parameters() if p.requires_grad) == want["num_params_trainable"]
    )


def test_bins_are_the_official_ones(reference, tiny):
    inp, out = reference["inputs"], reference["outputs"]
    xyz, w, t = tiny.bins(inp["translation"], inp["width"], inp["thickness"])
    assert torch.equal(xyz, out["gt.translation"])
    assert torch.equal(w, out["gt.width"]) and torch.equal(t, out["gt.thickness"])
    # the caller's tensors are left as they were (the official function rewrites them)
    assert (inp["translation"] == -2).any() and (inp["translation"] == -1).any()


def test_bins_round_trip_within_half_a_bin():
    cfg = CharmConfig()
    for name in PIECEWISE:
        p = getattr(cfg, name)
        v = torch.linspace(p.edges[0], p.edges[-1] - 1e-4, 5001)
        back = undiscretize(discretize(v, p), p)
        pieces = zip(p.edges[:-1], p.edges[1:], p.levels, strict=True)
        step = torch.tensor([(hi - lo) / n for lo, hi, n in pieces])
        assert ((back - v).abs() <= step.max() / 2 + 1e-6).all(), name


def test_tiny_outputs_match_the_official_network(reference, tiny):
    inp, out = reference["inputs"], reference["outputs"]
    batch = {k: inp[k] for k in ("translation", "width", "thickness", "pc")}
    with torch.no_grad():
        pc_embed = tiny.embed_pc(inp["pc"])
        head, shape = tiny.conditioner(inp["pc"])
        total, parts, logits = tiny(**batch)
        _, parts_none, _ = tiny(**batch, reduction="none")
    close = {
        "cond.shape_head": head,
        "cond.shape_embed": shape,
        "cond.pc_embed": pc_embed,
        **{f"logits.{k}": v for k, v in logits.items()},
        "loss.total": total,
        **{f"loss.{k}": v for k, v in parts.items()},
        **{f"loss_none.{k}": v for k, v in parts_none.items()},
    }
    for name, got in close.items():
        want = out[name]
        assert got.shape == want.shape, name
        err = (got - want).abs().max().item()
        assert err <= TOL * max(1.0, want.abs().max().item()), (name, err)
    assert reference["losses"]["losses"]["total"] == pytest.approx(total.item(), rel=1e-6)


def test_tiny_hidden_states_match(reference, tiny):
    out = reference["outputs"]
    with torch.no_grad():
        gl = tiny.coarse_gateloop_block(out["gateloop.in"])
        dec = tiny.decoder(out["gateloop.out"])
    assert (gl - out["gateloop.out"]).abs().max() <= TOL
    assert (dec - out["decoder.out"]).abs().max() <= TOL


def test_tiny_greedy_generation_is_the_official_one(reference, tiny):
    want = reference["generate"]
    g = generate(tiny, reference["inputs"]["pc"][0:1], max_seq_len=40)
    assert len(g.mos) == want["num_steps"]
    assert g.log == want["stdout"]
    np.testing.assert_array_equal(g.translation, np.array(want["translation"], np.float32))
    np.testing.assert_array_equal(g.width, np.array(want["width"], np.float32))
    np.testing.assert_array_equal(g.thickness, np.array(want["thickness"], np.float32))
    assert g.mos.tolist() == want["mos_codes"]
    assert g.not_eos.tolist() == want["not_eos_mask"]


def test_a_checkpoint_of_another_config_names_its_first_tensor(reference, tmp_path):
    cfg = json.loads(reference["config"].read_text())
    cfg["model"]["dim"] = 32
    path = tmp_path / "other.json"
    path.write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match=r"tensor sos_token has shape \(1, 64\)"):
        load_network(reference["weights"], config=path)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\xff" * 64)
    with pytest.raises(CheckpointError, match="neither safetensors nor a torch checkpoint"):
        load_network(garbage, config=reference["config"])


def test_a_pickled_checkpoint_without_the_encoder_loads_with_the_shape_vae(reference, tmp_path):
    """The published forms: a torch pickle under a .safetensors name, the frozen encoder's
    weights in shapevae-256.ckpt (a Lightning checkpoint) instead."""
    from safetensors.torch import load_file

    state = load_file(str(reference["weights"]))
    own = {k: v for k, v in state.items() if not k.startswith("conditioner.")}
    vae = {
        k[len("conditioner.model.") :]: v for k, v in state.items() if k.startswith("conditioner.")
    }
    torch.save({"state_dict": own}, tmp_path / "charm.safetensors")
    torch.save({"state_dict": vae, "epoch": 3}, tmp_path / "shapevae-256.ckpt")
    with pytest.raises(CheckpointError, match="missing .give --shape-vae."):
        load_network(tmp_path / "charm.safetensors", config=reference["config"])
    net = load_network(
        tmp_path / "charm.safetensors",
        shape_vae=tmp_path / "shapevae-256.ckpt",
        config=reference["config"],
    )
    for k, v in net.state_dict().items():
        assert torch.equal(v, state[k]), k


def test_official_config_forms_agree(reference, tmp_path):
    """The official train.yml model block as YAML is the default network; the fixture's
    JSON of kwargs carries its Michelangelo overrides."""
    import yaml

    full = json.loads((REFERENCE / "full_state_dict.json").read_text())["config"]
    (tmp_path / "train.yml").write_text(yaml.safe_dump({"model": full}))
    assert read_config(tmp_path / "train.yml") == CharmConfig() == read_config(None)
    tiny = read_config(reference["config"])
    assert (tiny.dim, tiny.attn_depth, tiny.shape_vae.width) == (64, 2, 64)
    bad = dict(full, embed_order="zyxwt")
    (tmp_path / "bad.json").write_text(json.dumps({"model": bad}))
    with pytest.raises(CheckpointError, match="embed_order"):
        read_config(tmp_path / "bad.json")
    (tmp_path / "odd.json").write_text(json.dumps({"model": dict(full, shape_condition_dim=64)}))
    with pytest.raises(CheckpointError, match="shape_condition_dim 64"):
        read_config(tmp_path / "odd.json")


def test_hair_json_splits_at_mos(reference, tiny):
    g = generate(tiny, reference["inputs"]["pc"][0:1], max_seq_len=40)
    strands = hair_json(g.strands())
    n_points = int((~g.mos & g.not_eos).sum())
    assert sum(len(s["seq"]) for s in strands) == n_points
    assert all(s["shape"] == "square" and all(len(p) == 5 for p in s["seq"]) for s in strands)
    assert len(strands) == 7  # the strands between the MOS of the generation


def test_sample_command_writes_the_official_hair_json(reference, tmp_path, capsys):
    """``animehair sample`` with the fixture's checkpoint and config on a hair_reform.ply
    (the fixture cloud, halved back into [-0.5, 0.5]) writes the hair.json of the official
    generation."""
    from animehair.cli import main
    from model.charm_generate import Generated
    from model.charm_ply import write_cloud

    pc = reference["inputs"]["pc"][0].numpy()
    ply = write_cloud(tmp_path / "hair_reform.ply", pc[:, :3] / 2, pc[:, 3:])
    out = tmp_path / "hair.json"
    argv = ["sample", "--checkpoint", str(reference["weights"]), "--config"]
    argv += [str(reference["config"]), "--pointcloud", str(ply), "--out", str(out)]
    assert main(argv) == 0
    want = reference["generate"]
    official = Generated(
        np.array(want["translation"], np.float32),
        np.array(want["width"], np.float32),
        np.array(want["thickness"], np.float32),
        np.array(want["mos_codes"]),
        np.array(want["not_eos_mask"]),
        want["stdout"],
    )
    assert json.loads(out.read_text()) == hair_json(official.strands())
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["ended"] == "eos" and summary["strands"] == 7
    mesh = tmp_path / "hair.glb"
    assert main([*argv[:-1], str(mesh)]) == 0 and mesh.stat().st_size > 1000


def test_cached_generation_equals_uncached(reference, tiny):
    pc = reference["inputs"]["pc"][1:2]
    for temperature in (0.0, 1.0):
        a = generate(tiny, pc, max_seq_len=60, temperature=temperature, seed=3)
        b = generate(tiny, pc, max_seq_len=60, temperature=temperature, seed=3, use_cache=False)
        np.testing.assert_array_equal(a.translation, b.translation)
        assert a.mos.tolist() == b.mos.tolist() and a.log == b.log
