"""Constrained autoregressive sampling (paper section 3.4.2 and supplementary A).

Batched, KV-cached, one token per step for every sequence of the batch. The rules,
each switchable:
- a card ends when the MOS head fires;
- from a card's 6th point, a point farther than 0.03 from the cubic-spline
  extrapolation of the card so far becomes an MOS instead;
- EOS is honoured only once more than 10 cards exist;
- root verification: a card's first point farther than 0.03 from the input cloud is
  replaced by the first of the 10 most probable xyz combinations within 0.03 (else the
  nearest of them);
- copies (``copy_points``, on by default; 0 turns it off): a card that opens as an
  earlier card of the hairstyle did (its first 6 points, level for level) ends at once
  and is left out, and the next root is drawn at ``copy_temperature``;
- length normalization: a card stops at ``hard_stop`` points; a card of more than
  ``resample_over`` points is resampled to ``resample_to`` by a cubic spline (in the
  output; the model's context keeps the points it generated, so that all sequences of a
  batch stay in step).

The paper's length thresholds (80 / 80 / 100) come from its data, whose cards have 20-60
points. Real VRoid cards run to 124 points in the character frame (a long twin tail),
and a rule that changes true cards is wrong (tests/model/test_oracle.py feeds the true
sequences through every rule): the defaults resample only cards longer than any in the
data and stop at 128, the card-position embedding's size.

The decoding interface a model offers (:class:`model.network.HairTransformer`):
``start(clouds) -> (f, state)``, ``step(state, kinds, levels) -> f``,
``stop_logits(f) -> (mos, eos)``, ``position_logits(f, levels, axes)``,
``width_logits(f, levels)``, ``thickness_logits(f, levels)`` and ``cfg.tokenizer``.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from dataclasses import dataclass

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from model.network import HairTransformer
from model.rules import EVENTS, Rules, SampleConfig
from model.tokenizer import EOS, MOS, POINT, TokenSequence, level_values
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import sample_points

log = logging.getLogger(__name__)

__all__ = [
    "Generated",
    "SampleConfig",
    "card_prefix",
    "generate",
    "quantize_int8",
    "to_hairstyle",
]


@dataclass
class Generated:
    """One generated hairstyle: decoded control points per card."""

    points: np.ndarray  # (p, 3)
    width: np.ndarray  # (p,)
    thickness: np.ndarray  # (p,)
    card_length: np.ndarray  # (c,)
    n_tokens: int
    events: dict
    #: how the sequence ended: "eos" or "max_tokens"
    ended: str = "max_tokens"


def resample_card(values: np.ndarray, n: int) -> np.ndarray:
    """(k, d) values along a card -> (n, d) by a cubic spline over arc-length-free index."""
    t = np.linspace(0.0, 1.0, len(values))
    return CubicSpline(t, values, bc_type="natural")(np.linspace(0.0, 1.0, n))


def _pick(logits: torch.Tensor, cfg: SampleConfig, gen: torch.Generator) -> torch.Tensor:
    """Sample (or argmax at temperature 0) one index per row of (B, V) logits."""
    if cfg.temperature <= 0:
        return logits.argmax(dim=-1)
    logits = logits / cfg.temperature
    if cfg.top_k:
        kth = logits.topk(min(cfg.top_k, logits.shape[-1]), dim=-1).values[:, -1:]
        logits = logits.masked_fill(logits < kth, float("-inf"))
    return torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=gen).squeeze(-1)


@torch.inference_mode()
def generate(
    model: HairTransformer,
    clouds: torch.Tensor,
    cfg: SampleConfig | None = None,
    *,
    input_points: list[np.ndarray] | None = None,
    prefix: list[TokenSequence] | None = None,
) -> list[Generated]:
    """Generate one hairstyle per condition cloud.

    Parameters
    ----------
    clouds : (B, N, 6) float tensor, points and normals fed to the encoder
    input_points : per sample (n, 3) arrays for root verification (default: the clouds)
    prefix : per sample, tokens that follow SOS whatever the model says (teacher
        forcing, e.g. a hairstyle's first true cards; :func:`card_prefix`); the rules'
        events count only the tokens decoded after it
    """
    cfg = cfg or SampleConfig()
    pts_in = input_points or [c[:, :3].float().cpu().numpy() for c in clouds]
    model.eval()
    tok = model.cfg.tokenizer
    device = clouds.device
    b = clouds.shape[0]
    gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
    rules = Rules(b, cfg, tok, [cKDTree(p) for p in pts_in])
    root_cfg = None
    if cfg.root_temperature is not None and cfg.root_temperature != cfg.temperature:
        root_cfg = dataclasses.replace(cfg, temperature=cfg.root_temperature)
    copy_cfg = dataclasses.replace(cfg, temperature=cfg.copy_temperature)
    f, state = model.start(clouds, use_cache=cfg.use_cache, capacity=cfg.max_tokens)
    n_tokens = np.ones(b, dtype=np.int64)  # SOS
    levels = torch.zeros((b, 5), dtype=torch.long, device=device)
    forced_len = np.array([len(q) for q in prefix]) if prefix else None
    forced = np.zeros(0, dtype=np.int64)
    for step in range(cfg.max_tokens - 1):
        if rules.done.all():
            break
        if forced_len is not None:
            forced = np.flatnonzero(step < forced_len)
            events = rules.events[forced].copy()
        mos_l, eos_l = model.stop_logits(f)
        mos_p = torch.sigmoid(mos_l.float()).cpu().numpy()
        eos_p = torch.sigmoid(eos_l.float()).cpu().numpy()
        levels.zero_()
        drawn = []  # (rows, config) drawn otherwise than by cfg
        if root_cfg is not None and rules.opening.any():
            drawn.append((torch.from_numpy(rules.opening).to(device), root_cfg))
        if rules.explore.any():  # the root after a copy (the copy rule)
            rows = torch.from_numpy(rules.explore & rules.opening).to(device)
            drawn.append((rows, copy_cfg))
        for a in range(3):  # x, then y given x, then z given both (the position cascade)
            lg = model.position_logits(f, levels, (a,))[0].float()
            levels[:, a] = _pick(lg, cfg, gen)
            for rows, rc in drawn:
                levels[:, a] = torch.where(rows, _pick(lg, rc, gen), levels[:, a])
        kind = rules.kinds(mos_p, eos_p)
        candidates = functools.partial(root_candidates, model, f, cfg.root_candidates)
        xyz = rules.verify_roots(levels[:, :3].cpu().numpy(), candidates, kind)
        levels[:, :3] = torch.from_numpy(xyz).to(device)
        levels[:, 3] = _pick(model.width_logits(f, levels).float(), cfg, gen)
        levels[:, 4] = _pick(model.thickness_logits(f, levels).float(), cfg, gen)
        lv = levels.cpu().numpy().copy()  # the tensor is reused next step
        kind = rules.spline_stops(lv, kind)
        if len(forced):
            kind[forced] = [prefix[i].kind[step] for i in forced]
            lv[forced] = [prefix[i].levels[step] for i in forced]
            levels[forced] = torch.from_numpy(lv[forced]).to(device)
            rules.events[forced] = events
        n_tokens += ~rules.done
        rules.record(kind, lv)
        kinds = torch.from_numpy(kind).to(device)
        f = model.step(state, kinds, levels * (kinds == POINT)[:, None])
    out = []
    for i in range(b):
        open_card = [rules.current[i]] if rules.current[i] and not rules.copying[i] else []
        cards = rules.cards[i] + open_card
        events = dict(zip(EVENTS, rules.events[i].tolist(), strict=True))
        ended = "eos" if rules.done[i] else "max_tokens"
        out.append(_decode(cards, tok, cfg, int(n_tokens[i]), events, ended))
    return out


def mesh_points(h, n: int, seed: int) -> np.ndarray:
    """``n`` surface points of the card meshes rebuilt from a hairstyle's control points
    (a :class:`Generated` or a :class:`pipeline.dataset.records.Hairstyle`), (n, 3)."""
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    return sample_points(mesh.vertices, mesh.faces, n, seed)


def root_candidates(model, f: torch.Tensor, k: int) -> np.ndarray:
    """(B, k, 3): the k most probable (x, y, z) level combinations of every row, by a beam
    of width k over x, then y, then z: the beam's approximation of the cascade's joint."""
    b = f.shape[0]
    levels = torch.zeros((b, 1, 5), dtype=torch.long, device=f.device)
    score = torch.zeros((b, 1), device=f.device)
    for a in range(3):
        m = levels.shape[1]
        lg = model.position_logits(f.repeat_interleave(m, dim=0), levels.flatten(0, 1), (a,))[0]
        logp = lg.float().log_softmax(-1).view(b, m, -1)
        score, best = (score[..., None] + logp).flatten(1).topk(k, dim=1)
        levels = levels.gather(1, (best // logp.shape[-1])[..., None].expand(-1, -1, 5)).clone()
        levels[:, :, a] = best % logp.shape[-1]
    return levels[:, :, :3].cpu().numpy()


def card_prefix(seq: TokenSequence, n_cards: int) -> TokenSequence:
    """The tokens of a sequence after SOS through its ``n_cards``-th card and the MOS
    that ends it (the whole sequence, EOS included, when it has no more cards)."""
    ends = np.flatnonzero((seq.kind == MOS) | (seq.kind == EOS))
    stop = ends[min(n_cards, len(ends)) - 1] + 1 if n_cards > 0 else 1
    return TokenSequence(seq.kind[1:stop], seq.levels[1:stop])


def _decode(cards, tok, cfg: SampleConfig, n_tokens: int, events: dict, ended: str) -> Generated:
    table = level_values(tok)
    values, lengths = [], []
    for card in cards:
        lv = np.array(card)
        v = np.stack([table[a][lv[:, a]] for a in range(5)], axis=1)
        if cfg.length_norm and len(v) > cfg.resample_over:
            v = resample_card(v, cfg.resample_to)
            v[:, 3:] = np.maximum(v[:, 3:], 0.0)
        values.append(v)
        lengths.append(len(v))
    v = np.concatenate(values) if values else np.zeros((0, 5))
    return Generated(
        v[:, :3], v[:, 3], v[:, 4], np.array(lengths, dtype=np.int64), n_tokens, events, ended
    )


def quantize_int8(model: HairTransformer) -> HairTransformer:
    """Dynamic int8 weights for the linear layers: sampling on a CPU is bound by reading the
    weights once per token, so a quarter of the bytes is about twice the speed."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.ao.quantization.quantize_dynamic(model, {torch.nn.Linear}, dtype=torch.qint8)


def to_hairstyle(g: Generated, *, hairstyle_id: str = "generated", source: str = ""):
    """A :class:`pipeline.dataset.records.Hairstyle` of a generated sample (diamond cards)."""
    from pipeline.dataset.records import Hairstyle, Identity
    from schemas import CardShape

    ident = Identity(hairstyle_id, source, "", np.zeros(3), 1.0, "generated")
    c = len(g.card_length)
    return Hairstyle(
        ident,
        g.card_length,
        [CardShape.DIAMOND] * c,
        np.zeros(c, np.int8),
        g.points,
        g.width,
        g.thickness,
        split="generated",
    )
