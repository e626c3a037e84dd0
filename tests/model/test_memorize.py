"""The model learns: trained on four corpus hairstyles, it regenerates each from its cloud.

Greedy sampling from a training hairstyle's own point cloud, with every inference rule
on, must end by EOS, give the card count within 10% and come within a Chamfer distance
of 0.02 of the truth, where the untrained model is at least 0.1 away.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from animehair.build import build
from model import checkpoint
from model.config import load_config
from model.metrics import chamfer
from model.network import HairTransformer
from model.sample import SampleConfig, generate, to_hairstyle
from model.train import train
from pipeline.dataset.readers import find_cloud, iter_hairstyles
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import sample_points
from pipeline.run.layout import POINTCLOUDS_DIR, model_path
from stages.synthesize import Kind, synthesize
from tests.conftest import small_params

#: optimizer steps of the cpu_tiny preset that memorize four short hairstyles: 4.5 min on a
#: 2-core AMD EPYC at 5,300 tokens/s. There, train CE is 0.05 at step 250 (0.002 at 250 of
#: a 500-step run, whose cosine decays later), and greedy sampling gives the same card
#: counts (the true ones) and Chamfer distances (0.0040-0.0043, every digit) as after 500
STEPS = 250


def _four_smallest(tmp_path):
    """The four clean characters with the fewest control points of a 40-character corpus,
    built with every hairstyle in the training split."""
    params = small_params().replace(
        synthesize={"n": 40, "seed": 5}, shards={"test_size": 0, "val_size": 0}
    )
    corpus, picked = tmp_path / "corpus", tmp_path / "picked"
    synthesize(corpus, params.synthesize)
    sizes = []
    for t in sorted(corpus.glob("*.truth.json")):
        truth = json.loads(t.read_text())
        if truth["kind"] == Kind.CLEAN and truth["status"] == "accepted":
            sizes.append((sum(len(c["points"]) for c in truth["cards"]), truth["file"]))
    picked.mkdir()
    for _, name in sorted(sizes)[:4]:
        shutil.copy(corpus / name, picked / name)
    out = tmp_path / "built"
    build(picked, out, params)
    return out


def _regenerate(model, root, n_points):
    truths = list(iter_hairstyles(root))
    clouds = [find_cloud(root / POINTCLOUDS_DIR, h.ident.hairstyle_id) for h in truths]
    rng = np.random.default_rng(0)
    cond = np.stack([c[rng.choice(len(c), n_points, replace=False)] for c in clouds])
    longest = max(len(h.points) + len(h.card_length) + 1 for h in truths)
    cfg = SampleConfig(temperature=0.0, max_tokens=int(1.5 * longest))
    gens = generate(
        model,
        torch.from_numpy(cond.astype(np.float32)),
        cfg,
        input_points=[c[:, :3] for c in clouds],
    )
    out = []
    for h, c, g in zip(truths, clouds, gens, strict=True):
        d = np.inf
        if len(g.card_length):
            p = to_hairstyle(g)
            m = build_mesh(p.points, p.width, p.thickness, p.card_length)
            d = chamfer(sample_points(m.vertices, m.faces, 10_000, 1), c[:, :3])
        out.append((h, g, d))
    return out


@pytest.mark.slow
def test_memorizes_four_hairstyles_then_regenerates_them(tmp_path):
    root = _four_smallest(tmp_path)
    cfg = load_config("cpu_tiny", {"max_steps": STEPS})
    torch.manual_seed(0)
    untrained = _regenerate(HairTransformer(cfg.model), root, cfg.model.condition.n_points)
    assert all(d >= 0.1 for _, _, d in untrained), [d for _, _, d in untrained]

    metrics = train(cfg, root, root / POINTCLOUDS_DIR, tmp_path / "model", progress=False)
    assert metrics["train_ce"] < 0.5, metrics
    model, _, _ = checkpoint.load(model_path(tmp_path / "model"))
    for h, g, d in _regenerate(model, root, cfg.model.condition.n_points):
        n_true = len(h.card_length)
        assert g.ended == "eos", (h.ident.source, g.events)
        assert abs(len(g.card_length) - n_true) <= 0.1 * n_true, (h.ident.source, g.events)
        assert d <= 0.02, (h.ident.source, d, g.events)
