"""Piecewise discretization of control points and the hairstyle token sequence.

The coordinate ranges live here once (paper, supplementary C) and travel in every
checkpoint. A hairstyle becomes::

    [condition tokens] SOS  p p p ... MOS  p p ... MOS ... p p  EOS
                            card 1         card 2        card n

Each ``p`` is one control point: five level indices (x, y, z, width, thickness).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import cache

import numpy as np

ATTRIBUTES = ("x", "y", "z", "width", "thickness")

#: token kinds of a sequence position
PAD, POINT, SOS, MOS, EOS = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class Piecewise:
    """Uniform levels inside each interval ``[edges[i], edges[i + 1]]``."""

    edges: tuple[float, ...]
    levels: tuple[int, ...]

    @property
    def n_levels(self) -> int:
        return int(sum(self.levels))


@dataclass(frozen=True)
class TokenizerConfig:
    x: Piecewise = field(default_factory=lambda: Piecewise((-0.5, -0.1, 0.1, 0.5), (96, 320, 96)))
    y: Piecewise = field(default_factory=lambda: Piecewise((-0.5, 0.0, 0.3, 0.5), (96, 160, 256)))
    z: Piecewise = field(default_factory=lambda: Piecewise((-0.5, -0.15, 0.1, 0.5), (96, 320, 96)))
    width: Piecewise = field(default_factory=lambda: Piecewise((0.0, 0.03, 0.1), (64, 64)))
    thickness: Piecewise = field(default_factory=lambda: Piecewise((0.0, 0.02, 0.1), (64, 64)))
    #: hairstyle tokens (SOS, points, MOS, EOS) at most
    max_length: int = 8192

    def attribute(self, name: str) -> Piecewise:
        return getattr(self, name)

    @property
    def n_levels(self) -> tuple[int, ...]:
        return tuple(self.attribute(a).n_levels for a in ATTRIBUTES)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TokenizerConfig:
        kw = {a: Piecewise(tuple(d[a]["edges"]), tuple(d[a]["levels"])) for a in ATTRIBUTES}
        return cls(**kw, max_length=int(d["max_length"]))


def discretize(values: np.ndarray, *, edges, levels) -> np.ndarray:
    """Level index of each value; values outside the edges are clipped.

    Worked values for edges (0, 0.03, 0.1), levels (64, 64): 0.0 -> 0,
    0.0299 -> 63, 0.03 -> 64, 0.1 -> 127.
    """
    e = np.asarray(edges, dtype=np.float64)
    lv = np.asarray(levels, dtype=np.int64)
    v = np.clip(np.asarray(values, dtype=np.float64), e[0], e[-1])
    seg = np.clip(np.searchsorted(e, v, side="right") - 1, 0, len(lv) - 1)
    offset = np.concatenate([[0], np.cumsum(lv)[:-1]])
    frac = (v - e[seg]) / (e[seg + 1] - e[seg])
    local = np.minimum((frac * lv[seg]).astype(np.int64), lv[seg] - 1)
    return offset[seg] + local


def undiscretize(index: np.ndarray, *, edges, levels, at: float = 0.5) -> np.ndarray:
    """Centre of each level: the inverse of :func:`discretize` within half a level.
    ``at`` places the value inside the level instead: 0 its lower edge, where
    :func:`discretize` starts giving that level."""
    e = np.asarray(edges, dtype=np.float64)
    lv = np.asarray(levels, dtype=np.int64)
    idx = np.clip(np.asarray(index, dtype=np.int64), 0, lv.sum() - 1)
    bounds = np.cumsum(lv)
    seg = np.searchsorted(bounds, idx, side="right")
    offset = np.concatenate([[0], bounds[:-1]])
    step = (e[seg + 1] - e[seg]) / lv[seg]
    return e[seg] + (idx - offset[seg] + at) * step


@cache
def level_values(cfg: TokenizerConfig) -> tuple[np.ndarray, ...]:
    """Value of every level of each attribute (the decoding lookup tables), float64;
    shared between callers, not to be written to."""
    return tuple(
        undiscretize(np.arange(cfg.attribute(a).n_levels), **asdict(cfg.attribute(a)))
        for a in ATTRIBUTES
    )


def encode_points(
    points: np.ndarray, width: np.ndarray, thickness: np.ndarray, cfg: TokenizerConfig
) -> np.ndarray:
    """(p, 5) int64 level indices of control points."""
    cols = [points[:, 0], points[:, 1], points[:, 2], width, thickness]
    return np.stack(
        [discretize(c, **asdict(cfg.attribute(a))) for c, a in zip(cols, ATTRIBUTES, strict=True)],
        axis=1,
    )


def decode_points(levels: np.ndarray, cfg: TokenizerConfig) -> np.ndarray:
    """(p, 5) float64 values (x, y, z, width, thickness) of level indices."""
    return np.stack(
        [undiscretize(levels[:, i], **asdict(cfg.attribute(a))) for i, a in enumerate(ATTRIBUTES)],
        axis=1,
    )


@dataclass(frozen=True)
class TokenSequence:
    """One hairstyle as model input: ``kind`` per position and the five levels of points."""

    kind: np.ndarray  # (T,) int64: POINT, SOS, MOS or EOS
    levels: np.ndarray  # (T, 5) int64, zero where kind != POINT

    def __len__(self) -> int:
        return len(self.kind)


def build_sequence(
    levels: np.ndarray, card_length: np.ndarray, cfg: TokenizerConfig
) -> TokenSequence:
    """SOS, card 1 points, MOS, card 2 points, ..., last card points, EOS.

    Raises
    ------
    ValueError
        If the hairstyle does not fit ``cfg.max_length`` tokens.
    """
    card_length = np.asarray(card_length, dtype=np.int64)
    n_points, n_cards = int(card_length.sum()), len(card_length)
    total = n_points + n_cards + 1  # SOS + points + (n - 1) MOS + EOS
    if total > cfg.max_length:
        raise ValueError(f"{total} tokens exceed the maximum of {cfg.max_length}")
    kind = np.full(total, POINT, dtype=np.int64)
    out = np.zeros((total, 5), dtype=np.int64)
    kind[0] = SOS
    # position of every point: after SOS and after one MOS per preceding card
    card = np.repeat(np.arange(n_cards), card_length)
    pos = 1 + np.arange(n_points) + card
    out[pos] = levels
    ends = 1 + np.cumsum(card_length)[:-1] + np.arange(n_cards - 1)  # MOS after each card
    kind[ends] = MOS
    kind[-1] = EOS
    return TokenSequence(kind, out)


def split_sequence(seq: TokenSequence) -> tuple[np.ndarray, np.ndarray]:
    """Points and card lengths of a sequence (inverse of :func:`build_sequence`)."""
    is_point = seq.kind == POINT
    boundary = (seq.kind == MOS) | (seq.kind == EOS)
    card_of = np.cumsum(boundary)[is_point]
    lengths = np.bincount(card_of)
    return seq.levels[is_point], lengths[lengths > 0]
