"""The CHARM hairstyle transformer (paper sections 3.3-3.4, supplementary C).

    cloud --encoder--> condition tokens --+
    tokens --embeddings--> linear encoder E --+--> causal transformer T --> f_i
    f_i --> D_p --> x, y, z ; [f_i, e_p] --> D_w --> width ; [f_i, e_p, e_w] --> D_t --> thickness
    f_i --> D_mos, D_eos (2-layer MLPs)

Position ``i`` predicts token ``i + 1``; in training the cascade is teacher-forced.

Additions to the paper's network (docs/experiments.md has what each one bought):

- ordinal Fourier features of every attribute's level, added to the control point
  encoder's output (a lookup table alone must learn from scratch that level 200 is next
  to level 201), and ordinal logits, the same idea on the output side;
- the pooled condition added to every token;
- card structure: embeddings of a point's index in its card and of the cards before it;
- a position cascade: y decoded given x, z given x and y, so a multimodal position
  (where the next card's root is) is not the product of three marginals;
- silhouettes (``ModelConfig.silhouettes``): the cloud's occupancy seen along each axis,
  added to the pooled condition (:meth:`HairTransformer.silhouette_features`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from model.condition import Block, PointCloudEncoder, load_pretrained
from model.config import ModelConfig
from model.tokenizer import ATTRIBUTES, EOS, MOS, PAD, POINT, SOS, Piecewise, undiscretize

N_KINDS = 5
#: the card-structure embeddings' sizes: a point's index within its card (cards stop at
#: 100 points when sampled) and the cards before it, larger values share the last row
MAX_CARD_POSITION = 128
MAX_CARD_NUMBER = 256


def card_structure(kind: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, T) kinds -> the index of each point within its card (1 for a card's first
    point, 0 on SOS / MOS / EOS) and the number of MOS up to each token, both (B, T)."""
    t = torch.arange(kind.shape[1], device=kind.device).expand_as(kind)
    boundary = (kind == SOS) | (kind == MOS)
    last = torch.where(boundary, t, torch.full_like(t, -1)).cummax(dim=1).values
    position = torch.where(kind == POINT, t - last, torch.zeros_like(t))
    return position, (kind == MOS).long().cumsum(dim=1)


@dataclass
class Batch:
    """A padded batch (right padding, kind PAD)."""

    cloud: torch.Tensor  # (B, N, 6) float
    kind: torch.Tensor  # (B, T) long
    levels: torch.Tensor  # (B, T, 5) long

    def to(self, device) -> Batch:
        return Batch(self.cloud.to(device), self.kind.to(device), self.levels.to(device))

    @property
    def n_points(self) -> int:
        """Control-point tokens in the batch."""
        return int((self.kind == POINT).sum())


@dataclass(frozen=True)
class LossWeights:
    """How the loss is formed (training config)."""

    mos_pos_weight: float
    eos_pos_weight: float


def _mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.GELU(), nn.Linear(hidden, out))


