"""Point-cloud condition encoder: Fourier features, learned latents, cross- then self-attention.

A Perceiver-style encoder in the spirit of Michelangelo's shape encoder, small enough to be
trained jointly from scratch. A user who has pretrained weights can load them from a local
safetensors file (:func:`load_pretrained`); nothing is ever downloaded.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from model.config import ConditionConfig


def fourier_features(x: torch.Tensor, n_frequencies: int) -> torch.Tensor:
    """``[x, sin(2^k pi x), cos(2^k pi x)]`` for k < n_frequencies; (..., 3) -> (..., 3 + 6F)."""
    freqs = (2.0 ** torch.arange(n_frequencies, device=x.device, dtype=x.dtype)) * math.pi
    ang = x[..., None] * freqs  # (..., 3, F)
    return torch.cat([x, ang.sin().flatten(-2), ang.cos().flatten(-2)], dim=-1)


class MultiHeadAttention(nn.Module):
    """Attention through ``scaled_dot_product_attention``; optional KV cache for decoding.

    Self-attention projects q, k, v with one fused matrix; cross-attention (``kv_dim``
    given) projects queries and the context separately.
    """

    def __init__(self, dim: int, n_heads: int, *, kv_dim: int | None = None, dropout: float = 0.0):
        super().__init__()
        assert dim % n_heads == 0, (dim, n_heads)
        self.n_heads = n_heads
        self.cross = kv_dim is not None
        if self.cross:
            self.q = nn.Linear(dim, dim)
            self.kv = nn.Linear(kv_dim, 2 * dim)
        else:
            self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.dropout = dropout

    def _heads(self, t: torch.Tensor) -> torch.Tensor:
        b, n, c = t.shape
        return t.view(b, n, self.n_heads, c // self.n_heads).transpose(1, 2)  # (B, H, N, hd)

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor | None = None,
        *,
        causal: bool = False,
        cache: dict | None = None,
    ) -> torch.Tensor:
        """x (B, T, C); context (B, S, Ckv) for cross-attention.

        With ``cache`` (a dict), keys and values of earlier calls are kept in a buffer of
        ``cache["capacity"]`` positions and the new ones appended: feeding one token at a
        time then equals a causal pass over the whole sequence.
        """
        b, t, c = x.shape
        if self.cross:
            q = self._heads(self.q(x))
            k, v = (self._heads(z) for z in self.kv(context).chunk(2, dim=-1))
        else:
            q, k, v = (self._heads(z) for z in self.qkv(x).chunk(3, dim=-1))
        if cache is not None:
            k, v = _append(cache, k, v)
        drop = self.dropout if self.training else 0.0
        s = k.shape[2]
        if causal and t > 1 and s != t:
            # the queries are the last t of s positions: an offset causal mask
            mask = torch.ones(t, s, dtype=torch.bool, device=x.device).tril(diagonal=s - t)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=drop)
        else:
            y = F.scaled_dot_product_attention(q, k, v, is_causal=causal and t > 1, dropout_p=drop)
        return self.out(y.transpose(1, 2).reshape(b, t, c))  # (B, T, C)


def _append(cache: dict, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Write new keys/values into the preallocated cache; views of everything so far."""
    n, t = cache.get("n", 0), k.shape[2]
    if "k" not in cache:
        cap = max(cache.get("capacity", 0), t)
        shape = (k.shape[0], k.shape[1], cap, k.shape[3])
        cache["k"], cache["v"] = k.new_empty(shape), v.new_empty(shape)
    if n + t > cache["k"].shape[2]:  # grow (doubling) when a caller under-estimated
        grow = max(n + t, 2 * cache["k"].shape[2])
        for key in ("k", "v"):
            buf = cache[key].new_empty((*cache[key].shape[:2], grow, cache[key].shape[3]))
            buf[:, :, :n] = cache[key][:, :, :n]
            cache[key] = buf
    cache["k"][:, :, n : n + t] = k
    cache["v"][:, :, n : n + t] = v
    cache["n"] = n + t
    return cache["k"][:, :, : n + t], cache["v"][:, :, : n + t]


class Block(nn.Module):
    """Pre-norm transformer block."""

    def __init__(self, dim: int, n_heads: int, mlp_ratio: int = 4, dropout: float = 0.0):
        super().__init__()
        self.ln1 = nn.LayerNorm(dim)
        self.attn = MultiHeadAttention(dim, n_heads, dropout=dropout)
        self.ln2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(
            nn.Linear(dim, mlp_ratio * dim), nn.GELU(), nn.Linear(mlp_ratio * dim, dim)
        )

    def forward(self, x, *, causal: bool = False, cache: dict | None = None):
        x = x + self.attn(self.ln1(x), causal=causal, cache=cache)
        return x + self.mlp(self.ln2(x))


class PointCloudEncoder(nn.Module):
    """(B, N, 6) points + normals -> (B, n_latents, width) condition tokens."""

    def __init__(self, cfg: ConditionConfig):
        super().__init__()
        self.cfg = cfg
        in_dim = 2 * (3 + 6 * cfg.n_frequencies)
        self.embed = nn.Linear(in_dim, cfg.width)
        self.latents = nn.Parameter(torch.randn(cfg.n_latents, cfg.width) * 0.02)
        self.ln_q = nn.LayerNorm(cfg.width)
        self.ln_kv = nn.LayerNorm(cfg.width)
        self.cross = MultiHeadAttention(cfg.width, cfg.n_heads, kv_dim=cfg.width)
        self.cross_mlp = nn.Sequential(
            nn.LayerNorm(cfg.width),
            nn.Linear(cfg.width, 4 * cfg.width),
            nn.GELU(),
            nn.Linear(4 * cfg.width, cfg.width),
        )
        self.layers = nn.ModuleList(Block(cfg.width, cfg.n_heads) for _ in range(cfg.n_self_layers))
        self.ln_out = nn.LayerNorm(cfg.width)

    def forward(self, cloud: torch.Tensor) -> torch.Tensor:
        pos, nrm = cloud[..., :3], cloud[..., 3:6]
        feats = torch.cat(
            [
                fourier_features(pos, self.cfg.n_frequencies),
                fourier_features(nrm, self.cfg.n_frequencies),
            ],
            dim=-1,
        )
        kv = self.ln_kv(self.embed(feats))  # (B, N, W)
        lat = self.latents.expand(cloud.shape[0], -1, -1)  # (B, L, W)
        lat = lat + self.cross(self.ln_q(lat), kv)
        lat = lat + self.cross_mlp(lat)
        for layer in self.layers:
            lat = layer(lat)
        return self.ln_out(lat)


def load_pretrained(encoder: PointCloudEncoder, path: str | Path) -> None:
    """Load user-supplied encoder weights (a local safetensors file) into ``encoder``."""
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"pretrained encoder weights {path} do not exist (nothing is downloaded)"
        )
    state = load_file(str(path))
    missing, unexpected = encoder.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"{path}: weights do not fit the encoder (missing {missing[:5]}, "
            f"unexpected {unexpected[:5]})"
        )
