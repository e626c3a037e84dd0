"""Generation with the official CHARM network, as the official ``generate`` and ``infer.py``.

One hairstyle at a time (the official code takes a batch of one). Each step reads the
hidden state after the sequence so far and picks, in turn, the three axes, the width given
them and the thickness given both; temperature 0 is argmax, else a top-k sample (k a tenth
of the bins, as the official ``top_k_2``). Then the official rules:

- MOS when its probability exceeds one half; then, once the strand holds more than 5
  points counting the new one, a cubic spline through the strand so far (parameter
  0..1) evaluated at 1 + 1/n: a new point more than 0.03 from it becomes a MOS;
- EOS when its probability exceeds one half, once 10 MOS have been counted. As there, the
  step of the EOS and the one after it are returned, masked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.interpolate import CubicSpline

from model.charm import CharmNetwork, undiscretize

#: the official continuity rule: strand length (counting the new point) above which it
#: applies, and the distance beyond which a point becomes a MOS
SPLINE_FROM = 5
SPLINE_THRESHOLD = 0.03
#: MOS to count before an EOS is taken
EOS_AFTER_MOS = 10
#: share of the bins the top-k filter keeps (official ``top_k_2``, frac_num_tokens)
TOP_K_FRACTION = 0.1


@dataclass(frozen=True)
class Generated:
    """Per step: translation (T, 3), width (T,), thickness (T,), MOS flags (T,) and
    the not-EOS mask (T,); MOS rows hold the range starts and 0, EOS rows -1."""

    translation: np.ndarray
    width: np.ndarray
    thickness: np.ndarray
    mos: np.ndarray
    not_eos: np.ndarray
    log: list[str]

    def strands(self) -> list[np.ndarray]:
        """(n, 5) control points of each strand (x, y, z, width, thickness), split at MOS."""
        rows = np.column_stack([self.translation, self.width, self.thickness])[self.not_eos]
        mos = self.mos[self.not_eos]
        # the points between consecutive MOS rows, empty runs left out
        pieces = np.split(rows, np.flatnonzero(mos))
        return [p[1:] if i else p for i, p in enumerate(pieces) if len(p) > (1 if i else 0)]


def _pick(logits: torch.Tensor, temperature: float, generator) -> torch.Tensor:
    """(..., K) logits -> (...) bins: argmax at temperature 0, else a top-k sample."""
    if temperature <= 0:
        return logits.argmax(-1)
    k = max(1, math.ceil(TOP_K_FRACTION * logits.shape[-1]))
    top, idx = logits.topk(k, dim=-1)
    probs = torch.softmax(top / temperature, dim=-1)
    flat = torch.multinomial(probs.reshape(-1, k), 1, generator=generator)
    return idx.reshape(-1, k).gather(1, flat).view(logits.shape[:-1])


def _continuous(strand: list[np.ndarray], new: np.ndarray) -> bool:
    n = len(strand)
    if n + 1 <= SPLINE_FROM:
        return True
    spline = CubicSpline(np.linspace(0.0, 1.0, n), np.asarray(strand))
    return float(np.linalg.norm(spline(1.0 + 1.0 / n) - new)) <= SPLINE_THRESHOLD


@torch.no_grad()
def generate(
    net: CharmNetwork,
    pc: torch.Tensor,
    *,
    max_seq_len: int | None = None,
    temperature: float = 0.0,
    seed: int = 0,
    use_cache: bool = True,
) -> Generated:
    """Generate from one point cloud (1, N, 6) or (N, 6); ``use_cache`` False recomputes
    the whole sequence at each step (the same tokens: a test holds them equal)."""
    cfg = net.cfg
    pc = pc if pc.dim() == 3 else pc[None]
    generator = torch.Generator(device=pc.device).manual_seed(seed)
    steps = cfg.max_token_len if max_seq_len is None else max_seq_len
    axes = (cfg.translation_x, cfg.translation_y, cfg.translation_z)
    starts = np.array([a.edges[0] for a in axes], dtype=np.float32)
    pc_embed = net.embed_pc(pc)
    prefix = torch.cat([pc_embed, net.sos_token.view(1, 1, -1)], dim=1)
    tokens = pc_embed.new_zeros(1, 0, cfg.dim)
    rows, log = [], []
    n_mos, strand, eos_at = 0, [], None
    h, cache = net.extend(prefix) if use_cache else (None, None)
    for step in range(steps):
        if not use_cache:  # the whole sequence again: (1, 1, dim) predicts the next token
            h = net.hidden(pc_embed, tokens)[:, -1:]
        xyz = _pick(net.to_translation_logits(h).view(1, 1, 3, -1), temperature, generator)
        e_xyz = net.translation_embed(xyz).flatten(-2)
        w = _pick(net.to_width_logits(torch.cat([h, e_xyz], -1)), temperature, generator)
        e_w = net.width_embed(w)
        t = _pick(net.to_thickness_logits(torch.cat([h, e_xyz, e_w], -1)), temperature, generator)
        point = np.array([undiscretize(xyz[0, 0, i], a).item() for i, a in enumerate(axes)])
        mos = torch.sigmoid(net.to_mos_logits(h)).item() > 0.5
        if mos:
            log.append(f"MOS! {step}")
        elif not _continuous(strand, point):
            log.append("not continuous, mos")
            mos = True
        if eos_at is not None:  # the step after the EOS: computed, then masked
            rows.append((point, 0.0, 0.0, mos))
            break
        if mos:
            n_mos += 1
            strand = []
            rows.append((starts, 0.0, 0.0, True))
            token = net.mos_token.view(1, 1, -1)
        else:
            strand.append(point)
            rows.append(
                (
                    point,
                    undiscretize(w[0, 0], cfg.width).item(),
                    undiscretize(t[0, 0], cfg.thickness).item(),
                    False,
                )
            )
            token = net.embed_tokens(xyz, w, t)[0]
        if n_mos >= EOS_AFTER_MOS and torch.sigmoid(net.to_eos_logits(h)).item() > 0.5:
            eos_at = step
        if use_cache:
            h, cache = net.extend(token, cache)
        else:
            tokens = torch.cat([tokens, token], dim=1)
    not_eos = np.ones(len(rows), dtype=bool)
    if eos_at is not None:
        not_eos[eos_at:] = False
    translation = np.array([r[0] for r in rows], dtype=np.float32).reshape(-1, 3)
    width = np.array([r[1] for r in rows], dtype=np.float32)
    thickness = np.array([r[2] for r in rows], dtype=np.float32)
    translation[~not_eos], width[~not_eos], thickness[~not_eos] = -1.0, -1.0, -1.0
    return Generated(translation, width, thickness, np.array([r[3] for r in rows]), not_eos, log)


def as_generated(g: Generated):
    """The :class:`model.sample.Generated` of a CHARM generation (its strands as cards),
    to be scored and meshed as this project's are."""
    from model.rules import EVENTS
    from model.sample import Generated as Cards

    events = dict.fromkeys(EVENTS, 0)
    # the official log: "MOS! step" for the head's MOS, a line per continuity MOS
    events["mos"] = sum(line.startswith("MOS!") for line in g.log)
    events["spline_stop"] = g.log.count("not continuous, mos")
    strands = g.strands()
    rows = np.concatenate(strands) if strands else np.zeros((0, 5), np.float32)
    return Cards(
        points=rows[:, :3],
        width=rows[:, 3],
        thickness=rows[:, 4],
        card_length=np.array([len(s) for s in strands], dtype=np.int64),
        n_tokens=len(g.mos),
        events=events,
        ended="eos" if not g.not_eos.all() else "max_tokens",
    )
