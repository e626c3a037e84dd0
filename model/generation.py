"""How each network family generates for the test hairstyles :mod:`model.evaluate` scores.

This project's network generates a batch of test hairstyles at a time; the official CHARM
network one at a time (as its ``generate``), its cloud's points times 2. Both are given
the same seeded subsample of each hairstyle's stored cloud, and both give
:class:`model.sample.Generated` cards.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from model import checkpoint
from model.charm import CharmNetwork
from model.charm_config import CLOUD_POINTS
from model.charm_data import charm_floor, official_cloud
from model.data import hairstyle_sequence
from model.sample import card_prefix, generate
from model.tokenizer import decode_points, encode_points
from pipeline.dataset import records as rec
from pipeline.geometry.surface import seed_of
from pipeline.run.errors import UserError, existing_file


def quantized(h: rec.Hairstyle, tok) -> rec.Hairstyle:
    """Ground truth through the tokenizer and back."""
    v = decode_points(encode_points(h.points, h.width, h.thickness, tok), tok)
    return replace(h, points=v[:, :3], width=v[:, 3], thickness=v[:, 4])


def _conditions(tests, clouds, chunk, n_points: int, seed: int) -> np.ndarray:
    """(len(chunk), n, 6) the seeded cloud subsample each test hairstyle is given."""
    cond = []
    for j in chunk:
        rng = np.random.default_rng(seed_of(tests[j].ident.hairstyle_id, seed))
        pick = rng.choice(len(clouds[j]), size=min(n_points, len(clouds[j])), replace=False)
        cond.append(clouds[j][pick].astype(np.float32))
    return np.stack(cond)


def _generate_chunks(model, tests, clouds, cfg):
    """(indices, generated hairstyles) of ``cfg.batch`` tests at a time (``cfg``: the
    :class:`model.evaluate.EvalConfig`)."""
    n_points = model.cfg.condition.n_points
    device = next(model.parameters()).device
    for i in range(0, len(tests), cfg.batch):
        chunk = range(i, min(i + cfg.batch, len(tests)))
        sample = replace(cfg.sample, seed=cfg.seed + i)
        inputs = [clouds[j][:, :3] for j in chunk]
        cond = torch.from_numpy(_conditions(tests, clouds, chunk, n_points, cfg.seed)).to(device)
        prefix = None
        if cfg.prefix_cards:
            tok = model.cfg.tokenizer
            prefix = [
                card_prefix(hairstyle_sequence(tests[j], tok), cfg.prefix_cards) for j in chunk
            ]
        yield chunk, generate(model, cond, sample, input_points=inputs, prefix=prefix)


def _charm_chunks(net, tests, clouds, cfg):
    """As :func:`_generate_chunks`, with the official network's generation (one hairstyle
    at a time, as there; the points times 2, as its dataset gives them)."""
    from model.charm_generate import as_generated
    from model.charm_generate import generate as charm_generate

    if cfg.prefix_cards:
        raise UserError("the CHARM network generates without given cards (prefix_cards 0)")
    device = next(net.parameters()).device
    for i in range(len(tests)):
        pc = official_cloud(_conditions(tests, clouds, [i], CLOUD_POINTS, cfg.seed)[0])
        g = charm_generate(
            net,
            torch.from_numpy(pc).to(device),
            max_seq_len=cfg.sample.max_tokens,
            temperature=cfg.sample.temperature,
            seed=cfg.seed + i,
        )
        yield [i], [as_generated(g)]


def scored_network(ckpt, official: dict | None, device) -> tuple[torch.nn.Module, Callable]:
    """The network of a checkpoint (this project's, of either family, or an official one)
    and its floor: a hairstyle through its representation and back."""
    existing_file(ckpt, "checkpoint")
    if official or not checkpoint.is_project_checkpoint(ckpt):
        from model.charm_io import load_network

        net = load_network(ckpt, **(official or {})).to(device)
    else:
        net = checkpoint.load(ckpt, device=device)[0].eval()
    if isinstance(net, CharmNetwork):
        return net, lambda h: charm_floor(h, net.cfg)
    return net, lambda h: quantized(h, net.cfg.tokenizer)


def chunks_for(net: torch.nn.Module):
    """The chunked generation of ``net``'s family."""
    return _charm_chunks if isinstance(net, CharmNetwork) else _generate_chunks
