"""Sampling speed: control points per second with and without the KV cache.

    python -m benchmarks.sample [--tokens 300]

Untrained weights (speed does not depend on them), all inference rules on, temperature
1, one cloud; the uncached run re-encodes the whole prefix at every step, as a sampler
without a cache must. Then seconds per hairstyle of the evaluate stage on a small build.
For scale: the paper's released sampler, paper config on this CPU, makes 26
control points/s with its cache (38 ms each) and 2/s without.

The floor, measured in the same run: one matrix-vector product over as many fp32 weights
as a decoding step reads (:func:`step_weights`). At batch 1 every step streams all of
them from memory, so no change to the sampler's Python can take a step under it. Every
step also reads the KV cache (:func:`kv_floats`), at the same rate: the second floor.
"""

from __future__ import annotations

import dataclasses
import time

import torch

from benchmarks.common import parser
from model.config import cpu_tiny, gpu_large
from model.network import HairTransformer
from model.sample import SampleConfig, generate, quantize_int8


def rate(model, cfg: SampleConfig, n_points: int, batch: int = 1) -> tuple[float, int, float]:
    """Tokens/s of one sequence after the prefill (of all ``batch`` sequences together,
    per sequence), tokens made, and the prefill's seconds (condition + SOS)."""
    cloud = torch.randn(batch, n_points, 6)
    cloud[..., :3] *= 0.2
    with torch.inference_mode():
        t0 = time.perf_counter()
        model.start(cloud, use_cache=cfg.use_cache, capacity=cfg.max_tokens)
        prefill = time.perf_counter() - t0
    t0 = time.perf_counter()
    g = generate(model, cloud, cfg)
    sec = time.perf_counter() - t0 - prefill
    return sum(x.n_tokens for x in g) / sec, g[0].n_tokens, prefill


def step_weights(model: HairTransformer) -> int:
    """Floats of the weights every decoding step reads in full: the transformer blocks,
    the decoders and stop heads, the point encoder (embedding tables are gathered a row
    at a time, and the condition is encoded once, at the prefill)."""
    parts = [model.blocks, model.ln_f, model.dec_p, model.dec_w, model.dec_t]
    parts += [model.mos_head, model.eos_head]
    parts += [model.point_encoder]
    parts += [getattr(model, name, None) for name in ("ordinal_proj", "local_embed")]
    return sum(p.numel() for m in parts if m is not None for p in m.parameters())


def kv_floats(cfg, n_tokens: int) -> int:
    """Floats of keys and values a decoding step reads on average over a sequence of
    ``n_tokens`` tokens (SOS, then ``n_tokens - 1`` steps): the step that appends token j
    attends, in every layer, over the condition tokens and tokens 0 to j."""
    mean_length = cfg.condition.n_latents + 1 + n_tokens / 2
    return round(2 * cfg.n_layers * cfg.d_model * mean_length)