class Decoder(nn.Module):
    """A 2-layer MLP decoder of one attribute's level logits.

    With ``n_frequencies`` the logits also get an ordinal term: the hidden layer is
    projected onto the attribute's Fourier features, ``z . phi(level)``, so pointing at a
    value is one vector, whatever level it falls on (a free output row per level must
    learn each level's place on its own).
    """

    def __init__(self, inp: int, hidden: int, n_levels: int, n_frequencies: int = 0):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(inp, hidden), nn.Linear(hidden, n_levels)
        self.ordinal = None
        if n_frequencies:
            self.register_buffer("phi", ordinal_features(n_levels, n_frequencies), persistent=False)
            self.ordinal = nn.Linear(hidden, 2 * n_frequencies, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.gelu(self.fc1(x))
        out = self.fc2(h)
        return out if self.ordinal is None else out + self.ordinal(h) @ self.phi.T


def ordinal_features(n_levels: int, n_frequencies: int) -> torch.Tensor:
    """(n_levels, 2F) sin and cos of ``2^k pi u`` for u = (level + 0.5) / n_levels."""
    u = (torch.arange(n_levels, dtype=torch.float32) + 0.5) / n_levels
    ang = u[:, None] * (2.0 ** torch.arange(n_frequencies, dtype=torch.float32)) * math.pi
    return torch.cat([ang.sin(), ang.cos()], dim=-1)


def silhouette_edges(axis: Piecewise, cells: int) -> torch.Tensor:
    """The ``cells - 1`` inner boundaries of ``cells`` equal runs of an axis's levels: the
    lower edge of each run's first level, so that a value falls in the cell of the level
    :func:`~model.tokenizer.discretize` gives it (with ``bucketize(right=True)``)."""
    first = (np.arange(1, cells) * axis.n_levels) // cells
    return torch.from_numpy(undiscretize(first, **asdict(axis), at=0.0)).float()


class HairTransformer(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        n_levels = cfg.tokenizer.n_levels
        a = cfg.attr_dim
        self.n_levels = n_levels
        self.attr_embed = nn.ModuleList(nn.Embedding(n, a) for n in n_levels)
        self.point_encoder = nn.Linear(5 * a, cfg.d_model)  # E: linear control-point encoder
        if cfg.ordinal_frequencies:
            for name, n in zip(ATTRIBUTES, n_levels, strict=True):
                self.register_buffer(
                    f"ordinal_{name}",
                    ordinal_features(n, cfg.ordinal_frequencies),
                    persistent=False,
                )
            self.ordinal_proj = nn.Linear(5 * 2 * cfg.ordinal_frequencies, cfg.d_model)
        self.kind_embed = nn.Embedding(N_KINDS, cfg.d_model)
        self.card_position_embed = nn.Embedding(MAX_CARD_POSITION, cfg.d_model)
        self.card_number_embed = nn.Embedding(MAX_CARD_NUMBER, cfg.d_model)
        n_cond = cfg.condition.n_latents
        self.pos_embed = nn.Embedding(n_cond + cfg.tokenizer.max_length, cfg.d_model)
        self.condition = PointCloudEncoder(cfg.condition)
        self.cond_proj = nn.Linear(cfg.condition.width, cfg.d_model)
        self.cond_global = nn.Linear(cfg.condition.width, cfg.d_model)
        if cfg.silhouettes:
            for name in ATTRIBUTES[:3]:
                self.register_buffer(
                    f"silhouette_edges_{name}",
                    silhouette_edges(cfg.tokenizer.attribute(name), cfg.silhouettes),
                    persistent=False,
                )
            self.silhouette_proj = nn.Linear(3 * cfg.silhouettes**2, cfg.d_model)
        self.blocks = nn.ModuleList(
            Block(cfg.d_model, cfg.n_heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.n_layers)
        )
        self.ln_f = nn.LayerNorm(cfg.d_model)
        h = cfg.decoder_hidden
        ordf = cfg.ordinal_frequencies
        # the position cascade: x from f, y from f and x, z from f, x and y
        self.dec_p = nn.ModuleList(
            Decoder(cfg.d_model + i * a, h, n_levels[i], ordf) for i in range(3)
        )
        self.dec_w = Decoder(cfg.d_model + 3 * a, h, n_levels[3], ordf)
        self.dec_t = Decoder(cfg.d_model + 4 * a, h, n_levels[4], ordf)
        self.mos_head = _mlp(cfg.d_model, h, 1)
        self.eos_head = _mlp(cfg.d_model, h, 1)
        self.apply(self._init)
        # residual branches start small, so the stream is the embeddings at first (GPT-2)
        for block in self.blocks:
            for proj in (block.attn.out, block.mlp[-1]):
                nn.init.normal_(proj.weight, std=0.02 / math.sqrt(2 * cfg.n_layers))
        if cfg.silhouettes:  # zero at first: the stream starts as it would without them
            nn.init.zeros_(self.silhouette_proj.weight)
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
        self,
        kind: torch.Tensor,
        levels: torch.Tensor,
        offset: int = 0,
        glob: torch.Tensor | None = None,
        structure: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """(B, T) kinds + (B, T, 5) levels -> (B, T, C) inputs, positions from ``offset``;
        ``glob`` (B, C), the pooled condition, is added to every token when given.
        ``structure``: the tokens' :func:`card_structure` when they do not start the
        sequence (incremental decoding), else it is computed from ``kind``."""
        is_point = (kind == POINT).unsqueeze(-1)
        h = self.point_encoder(self.embed_attrs(levels))
        if self.cfg.ordinal_frequencies:
            feats = [
                getattr(self, f"ordinal_{n}")[levels[..., i]] for i, n in enumerate(ATTRIBUTES)
            ]
            h = h + self.ordinal_proj(torch.cat(feats, dim=-1))
        h = h * is_point + self.kind_embed(kind)
        n_cond = self.cfg.condition.n_latents
        pos = torch.arange(offset, offset + kind.shape[1], device=kind.device) + n_cond
        h = h + self.pos_embed(pos)
        position, number = structure if structure is not None else card_structure(kind)
        h = h + self.card_position_embed(position.clamp(max=MAX_CARD_POSITION - 1))
        h = h + self.card_number_embed(number.clamp(max=MAX_CARD_NUMBER - 1))
        return h if glob is None else h + glob[:, None]

    @torch.no_grad()
    def silhouette_features(self, cloud: torch.Tensor) -> torch.Tensor:
        """(B, N, 6) cloud -> (B, 3 G^2): whether any point falls in each cell of the
        cloud's projections onto the (y, z), (x, z) and (x, y) planes, G cells a side, the
        cells equal runs of the tokenizer's levels (fine where the levels are fine)."""
        g = self.cfg.silhouettes
        cells = [
            torch.bucketize(
                cloud[..., i].float().contiguous(),
                getattr(self, f"silhouette_edges_{a}"),
                right=True,
            )
            for i, a in enumerate(ATTRIBUTES[:3])
        ]  # (B, N) each, in [0, g)
        out = []
        for a, b in ((1, 2), (0, 2), (0, 1)):  # seen along x, along y, along z
            flat = cells[a] * g + cells[b]
            occ = torch.zeros(cloud.shape[0], g * g, device=cloud.device)
            out.append(occ.scatter_(1, flat, 1.0))
        return torch.cat(out, dim=-1)

    def encode_condition(self, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 6) -> (B, L, C) condition tokens with their positions, and the pooled
        condition (B, C) added to every token."""
        latents = self.condition(cloud)
        cond = self.cond_proj(latents)
        pos = torch.arange(cond.shape[1], device=cloud.device)
        glob = self.cond_global(latents.mean(1))
        if self.cfg.silhouettes:
            glob = glob + self.silhouette_proj(self.silhouette_features(cloud).to(cond.dtype))
        return cond + self.pos_embed(pos), glob

    def run_blocks(self, x: torch.Tensor, caches: list[dict] | None = None) -> torch.Tensor:
        for i, block in enumerate(self.blocks):
            x = block(x, causal=True, cache=None if caches is None else caches[i])
        return self.ln_f(x)

    # ------------------------------------------------------------------ heads

    def position_logits(
        self, f: torch.Tensor, levels: torch.Tensor | None = None, axes=(0, 1, 2)
    ) -> list[torch.Tensor]:
        """The logits of the position ``axes`` (of x, y, z), each axis decoded given the
        levels of the axes before it in ``levels`` (..., >= 2; unread for x alone)."""
        return [
            self.dec_p[i](f if i == 0 else torch.cat([f, self.embed_attrs(levels, i)], dim=-1))
            for i in axes
        ]

    def width_logits(self, f: torch.Tensor, pos_levels: torch.Tensor) -> torch.Tensor:
        return self.dec_w(torch.cat([f, self.embed_attrs(pos_levels, 3)], dim=-1))

    def thickness_logits(self, f: torch.Tensor, pw_levels: torch.Tensor) -> torch.Tensor:
        return self.dec_t(torch.cat([f, self.embed_attrs(pw_levels, 4)], dim=-1))

    def stop_logits(self, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """MOS and EOS logits, (...,) each."""
        return self.mos_head(f).squeeze(-1), self.eos_head(f).squeeze(-1)

    # ------------------------------------------------------------------ training pass

    def forward(self, batch: Batch, weights: LossWeights):
        """Teacher-forced pass.

        Returns
        -------
        logits : dict of tensors over the hairstyle positions that predict a next token
        loss : scalar tensor, CE(attributes) + BCE(EOS) + BCE(MOS); parts in ``logits["parts"]``
        """
        cond, glob = self.encode_condition(batch.cloud)  # (B, L, C), (B, C)
        tok = self.embed_tokens(batch.kind, batch.levels, glob=glob)  # (B, T, C)
        x = self.run_blocks(torch.cat([cond, tok], dim=1))
        f = x[:, cond.shape[1] : -1]  # (B, T-1, C): position i predicts token i+1
        nxt_kind = batch.kind[:, 1:]
        nxt = batch.levels[:, 1:]
        valid = (nxt_kind != PAD) & (batch.kind[:, :-1] != PAD)
        point = (nxt_kind == POINT) & valid
        fp = f[point]  # (P, C)
        tp = nxt[point]  # (P, 5)
        heads = [
            *self.position_logits(fp, tp),
            self.width_logits(fp, tp),
            self.thickness_logits(fp, tp),
        ]
        heads = [lg.float() for lg in heads]
        logps = [lg.log_softmax(-1) for lg in heads]
        hard = [-lp.gather(1, tp[:, i : i + 1]).mean() for i, lp in enumerate(logps)]
        mos_logit, eos_logit = self.stop_logits(f[valid])
        mos_t = (nxt_kind[valid] == MOS).float()
        eos_t = (nxt_kind[valid] == EOS).float()
        mos = F.binary_cross_entropy_with_logits(
            mos_logit.float(),
            mos_t,
            pos_weight=torch.tensor(weights.mos_pos_weight, device=f.device),
        )
        eos = F.binary_cross_entropy_with_logits(
            eos_logit.float(),
            eos_t,
            pos_weight=torch.tensor(weights.eos_pos_weight, device=f.device),
        )
        loss = sum(hard) + mos + eos
        logits = {
            **dict(zip(ATTRIBUTES, heads, strict=True)),
            "mos": mos_logit,
            "eos": eos_logit,
            "parts": {
                "ce": sum(hard).detach(),
                **{f"ce_{a}": h.detach() for a, h in zip(ATTRIBUTES, hard, strict=True)},
                "mos": mos.detach(),
                "eos": eos.detach(),
            },
        }
        return logits, loss

    # ------------------------------------------------------------------ incremental decoding

    def start(
        self,
        cloud: torch.Tensor,
        *,
        use_cache: bool = True,
        capacity: int | None = None,
    ):
        """Condition + SOS through the transformer; returns (f of SOS, decoding state).

        ``capacity``: tokens the KV cache is sized for (default: the maximum length).
        """
        b = cloud.shape[0]
        cond, glob = self.encode_condition(cloud)
        kind = torch.full((b, 1), SOS, dtype=torch.long, device=cloud.device)
        levels = torch.zeros((b, 1, 5), dtype=torch.long, device=cloud.device)
        cap = cond.shape[1] + (capacity or self.cfg.tokenizer.max_length)
        state = {
            "cond": cond,
            "glob": glob,
            "kind": [kind],
            "levels": [levels],
            "t": 1,
            # card_structure of the last token: SOS starts at point 0 of card 0
            "card_position": torch.zeros(b, dtype=torch.long, device=cloud.device),
            "card_number": torch.zeros(b, dtype=torch.long, device=cloud.device),
            "caches": [{"capacity": cap} for _ in self.blocks] if use_cache else None,
        }
        x = self.run_blocks(
            torch.cat([cond, self.embed_tokens(kind, levels, glob=glob)], dim=1),
            state["caches"],
        )
        return x[:, -1], state

    def step(self, state: dict, kind: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
        """Append one token per sequence ((B,) kinds, (B, 5) levels); returns its f, (B, C)."""
        t = state["t"]
        state["t"] = t + 1
        is_point = kind == POINT
        position = torch.where(is_point, state["card_position"] + 1, 0)
        number = state["card_number"] + (kind == MOS).long()
        state["card_position"], state["card_number"] = position, number
        if state["caches"] is not None:
            x = self.embed_tokens(
                kind[:, None],
                levels[:, None],
                offset=t,
                glob=state["glob"],
                structure=(position[:, None], number[:, None]),
            )
            return self.run_blocks(x, state["caches"])[:, -1]
        state["kind"].append(kind[:, None])
        state["levels"].append(levels[:, None])
        kinds, lv = torch.cat(state["kind"], dim=1), torch.cat(state["levels"], dim=1)
        emb = self.embed_tokens(kinds, lv, glob=state["glob"])
        x = torch.cat([state["cond"], emb], dim=1)
        return self.run_blocks(x)[:, -1]


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
