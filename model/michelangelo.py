"""The point-cloud encoder of Michelangelo's shape VAE, as CHARM conditions on it.

Parameter names follow the official checkpoint (``conditioner.model.model.shape_model``),
so its ``shapevae-256.ckpt`` and CHARM's frozen copy load as they are. Only the encoder,
the KL bottleneck's mean and the latent transformer run; the occupancy decoder and the
CLIP projection are kept for their weights only.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from model.charm_config import ShapeVAEConfig

#: LayerNorm epsilon of every Michelangelo block (torch's default)
LN_EPS = 1e-5


class FourierEmbedder(nn.Module):
    """x -> [x, sin(x f), cos(x f)] with f = 2^0 .. 2^(k-1) (times pi if asked)."""

    def __init__(self, num_freqs: int, include_pi: bool) -> None:
        super().__init__()
        freqs = 2.0 ** torch.arange(num_freqs, dtype=torch.float32)
        self.register_buffer(
            "frequencies", freqs * math.pi if include_pi else freqs, persistent=False
        )

    def out_dim(self, dim: int) -> int:
        return dim * (2 * len(self.frequencies) + 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        emb = (x[..., None] * self.frequencies).flatten(-2)  # (..., d * k)
        return torch.cat([x, emb.sin(), emb.cos()], dim=-1)


class MLP(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.c_fc = nn.Linear(width, 4 * width)
        self.c_proj = nn.Linear(4 * width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.c_proj(nn.functional.gelu(self.c_fc(x)))


def _attend(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int) -> torch.Tensor:
    """Softmax attention of (B, N, H*C) queries over (B, M, H*C) keys and values, each
    side scaled by C^-1/4, the softmax in float32."""
    b, n, m = q.shape[0], q.shape[1], k.shape[1]
    q, k, v = q.view(b, n, heads, -1), k.view(b, m, heads, -1), v.view(b, m, heads, -1)
    scale = q.shape[-1] ** -0.25
    w = torch.einsum("bthc,bshc->bhts", q * scale, k * scale)
    w = torch.softmax(w.float(), dim=-1).type(w.dtype)
    return torch.einsum("bhts,bshc->bthc", w, v).reshape(b, n, -1)


class SelfAttention(nn.Module):
    def __init__(self, width: int, heads: int, qkv_bias: bool) -> None:
        super().__init__()
        self.heads = heads
        self.c_qkv = nn.Linear(width, 3 * width, bias=qkv_bias)
        self.c_proj = nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        q, k, v = self.c_qkv(x).view(b, n, self.heads, -1).chunk(3, dim=-1)  # per head
        flat = (t.reshape(b, n, -1) for t in (q, k, v))
        return self.c_proj(_attend(*flat, self.heads))


class CrossAttention(nn.Module):
    def __init__(self, width: int, heads: int, qkv_bias: bool) -> None:
        super().__init__()
        self.heads = heads
        self.c_q = nn.Linear(width, width, bias=qkv_bias)
        self.c_kv = nn.Linear(width, 2 * width, bias=qkv_bias)
        self.c_proj = nn.Linear(width, width)

    def forward(self, x: torch.Tensor, data: torch.Tensor) -> torch.Tensor:
        b, m, _ = data.shape
        k, v = self.c_kv(data).view(b, m, self.heads, -1).chunk(2, dim=-1)
        return self.c_proj(
            _attend(self.c_q(x), k.reshape(b, m, -1), v.reshape(b, m, -1), self.heads)
        )


class ResidualAttentionBlock(nn.Module):
    def __init__(self, width: int, heads: int, qkv_bias: bool) -> None:
        super().__init__()
        self.attn = SelfAttention(width, heads, qkv_bias)
        self.ln_1 = nn.LayerNorm(width, eps=LN_EPS)
        self.mlp = MLP(width)
        self.ln_2 = nn.LayerNorm(width, eps=LN_EPS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln_1(x))
        return x + self.mlp(self.ln_2(x))


class ResidualCrossAttentionBlock(nn.Module):
    def __init__(self, width: int, heads: int, qkv_bias: bool) -> None:
        super().__init__()
        self.attn = CrossAttention(width, heads, qkv_bias)
        self.ln_1 = nn.LayerNorm(width, eps=LN_EPS)
        self.ln_2 = nn.LayerNorm(width, eps=LN_EPS)
        self.mlp = MLP(width)
        self.ln_3 = nn.LayerNorm(width, eps=LN_EPS)

    def forward(self, x: torch.Tensor, data: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln_1(x), self.ln_2(data))
        return x + self.mlp(self.ln_3(x))


class Transformer(nn.Module):
    def __init__(self, width: int, heads: int, layers: int, qkv_bias: bool) -> None:
        super().__init__()
        self.resblocks = nn.ModuleList(
            ResidualAttentionBlock(width, heads, qkv_bias) for _ in range(layers)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for block in self.resblocks:
            x = block(x)
        return x


class CrossAttentionEncoder(nn.Module):
    """Points (and their features) -> 1 + num_latents tokens by learned queries."""

    def __init__(self, c: ShapeVAEConfig) -> None:
        super().__init__()
        self.fourier_embedder = FourierEmbedder(c.num_freqs, c.include_pi)
        self.query = nn.Parameter(torch.randn(c.num_latents + 1, c.width) * 0.02)
        self.input_proj = nn.Linear(self.fourier_embedder.out_dim(3) + c.point_feats, c.width)
        self.cross_attn = ResidualCrossAttentionBlock(c.width, c.heads, c.qkv_bias)
        self.self_attn = Transformer(c.width, c.heads, c.num_encoder_layers, c.qkv_bias)
        self.ln_post = nn.LayerNorm(c.width, eps=LN_EPS)

    def forward(self, points: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        data = self.input_proj(torch.cat([self.fourier_embedder(points), feats], dim=-1))
        query = self.query.unsqueeze(0).expand(points.shape[0], -1, -1)
        return self.ln_post(self.self_attn(self.cross_attn(query, data)))


class GeoDecoder(nn.Module):
    """The occupancy decoder: held for the checkpoint's weights, never run by CHARM."""

    def __init__(self, c: ShapeVAEConfig) -> None:
        super().__init__()
        out = FourierEmbedder(c.num_freqs, c.include_pi).out_dim(3)
        self.query_proj = nn.Linear(out, c.width)
        self.cross_attn_decoder = ResidualCrossAttentionBlock(c.width, c.heads, c.qkv_bias)
        self.ln_post = nn.LayerNorm(c.width, eps=LN_EPS)
        self.output_proj = nn.Linear(c.width, 1)


