"""Training speed: forward+backward control-point tokens/s and peak memory on this machine.

    python -m benchmarks.train [--quick]

- cpu_tiny and gpu_large configs, ``scaled_dot_product_attention`` against a plain
  matmul-softmax attention in the same run (same weights, same batch);
- the paper config at 8,192 tokens, batch 1, in fp32 and in bf16 autocast (AMX on
  CPUs that have it). The condition tokens are computed once per sample per step by the
  jointly trained encoder; the losses are integer-target cross entropies.
For scale: the paper's released model, paper config, batch 1, 8,192 points on
this CPU, trains at about 98 tokens/s (83 s per step, 9.7 GB).
"""

from __future__ import annotations

import contextlib
import resource
import time

import numpy as np
import torch

from benchmarks.common import parser
from model import condition
from model.config import cpu_tiny, gpu_large
from model.data import Sample, collate
from model.network import HairTransformer, LossWeights, parameter_count
from model.tokenizer import build_sequence


def plain_attention(q, k, v, attn_mask=None, dropout_p=0.0, is_causal=False):
    """Reference attention: explicit scores, mask and softmax."""
    scores = q @ k.transpose(-2, -1) / q.shape[-1] ** 0.5
    t, s = scores.shape[-2:]
    if is_causal:
        attn_mask = torch.ones(t, s, dtype=torch.bool, device=q.device).tril(s - t)
    if attn_mask is not None:
        scores = scores.masked_fill(~attn_mask, float("-inf"))
    return torch.softmax(scores, dim=-1) @ v


@contextlib.contextmanager
def attention(kind: str):
    original = condition.F.scaled_dot_product_attention
    if kind == "plain":
        condition.F.scaled_dot_product_attention = plain_attention
    try:
        yield
    finally:
        condition.F.scaled_dot_product_attention = original


def batch_of(cfg, n_tokens: int, batch: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    samples = []
    for i in range(batch):
        n_cards = max(n_tokens // 50, 1)
        lens = np.full(n_cards, (n_tokens - 1) // n_cards - 1)
        levels = np.stack([rng.integers(0, m, lens.sum()) for m in cfg.tokenizer.n_levels], 1)
        seq = build_sequence(levels, lens, cfg.tokenizer)
        cloud = rng.normal(size=(cfg.condition.n_points, 6)).astype(np.float32)
        samples.append(Sample(f"h{i}", seq, cloud))
    return collate(samples)


def measure(model, batch, *, steps: int, precision: str) -> tuple[float, float]:
    """Tokens/s of forward+backward (after one warm-up step) and seconds per step."""
    ctx = (
        torch.autocast("cpu", dtype=torch.bfloat16)
        if precision == "bf16"
        else contextlib.nullcontext()
    )
    n_tok = int((batch.kind > 0).sum())
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        with ctx:
            _, loss = model(batch, LossWeights(40.0, 2000.0))
        loss.backward()
        model.zero_grad(set_to_none=True)
        if i:
            times.append(time.perf_counter() - t0)
    sec = float(np.mean(times))
    return n_tok / sec, sec


def rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--quick", action="store_true", help="skip the 8,192-token gpu_large runs")
    args = ap.parse_args()
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for name, cfgf, n_tok, bs in (
        ("cpu_tiny", cpu_tiny, 3000, 4),
        ("gpu_large", gpu_large, 2048, 1),
    ):
        cfg = cfgf().model
        model = HairTransformer(cfg)
        batch = batch_of(cfg, n_tok, bs)
        res = {}
        for kind in ("sdpa", "plain"):
            with attention(kind):
                res[kind] = measure(model, batch, steps=2, precision="fp32")
        print(
            f"{name:<6} ({parameter_count(model) / 1e6:.1f} M params) seq {n_tok} x {bs}: "
            f"SDPA {res['sdpa'][0]:8.0f} tok/s, plain {res['plain'][0]:8.0f} tok/s "
            f"(SDPA {res['plain'][1] / res['sdpa'][1]:.2f}x)"
        )
    if args.quick:
        return
    cfg = gpu_large().model
    model = HairTransformer(cfg)
    batch = batch_of(cfg, 8192, 1)
    for precision in ("fp32", "bf16"):
        before = rss_gib()
        tok_s, sec = measure(model, batch, steps=1, precision=precision)
        print(
            f"gpu_large seq 8192 x 1, {precision}: {tok_s:6.0f} tok/s, {sec:5.1f} s/step, "
            f"peak RSS {max(rss_gib(), before):.1f} GiB  ({tok_s / 98:.1f}x the released model's 98 tok/s)"
        )


if __name__ == "__main__":
    main()