def streaming_floor(n_floats: int, width: int, repeats: int = 20) -> float:
    """Seconds to read ``n_floats`` fp32 weights once, measured now: one matrix-vector
    product over a matrix that size (best of ``repeats``). At batch 1 a step cannot beat
    it, whatever its Python does."""
    w = torch.randn(max(n_floats // width, 1), width)
    x = torch.randn(1, width)
    best = float("inf")
    with torch.inference_mode():
        for _ in range(repeats):
            t0 = time.perf_counter()
            torch.nn.functional.linear(x, w)
            best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--tokens", type=int, default=500)
    args = ap.parse_args()
    torch.manual_seed(0)
    for name, cfgf in (("cpu_tiny", cpu_tiny), ("gpu_large", gpu_large)):
        cfg = cfgf().model
        model = HairTransformer(cfg).eval()
        # EOS held back so that every run makes the tokens asked for
        base = SampleConfig(temperature=1.0, max_tokens=args.tokens, seed=0, eos_after_cards=10**9)
        rate(model, dataclasses.replace(base, max_tokens=5), cfg.condition.n_points)  # warm-up
        cached, n, prefill = rate(model, base, cfg.condition.n_points)
        short = max(args.tokens // 5, 20)
        uncached, m, _ = rate(
            model,
            dataclasses.replace(base, use_cache=False, max_tokens=short),
            cfg.condition.n_points,
        )
        print(
            f"{name:<6} cached: {cached:7.1f} tokens/s ({1000 / cached:6.2f} ms each, {n} tokens, "
            f"prefill {prefill:.2f} s); uncached: {uncached:6.1f} tokens/s ({m} tokens); "
            f"cache {cached / uncached:.1f}x"
        )
        if name == "gpu_large":
            b8, _, _ = rate(model, base, cfg.condition.n_points, batch=8)
            print(
                f"       batch of 8, cached: {b8:6.1f} tokens/s in all "
                f"({1000 / b8:.2f} ms per control point)"
            )
            q = quantize_int8(model)
            rate(q, dataclasses.replace(base, max_tokens=5), cfg.condition.n_points)
            q_rate, qn, _ = rate(q, base, cfg.condition.n_points)
            print(
                f"       int8 weights, cached: {q_rate:6.1f} tokens/s ({1000 / q_rate:.2f} ms each, {qn} tokens)"
            )
            print(
                f"       vs the released sampler's 26 points/s: fp32 {cached / 26:.1f}x, int8 {q_rate / 26:.1f}x "
                "(target 3x, <= 12 ms per point)"
            )
            n_w = step_weights(model)
            floor = streaming_floor(n_w, cfg.d_model)
            n_kv = kv_floats(cfg, args.tokens)
            kv_floor = floor * n_kv / n_w
            print(
                f"       floor: reading the step's {4 * n_w / 1e6:.0f} MB of fp32 weights once takes "
                f"{1000 * floor:.2f} ms now ({4 * n_w / 1e9 / floor:.1f} GB/s); the cached fp32 step "
                f"is {1 / cached / floor:.2f}x that"
            )
            print(
                f"       with the KV cache too ({4 * n_kv / 1e6:.0f} MB read per step on average "
                f"over {args.tokens} tokens, at that rate): {1000 * (floor + kv_floor):.2f} ms; "
                f"the cached fp32 step is {1 / cached / (floor + kv_floor):.2f}x that"
            )
    evaluate_seconds(args.tokens)


def evaluate_seconds(n_tokens: int) -> None:
    """Seconds per hairstyle of the evaluate stage (cpu_tiny model, untrained, greedy)."""
    import json
    import shutil

    from animehair.build import build, reference_surface
    from benchmarks.common import CACHE, corpus, in_process
    from model import checkpoint
    from model.evaluate import EvalConfig, evaluate
    from model.summary import METHODS
    from pipeline.run.params import default_params

    params = in_process(default_params()).replace(shards={"test_size": 3, "val_size": 2})
    out = CACHE / "sample-bench-build"
    shutil.rmtree(out, ignore_errors=True)
    build(corpus(30), out, params)
    ckpt = checkpoint.save(
        CACHE / "tiny-untrained.safetensors", HairTransformer(cpu_tiny().model), cpu_tiny(), step=0
    )
    cfg = EvalConfig(3, "test", 0, SampleConfig(temperature=0.0, max_tokens=n_tokens))
    t0 = time.perf_counter()
    m = evaluate(
        ckpt,
        out,
        out / "pointclouds",
        CACHE / "sample-bench-eval",
        cfg=cfg,
        reference=reference_surface(corpus(30), params),
    )
    total = (time.perf_counter() - t0) / max(m["hairstyles"], 1)
    print(
        f"evaluate (cpu_tiny, untrained, {n_tokens} tokens max): {total:.2f} s per hairstyle in all, "
        f"{m['seconds_per_hairstyle']:.2f} s of it generating {m['tokens']['mean']:.0f} tokens; "
        f"median Chamfer: {json.dumps({k: m[k]['chamfer'] and round(m[k]['chamfer']['median'], 4) for k in METHODS})}"
    )


if __name__ == "__main__":
    main()
