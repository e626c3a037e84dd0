"""The CHARM hairstyle transformer (paper sections 3.3-3.4, supplementary C).

    cloud --encoder--> condition tokens --+
    tokens --embeddings--> linear encoder E --+--> causal transformer T --> f_i
    f_i --> D_p --> x, y, z ; [f_i, e_p] --> D_w --> width ; [f_i, e_p, e_w] --> D_t --> thickness
    f_i --> MOS head, EOS head

Position ``i`` predicts token ``i + 1``. In training the cascade is teacher-forced with the
ground-truth position and width.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from model.condition import Block, PointCloudEncoder, load_pretrained
from model.config import ModelConfig
from model.tokenizer import EOS, MOS, PAD, POINT

N_KINDS = 5


@dataclass
class Batch:
    """A padded batch (right padding, kind PAD)."""

    cloud: torch.Tensor  # (B, N, 6) float
    kind: torch.Tensor  # (B, T) long
    levels: torch.Tensor  # (B, T, 5) long

    def to(self, device) -> Batch:
        return Batch(self.cloud.to(device), self.kind.to(device), self.levels.to(device))


def _mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.GELU(), nn.Linear(hidden, out))


class HairTransformer(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        n_levels = cfg.tokenizer.n_levels
        a = cfg.attr_dim
        self.attr_embed = nn.ModuleList(nn.Embedding(n, a) for n in n_levels)
        self.point_encoder = nn.Linear(5 * a, cfg.d_model)  # E: linear control-point encoder
        self.kind_embed = nn.Embedding(N_KINDS, cfg.d_model)
        n_cond = cfg.condition.n_latents
        self.pos_embed = nn.Embedding(n_cond + cfg.tokenizer.max_length, cfg.d_model)
        self.condition = PointCloudEncoder(cfg.condition)
        self.cond_proj = nn.Linear(cfg.condition.width, cfg.d_model)
        self.blocks = nn.ModuleList(
            Block(cfg.d_model, cfg.n_heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.n_layers)
        )
        self.ln_f = nn.LayerNorm(cfg.d_model)
        h = cfg.decoder_hidden
        self.n_levels = n_levels
        self.dec_p = _mlp(cfg.d_model, h, sum(n_levels[:3]))
        self.dec_w = _mlp(cfg.d_model + 3 * a, h, n_levels[3])
        self.dec_t = _mlp(cfg.d_model + 4 * a, h, n_levels[4])
        self.mos_head = nn.Linear(cfg.d_model, 1)
        self.eos_head = nn.Linear(cfg.d_model, 1)
        self.apply(self._init)
        if cfg.condition.pretrained:  # after the initialization, which would overwrite it
            load_pretrained(self.condition, cfg.condition.pretrained)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)

    # ------------------------------------------------------------------ embeddings

    def embed_attrs(self, levels: torch.Tensor, upto: int = 5) -> torch.Tensor:
        """Concatenated attribute embeddings of the first ``upto`` attributes, (..., upto*a)."""
        return torch.cat([self.attr_embed[i](levels[..., i]) for i in range(upto)], dim=-1)

    def embed_tokens(
        self, kind: torch.Tensor, levels: torch.Tensor, offset: int = 0
    ) -> torch.Tensor:
        """(B, T) kinds + (B, T, 5) levels -> (B, T, C) inputs, positions from ``offset``."""
        is_point = (kind == POINT).unsqueeze(-1)
        h = self.point_encoder(self.embed_attrs(levels)) * is_point
        h = h + self.kind_embed(kind)
        n_cond = self.cfg.condition.n_latents
        pos = torch.arange(offset, offset + kind.shape[1], device=kind.device) + n_cond
        return h + self.pos_embed(pos)

    def encode_condition(self, cloud: torch.Tensor) -> torch.Tensor:
        """(B, N, 6) -> (B, L, C) condition tokens with their positions."""
        cond = self.cond_proj(self.condition(cloud))
        pos = torch.arange(cond.shape[1], device=cloud.device)
        return cond + self.pos_embed(pos)

    def run_blocks(self, x: torch.Tensor, caches: list[dict] | None = None) -> torch.Tensor:
        for i, block in enumerate(self.blocks):
            x = block(x, causal=True, cache=None if caches is None else caches[i])
        return self.ln_f(x)

    # ------------------------------------------------------------------ heads

    def position_logits(self, f: torch.Tensor) -> list[torch.Tensor]:
        return list(self.dec_p(f).split(list(self.n_levels[:3]), dim=-1))

    def width_logits(self, f: torch.Tensor, pos_levels: torch.Tensor) -> torch.Tensor:
        return self.dec_w(torch.cat([f, self.embed_attrs(pos_levels, 3)], dim=-1))

    def thickness_logits(self, f: torch.Tensor, pw_levels: torch.Tensor) -> torch.Tensor:
        return self.dec_t(torch.cat([f, self.embed_attrs(pw_levels, 4)], dim=-1))

    # ------------------------------------------------------------------ training pass

    def forward(self, batch: Batch, *, mos_pos_weight: float = 1.0, eos_pos_weight: float = 1.0):
        """Teacher-forced pass.

        Returns
        -------
        logits : dict of tensors over the hairstyle positions that predict a next token
        loss : scalar tensor, CE(attributes) + BCE(EOS) + BCE(MOS); parts in ``logits["parts"]``
        """
        cond = self.encode_condition(batch.cloud)  # (B, L, C)
        tok = self.embed_tokens(batch.kind, batch.levels)  # (B, T, C)
        x = self.run_blocks(torch.cat([cond, tok], dim=1))
        f = x[:, cond.shape[1] : -1]  # (B, T-1, C): position i predicts token i+1
        nxt_kind = batch.kind[:, 1:]
        nxt = batch.levels[:, 1:]
        valid = (nxt_kind != PAD) & (batch.kind[:, :-1] != PAD)
        point = nxt_kind == POINT
        fp = f[point]  # (P, C)
        tp = nxt[point]  # (P, 5)
        px, py, pz = self.position_logits(fp)
        pw = self.width_logits(fp, tp)
        pt = self.thickness_logits(fp, tp)
        ce = sum(F.cross_entropy(lg, tp[:, i]) for i, lg in enumerate((px, py, pz, pw, pt)))
        fv = f[valid]
        mos_logit = self.mos_head(fv).squeeze(-1)
        eos_logit = self.eos_head(fv).squeeze(-1)
        mos_t = (nxt_kind[valid] == MOS).float()
        eos_t = (nxt_kind[valid] == EOS).float()
        mos = F.binary_cross_entropy_with_logits(
            mos_logit, mos_t, pos_weight=torch.tensor(mos_pos_weight, device=f.device)
        )
        eos = F.binary_cross_entropy_with_logits(
            eos_logit, eos_t, pos_weight=torch.tensor(eos_pos_weight, device=f.device)
        )
        loss = ce + mos + eos
        logits = {
            "x": px,
            "y": py,
            "z": pz,
            "width": pw,
            "thickness": pt,
            "mos": mos_logit,
            "eos": eos_logit,
            "parts": {"ce": ce.detach(), "mos": mos.detach(), "eos": eos.detach()},
        }
        return logits, loss

    # ------------------------------------------------------------------ incremental decoding

    def start(self, cloud: torch.Tensor, *, use_cache: bool = True, capacity: int | None = None):
        """Condition + SOS through the transformer; returns (f of SOS, decoding state).

        ``capacity``: tokens the KV cache is sized for (default: the maximum length).
        """
        b = cloud.shape[0]
        cond = self.encode_condition(cloud)
        kind = torch.full((b, 1), 2, dtype=torch.long, device=cloud.device)  # SOS
        levels = torch.zeros((b, 1, 5), dtype=torch.long, device=cloud.device)
        state = {
            "cond": cond,
            "kind": kind,
            "levels": levels,
            "caches": [{} for _ in self.blocks] if use_cache else None,
        }
        x = self.run_blocks(
            torch.cat([cond, self.embed_tokens(kind, levels)], dim=1), state["caches"]
        )
        return x[:, -1], state

    def step(self, state: dict, kind: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
        """Append one token per sequence ((B,) kinds, (B, 5) levels); returns its f, (B, C)."""
        state["kind"] = torch.cat([state["kind"], kind[:, None]], dim=1)
        state["levels"] = torch.cat([state["levels"], levels[:, None]], dim=1)
        t = state["kind"].shape[1]
        if state["caches"] is not None:
            x = self.embed_tokens(kind[:, None], levels[:, None], offset=t - 1)
            return self.run_blocks(x, state["caches"])[:, -1]
        x = torch.cat([state["cond"], self.embed_tokens(state["kind"], state["levels"])], dim=1)
        return self.run_blocks(x)[:, -1]


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
