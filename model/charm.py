"""The official CHARM network (``HairTransformerDiscrete``), written anew.

Point cloud -> frozen Michelangelo encoder (:mod:`model.michelangelo`), 1 + L shape tokens
projected to the model width; hair tokens (one per control point: x, y, z, width,
thickness as piecewise bins, embedded and projected) behind an SOS; the sequence
[shape tokens | SOS | hair tokens] through GateLoop layers (``gateloop-transformer``) and
an x-transformers ``Decoder``; heads for the three axes, then width given the position,
then thickness given both, and MOS / EOS. Parameter names are the official ones, so the
released ``charm.safetensors`` loads with ``strict=True``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from gateloop_transformer.simplified_gate_loop import SimpleGateLoopLayer
from torch import nn
from x_transformers import Decoder

from model.charm_config import PAD_ID, PIECEWISE, SPLIT_ID, CharmConfig
from model.michelangelo import ShapeConditioner
from model.tokenizer import Piecewise

__all__ = [
    "PAD_ID",
    "PIECEWISE",
    "SPLIT_ID",
    "CharmConfig",
    "CharmNetwork",
    "discretize",
    "undiscretize",
]

#: distance (in bins) within which a value counts as on a bin border
BORDER_TOLERANCE = 1e-4


def discretize(values: torch.Tensor, p: Piecewise) -> torch.Tensor:
    """Official bins: ``round(frac * n - 0.5) + offset`` (torch.round, half to even), the
    upper range winning on a border; pad and MOS rows (-1, -2, -3) take the range start.
    Unlike the official function the input is left as it was.

    Worked values for width (0, 0.03, 0.1) / (64, 64): 0.0 -> 0, 0.0299 -> 63, 0.03 -> 64
    (the upper range), and 0.1 -> 128, one past the last bin, as there.
    """
    v = values.clone()
    v[(v == -1) | (v == -2) | (v == -3)] = p.edges[0]
    out = torch.zeros(v.shape, dtype=torch.long, device=v.device)
    offset = 0
    for lo, hi, n in zip(p.edges[:-1], p.edges[1:], p.levels, strict=True):
        inside = (v >= lo) & (v <= hi)
        x = (v - lo) / (hi - lo) * n - 0.5
        # a value on a bin border is a tie, whatever float32 made of the decimal: the
        # official bins of 0.24 in (0, 0.3) / 160 and of 0.01 in (0, 0.02) / 64 are the
        # upper ones, where float32 arithmetic gives 127.499992 and 31.499999
        half = torch.floor(x) + 0.5
        x = torch.where((x - half).abs() < BORDER_TOLERANCE, half, x)
        out = torch.where(inside, torch.round(x).long() + offset, out)
        offset += n
    return out


def undiscretize(index: torch.Tensor, p: Piecewise) -> torch.Tensor:
    """The centre of each bin (float32)."""
    out = torch.zeros(index.shape, dtype=torch.float32, device=index.device)
    offset = 0
    for lo, hi, n in zip(p.edges[:-1], p.edges[1:], p.levels, strict=True):
        inside = (index >= offset) & (index < offset + n)
        centre = (index - offset).float().add(0.5).div(n).mul(hi - lo).add(lo)
        out = torch.where(inside, centre, out)
        offset += n
    return out


class GateLoopBlock(nn.Module):
    """Residual GateLoop layers: the only part of the network that carries order."""

    def __init__(self, dim: int, depth: int, use_heinsen: bool) -> None:
        super().__init__()
        self.gateloops = nn.ModuleList(
            SimpleGateLoopLayer(dim, use_heinsen=use_heinsen) for _ in range(depth)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.gateloops:
            x = x + layer(x)
        return x


def _head(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, out))


class CharmNetwork(nn.Module):
    """``HairTransformerDiscrete`` of the official code, parameter for parameter."""

    def __init__(self, cfg: CharmConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d, vae = cfg.dim, cfg.shape_vae
        self.sos_token = nn.Parameter(torch.randn(1, d))
        self.mos_token = nn.Parameter(torch.randn(1, d))
        self.eos_token = nn.Parameter(torch.randn(1, d))
        n_xyz = cfg.translation_x.n_levels
        if not cfg.translation_y.n_levels == cfg.translation_z.n_levels == n_xyz:
            raise ValueError("the three axes share one embedding: give them equal bin counts")
        et, ew, eth = cfg.dim_translation_embed, cfg.dim_width_embed, cfg.dim_thickness_embed
        self.translation_embed = nn.Embedding(n_xyz, et)
        self.width_embed = nn.Embedding(cfg.width.n_levels, ew)
        self.thickness_embed = nn.Embedding(cfg.thickness.n_levels, eth)
        self.project_in = nn.Linear(3 * et + ew + eth, d)
        self.conditioner = ShapeConditioner(vae)
        self.conditioner.requires_grad_(False)
        self.to_cond_dim = nn.Linear(2 * vae.width, d)
        self.to_cond_dim_head = nn.Linear(vae.width, d)
        self.coarse_gateloop_block = GateLoopBlock(
            d, cfg.coarse_pre_gateloop_depth, cfg.gateloop_use_heinsen
        )
        self.decoder = Decoder(
            dim=d,
            depth=cfg.attn_depth,
            heads=cfg.attn_heads,
            attn_dim_head=cfg.attn_dim_head,
            attn_flash=True,
            attn_num_mem_kv=cfg.attn_num_mem_kv,
            ff_glu=True,
        )
        self.to_mos_logits = _head(d, d, 1)
        self.to_eos_logits = _head(d, d, 1)
        self.to_translation_logits = _head(d, d, 3 * n_xyz)
        self.to_width_logits = _head(d + 3 * et, d, cfg.width.n_levels)
        self.to_thickness_logits = _head(d + 3 * et + ew, d, cfg.thickness.n_levels)

    def train(self, mode: bool = True) -> CharmNetwork:
        super().train(mode)
        self.conditioner.eval()  # frozen, and always in eval mode, as the official load_model
        return self

    # -- the pieces ---------------------------------------------------------------------

    def embed_pc(self, pc: torch.Tensor) -> torch.Tensor:
        """(B, N, 6) cloud -> (B, 1 + L, dim) condition prefix."""
        with torch.no_grad():
            head, tokens = self.conditioner(pc)
        return torch.cat([self.to_cond_dim_head(head), self.to_cond_dim(tokens)], dim=1)

    def bins(self, translation, width, thickness) -> tuple[torch.Tensor, ...]:
        c = self.cfg
        xyz = torch.stack(
            [
                discretize(translation[..., i], p)
                for i, p in enumerate((c.translation_x, c.translation_y, c.translation_z))
            ],
            dim=-1,
        )
        return xyz, discretize(width, c.width), discretize(thickness, c.thickness)

    def embed_tokens(self, xyz, w, t) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Bins -> (B, L, dim) tokens, and the (B, L, 3E) / (B, L, E) embeddings the width
        and thickness heads read."""
        e_xyz = self.translation_embed(xyz).flatten(-2)  # (B, L, 3E)
        e_w = self.width_embed(w)
        e_t = self.thickness_embed(t)
        return self.project_in(torch.cat([e_xyz, e_w, e_t], dim=-1)), e_xyz, e_w

    def hidden(self, pc_embed: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """[condition | SOS | tokens] through GateLoop and the decoder: (B, L + 1, dim)
        at SOS and the tokens."""
        b = tokens.shape[0]
        sos = self.sos_token.expand(b, 1, -1)
        x = self.coarse_gateloop_block(torch.cat([pc_embed, sos, tokens], dim=1))
        return self.decoder(x)[:, pc_embed.shape[1] :]

    def extend(self, x: torch.Tensor, cache=None) -> tuple[torch.Tensor, tuple]:
        """The hidden state after new inputs ``x`` (B, k, dim), given the cache of the
        inputs before them (None: ``x`` is all of it); returns (B, 1, dim) and the cache.
        GateLoop carries its scan state, the decoder its keys and values."""
        loops, attn = cache if cache is not None else (None, None)
        states = []
        for i, layer in enumerate(self.coarse_gateloop_block.gateloops):
            out, state = layer(x, cache=None if loops is None else loops[i], return_cache=True)
            states.append(state)
            x = x + out
        h, attn = self.decoder(x, cache=attn, return_hiddens=True)
        return h[:, -1:], (states, attn)

    def heads(self, h, e_xyz, e_w) -> dict[str, torch.Tensor]:
        b, n = h.shape[:2]
        return {
            "translation": self.to_translation_logits(h).view(b, n, 3, -1),
            "width": self.to_width_logits(torch.cat([h, e_xyz], -1)).view(b, n, 1, -1),
            "thickness": self.to_thickness_logits(torch.cat([h, e_xyz, e_w], -1)).view(b, n, 1, -1),
            "mos": self.to_mos_logits(h).squeeze(-1),
            "eos": self.to_eos_logits(h).squeeze(-1),
        }

    # -- training -----------------------------------------------------------------------

    def forward(self, translation, width, thickness, pc, *, reduction: str = "mean"):
        """Official batch (split rows -2, pad rows -1) -> (total loss, parts, logits)."""
        c = self.cfg
        b, n = width.shape
        is_mos = translation[..., 0] == SPLIT_ID
        not_pad = translation[..., 0] != PAD_ID  # the official ``not_eos`` mask
        xyz, w, t = self.bins(translation, width, thickness)
        tokens, e_xyz, e_w = self.embed_tokens(xyz, w, t)
        tokens = torch.where(is_mos[..., None], self.mos_token, tokens) * not_pad[..., None]
        # the EOS goes right after the last token, where there is room for it
        length = not_pad.sum(1)
        at_eos = torch.arange(n, device=length.device)[None] == length[:, None]
        tokens = torch.where(at_eos[..., None], self.eos_token, tokens)
        h = self.hidden(self.embed_pc(pc), tokens)  # (B, n + 1, dim)
        pad = torch.zeros(b, 1, e_xyz.shape[-1], dtype=h.dtype, device=h.device)
        logits = self.heads(
            h,
            torch.cat([e_xyz, pad], 1),
            torch.cat([e_w, pad[..., : e_w.shape[-1]]], 1),
        )
        real = (~is_mos & not_pad).float()
        parts = {
            "translation": _masked(
                F.cross_entropy(
                    logits["translation"][:, :n].flatten(0, 2), xyz.flatten(), reduction="none"
                )
                .view(b, n, 3)
                .mean(-1),
                real,
                reduction,
            ),
            "width": _masked(_ce(logits["width"][:, :n], w), real, reduction),
            "thickness": _masked(_ce(logits["thickness"][:, :n], t), real, reduction),
        }
        mos_bce = F.binary_cross_entropy_with_logits(
            logits["mos"][:, :n],
            is_mos.float(),
            reduction="none",
            pos_weight=torch.tensor(c.mos_pos_weight, device=h.device),
        )
        parts["mos"] = _masked(mos_bce, not_pad.float(), reduction)
        steps = torch.arange(n + 1, device=h.device)
        eos_target = (steps[None] == length[:, None]).float()
        eos_bce = F.binary_cross_entropy_with_logits(
            logits["eos"],
            eos_target,
            reduction="none",
            pos_weight=torch.tensor(c.eos_pos_weight, device=h.device),
        )
        parts["eos"] = _masked(eos_bce, (steps[None] <= length[:, None]).float(), reduction)
        weights = dict(c.loss_weight)
        total = sum(weights[k] * v for k, v in parts.items())
        return total, parts, logits


def _ce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(B, L, 1, K) logits, (B, L) targets -> (B, L) cross-entropies."""
    b, n = target.shape
    return F.cross_entropy(logits.flatten(0, 2), target.flatten(), reduction="none").view(b, n)


def _masked(values: torch.Tensor, mask: torch.Tensor, reduction: str) -> torch.Tensor:
    """Mean over the masked positions: of the whole batch ('mean') or per row ('none')."""
    if reduction == "mean":
        return (values * mask).sum() / mask.sum()
    return (values * mask).sum(1) / mask.sum(1)