class ShapeModel(nn.Module):
    def __init__(self, c: ShapeVAEConfig) -> None:
        super().__init__()
        self.encoder = CrossAttentionEncoder(c)
        self.pre_kl = nn.Linear(c.width, 2 * c.embed_dim)
        self.post_kl = nn.Linear(c.embed_dim, c.width)
        self.transformer = Transformer(c.width, c.heads, c.num_decoder_layers, c.qkv_bias)
        self.geo_decoder = GeoDecoder(c)


class AlignedShapeModel(nn.Module):
    def __init__(self, c: ShapeVAEConfig) -> None:
        super().__init__()
        self.shape_model = ShapeModel(c)
        self.shape_projection = nn.Parameter(torch.empty(c.width, c.clip_dim))
        nn.init.normal_(self.shape_projection, std=c.width**-0.5)


class _Holder(nn.Module):
    """One level of nesting, as the official ``model.model`` path has it."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.model = inner


class ShapeConditioner(nn.Module):
    """Point cloud (B, N, 6: xyz in [-1, 1], normals) -> the shape head (B, 1, W) and the
    shape tokens (B, L, 2W): the encoder's latents beside their decoding through the
    KL bottleneck's mean and the latent transformer."""

    def __init__(self, c: ShapeVAEConfig) -> None:
        super().__init__()
        self.model = _Holder(AlignedShapeModel(c))

    @property
    def shape_model(self) -> ShapeModel:
        return self.model.model.shape_model

    def forward(self, pc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sm = self.shape_model
        x = sm.encoder(pc[..., :3], pc[..., 3:])
        head, latents = x[:, :1], x[:, 1:]
        mean = sm.pre_kl(latents).chunk(2, dim=-1)[0]  # the posterior's mode
        return head, torch.cat([latents, sm.transformer(sm.post_kl(mean))], dim=-1)
