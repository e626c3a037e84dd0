"""The sampling benchmark's floors count the weights and the KV cache a decoding step
really reads."""

from __future__ import annotations

import torch
from torch import nn

from benchmarks.sample import kv_floats, step_weights
from model.config import cpu_tiny
from model.network import HairTransformer
from model.tokenizer import POINT


def test_step_weights_are_those_of_the_layers_one_decoding_step_runs():
    torch.manual_seed(0)
    model = HairTransformer(cpu_tiny().model).eval()
    cloud = torch.randn(1, 64, 6)
    ran: set[nn.Module] = set()
    with torch.inference_mode():
        f, state = model.start(cloud)
        hooks = [
            m.register_forward_hook(lambda mod, *_: ran.add(mod))
            for m in model.modules()
            if isinstance(m, nn.Linear | nn.LayerNorm)
        ]
        f = model.step(state, torch.tensor([POINT]), torch.zeros(1, 5, dtype=torch.long))
        model.stop_logits(f)
        levels = torch.zeros(1, 5, dtype=torch.long)
        model.position_logits(f, levels)
        model.width_logits(f, levels)
        model.thickness_logits(f, levels)
        for h in hooks:
            h.remove()
    assert ran, "no linear layer ran"
    assert step_weights(model) == sum(p.numel() for m in ran for p in m.parameters())


def test_kv_floats_are_the_mean_keys_and_values_each_step_attends_over():
    torch.manual_seed(0)
    cfg = cpu_tiny().model
    model = HairTransformer(cfg).eval()
    n_tokens = 9
    read = []
    with torch.inference_mode():
        _, state = model.start(torch.randn(1, 64, 6), capacity=n_tokens)
        for _ in range(n_tokens - 1):
            model.step(state, torch.tensor([POINT]), torch.zeros(1, 5, dtype=torch.long))
            # each layer's keys and values so far, all of which the step attended over
            read.append(
                sum(2 * c["n"] * c["k"].shape[1] * c["k"].shape[3] for c in state["caches"])
            )
    assert kv_floats(cfg, n_tokens) == round(sum(read) / len(read))
