"""The inference rules of CHARM's sampler (paper section 3.4.2 and supplementary A), as
arrays over a batch of sequences: which kind each next token is (point, MOS, EOS), root
verification, the spline stop, and the per-card bookkeeping. :mod:`model.sample` drives
them one token per step; ``tests/model/test_oracle.py`` feeds the true sequences through
them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from model.tokenizer import EOS, MOS, POINT, TokenizerConfig, level_values


@dataclass(frozen=True)
class SampleConfig:
    temperature: float = 1.0
    top_k: int = 0
    #: the temperature of a card's first point (its root) where it should differ from
    #: ``temperature`` (None: the same). Greedy roots pile up: the most probable next root
    #: is where the cards so far already are
    root_temperature: float | None = None
    seed: int = 0
    use_cache: bool = True
    max_tokens: int = 8192
    mos: bool = True
    #: a card ends (MOS) or the hairstyle (EOS) when the head's probability exceeds this.
    #: The heads are trained with positive weights w (40, 2000): their odds p / (1 - p) are
    #: w times those of the true hazard q, so 0.5 means q > 1 / (w + 1) and w / (w + 1)
    #: means q > 0.5
    mos_threshold: float = 0.5
    eos_threshold: float = 0.5
    spline_stop: bool = True
    spline_threshold: float = 0.03
    spline_from_point: int = 6
    #: points of the card fitted by the extrapolating spline
    spline_window: int = 8
    eos_after_cards: int = 10
    #: a card whose first ``copy_points`` points repeat, level for level in all five
    #: attributes, the first points of an earlier card of the same hairstyle is a copy (0:
    #: off). Greedy decoding falls into loops, the same card from the same root again and
    #: again, and no true card is one (tests/model/test_oracle.py; real layered cards
    #: share up to 10 points' positions, never their widths too). A copy ends at once
    #: (MOS), is left out of the output, and the next root is drawn at
    #: ``copy_temperature`` (docs/experiments.md)
    copy_points: int = 6
    copy_temperature: float = 1.0
    root_check: bool = True
    root_threshold: float = 0.03
    root_candidates: int = 10
    length_norm: bool = True
    resample_over: int = 127
    resample_to: int = 127
    hard_stop: int = 128


EVENTS = ("mos", "spline_stop", "root_fixed", "hard_stop", "eos_ignored", "copy")


@cache
def extrapolation_weights(m: int) -> np.ndarray:
    """Weights w with ``w @ last_m_points`` = the natural cubic spline through them
    (parameter = index) evaluated one step past the end. The spline is linear in the data,
    so its extrapolation is this fixed vector for each m."""
    t = np.arange(m, dtype=np.float64)
    if m == 1:
        return np.ones(1)
    return CubicSpline(t, np.eye(m), bc_type="natural")(float(m))


@cache
def _extrapolation_table(window: int) -> np.ndarray:
    """(window + 1, window): row m holds the weights of the last m points, right-aligned."""
    table = np.zeros((window + 1, window))
    for m in range(1, window + 1):
        table[m, window - m :] = extrapolation_weights(m)
    return table


class Rules:
    """Per-sequence state of the inference rules, as arrays over the batch."""

    def __init__(self, b: int, cfg: SampleConfig, tok: TokenizerConfig, trees: list[cKDTree]):
        self.cfg, self.trees = cfg, trees
        self.values = level_values(tok)
        self.window = cfg.spline_window
        self.table = _extrapolation_table(self.window)
        self.cur_len = np.zeros(b, dtype=np.int64)  # points of the card being made
        # decoded positions of its last ``window`` points, point k at slot k % window
        self.cur_xyz = np.zeros((b, self.window, 3))
        self.n_done = np.zeros(b, dtype=np.int64)  # finished cards
        self.done = np.zeros(b, dtype=bool)
        self.events = np.zeros((b, len(EVENTS)), dtype=np.int64)
        self.cards: list[list[list[np.ndarray]]] = [[] for _ in range(b)]
        self.current: list[list[np.ndarray]] = [[] for _ in range(b)]
        # the copy rule: each sequence's card openings (the bytes of the first
        # ``copy_points`` points' levels), whether its open card is a copy, and whether its
        # next root is drawn at ``copy_temperature``
        self.openings: list[set[bytes]] = [set() for _ in range(b)]
        self.copying = np.zeros(b, dtype=bool)
        self.explore = np.zeros(b, dtype=bool)

    def xyz(self, levels: np.ndarray) -> np.ndarray:
        """(n, 3) positions of (n, >=3) levels."""
        return np.stack([self.values[a][levels[:, a]] for a in range(3)], axis=1)

    @property
    def opening(self) -> np.ndarray:
        """(B,) bool: the sequences whose next point starts a card (its root); MOS and EOS
        need an open card, so their next token is a point."""
        return self.cur_len == 0

    def kinds(self, mos_p: np.ndarray, eos_p: np.ndarray) -> np.ndarray:
        """The token kind of every sequence before its point is known."""
        cfg = self.cfg
        kind = np.full(len(mos_p), POINT, dtype=np.int64)
        open_card = self.cur_len > 0
        n_cards = self.n_done + open_card
        wants_eos = (eos_p > cfg.eos_threshold) & open_card
        eos = wants_eos & (n_cards > cfg.eos_after_cards)
        self.events[:, EVENTS.index("eos_ignored")] += wants_eos & ~eos & ~self.done
        kind[eos] = EOS
        mos = ~eos & open_card & (mos_p > cfg.mos_threshold) if cfg.mos else np.zeros_like(eos)
        kind[mos] = MOS
        self.events[:, EVENTS.index("mos")] += mos & ~self.done
        hard = ~eos & ~mos & (self.cur_len >= cfg.hard_stop) if cfg.length_norm else mos & False
        kind[hard] = MOS
        self.events[:, EVENTS.index("hard_stop")] += hard & ~self.done
        kind[self.copying] = MOS  # a copy ends now, whatever the heads say
        kind[self.done] = EOS
        return kind

    def verify_roots(self, xyz: np.ndarray, candidates, kind) -> np.ndarray:
        """Root verification of the sequences whose next point starts a card.
        ``candidates()`` gives the (B, k, 3) most probable position levels of every
        sequence, best first; it is called only when a root needs them."""
        cfg = self.cfg
        starts = np.nonzero((kind == POINT) & self.opening)[0]
        if not cfg.root_check or len(starts) == 0:
            return xyz
        pos = self.xyz(xyz[starts])
        dist = [self.trees[i].query(pos[j])[0] for j, i in enumerate(starts)]
        far = starts[np.asarray(dist) > cfg.root_threshold]
        if not len(far):
            return xyz
        cands = candidates()
        for i in far:
            dist = self.trees[i].query(self.xyz(cands[i]))[0]
            ok = np.nonzero(dist <= cfg.root_threshold)[0]
            xyz[i] = cands[i, ok[0]] if len(ok) else cands[i, int(dist.argmin())]
            self.events[i, EVENTS.index("root_fixed")] += 1
        return xyz

    def spline_stops(self, levels: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """Points that stray from the spline extrapolation of their card become MOS."""
        cfg = self.cfg
        if not cfg.spline_stop:
            return kind
        check = (kind == POINT) & (self.cur_len + 1 >= cfg.spline_from_point)
        if not check.any():
            return kind
        rows = np.nonzero(check)[0]
        n = self.cur_len[rows]
        idx = (n[:, None] - self.window + np.arange(self.window)) % self.window
        hist = self.cur_xyz[rows[:, None], idx]  # (r, W, 3): oldest first, as the weights
        pred = np.einsum("rw,rwd->rd", self.table[np.minimum(n, self.window)], hist)
        here = self.xyz(levels[rows])
        stray = np.linalg.norm(here - pred, axis=1) > cfg.spline_threshold
        kind[rows[stray]] = MOS
        self.events[rows[stray], EVENTS.index("spline_stop")] += 1
        return kind

    def record(self, kind: np.ndarray, levels: np.ndarray) -> None:
        """Append points, close cards at MOS / EOS (a copy is dropped), finish sequences
        at EOS."""
        m = self.cfg.copy_points
        for i in np.nonzero(~self.done)[0]:
            if kind[i] == POINT:
                self.current[i].append(levels[i])
                self.cur_xyz[i, self.cur_len[i] % self.window] = self.xyz(levels[i : i + 1])[0]
                self.cur_len[i] += 1
                self.explore[i] = False  # its root is drawn
                if self.cur_len[i] == m:
                    self._check_copy(i, m)
                continue
            if self.current[i] and not self.copying[i]:
                self.cards[i].append(self.current[i])
                self.n_done[i] += 1
            self.current[i] = []
            self.cur_len[i] = 0
            self.explore[i] = self.copying[i]
            self.copying[i] = False
            if kind[i] == EOS:
                self.done[i] = True

    def _check_copy(self, i: int, m: int) -> None:
        """Mark sequence i's open card, ``m`` points long, a copy if it opens as an earlier
        card did; else remember its opening."""
        key = np.asarray(self.current[i]).tobytes()
        if key in self.openings[i]:
            self.copying[i] = True
            self.events[i, EVENTS.index("copy")] += 1
        else:
            self.openings[i].add(key)
