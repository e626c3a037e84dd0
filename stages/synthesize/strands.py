"""Cards along guide curves: a card's centreline over the scalp and off it, resampled at a
hairstyle's ring spacing, with its widths and thicknesses (metres, root first).

Only :mod:`pipeline.geometry.libm` and :mod:`math` give transcendental values, so the
designs are the same on every CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pipeline.geometry import libm
from stages.synthesize.design import CardDesign

#: dense steps of a card's centreline before it is resampled at its ring spacing
STEPS = 240
#: the fewest control points of a card (its rings and an apex tip)
MIN_POINTS = 5
#: the most control points of a card
MAX_POINTS = 90
UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Head:
    """Where the hair grows: a sphere (metres) and the character's scale."""

    center: np.ndarray
    radius: float
    scale: float


@dataclass(frozen=True)
class Strand:
    """One card's centreline: on the scalp shell from its root to its hair line, then free.

    Angles in radians. The root sits at polar angle ``theta0`` from the top of the head
    and azimuth ``phi0`` (0: the face, +pi/2: the character's left, +x). On the shell the
    card follows its meridian to ``theta_exit``; from there its direction, measured from
    straight down in the vertical plane it faces, starts as the shell's tangent plus
    ``takeoff`` (outwards) and relaxes over ``droop`` metres towards ``fall``; over the
    last ``1 - curl_from`` of the free length it turns by ``curl`` towards the head (a tip
    curling under). ``sweep`` turns the card sideways (azimuth change over its length),
    ``wave_amp`` / ``wave_freq`` waves it from side to side. ``flat`` (0-1) presses the
    free part's outward lean towards the face's plane: long hair lying on the back,
    fanning sideways rather than standing off it; ``lean`` moves the free part back (-z)
    by that many metres per metre it falls: hair lying on a back that is behind the head.
    """

    theta0: float
    phi0: float
    length: float
    theta_exit: float
    lift: float = 0.0
    takeoff: float = 0.0
    droop: float = 0.03
    fall: float = 0.0
    curl: float = 0.0
    curl_from: float = 0.6
    sweep: float = 0.0
    wave_amp: float = 0.0
    wave_freq: float = 0.0
    wave_phase: float = 0.0
    flat: float = 0.0
    lean: float = 0.0


def _out(phi: np.ndarray) -> np.ndarray:
    """(n, 3) horizontal unit vectors of azimuth ``phi``."""
    return np.stack([libm.sin(phi), np.zeros_like(phi), libm.cos(phi)], axis=1)


def _side(phi: np.ndarray) -> np.ndarray:
    return np.stack([libm.cos(phi), np.zeros_like(phi), -libm.sin(phi)], axis=1)


def _smooth(x: np.ndarray) -> np.ndarray:
    """0 below 0, 1 above 1, smooth in between."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def centreline(head: Head, st: Strand) -> np.ndarray:
    """(STEPS + 1, 3) dense points of a strand, metres, root first."""
    r = head.radius + st.lift
    s = np.linspace(0.0, st.length, STEPS + 1)
    ds = st.length / STEPS
    phi = st.phi0 + st.sweep * s / st.length
    on_len = min(max(r * (st.theta_exit - st.theta0), 0.0), st.length)
    on = s <= on_len
    theta = st.theta0 + np.minimum(s, on_len) / r
    sin_t, cos_t = libm.sin(theta), libm.cos(theta)
    pts = np.empty((len(s), 3))
    pts[on] = head.center + r * (sin_t[on, None] * _out(phi[on]) + cos_t[on, None] * UP)
    free = ~on
    if free.any():
        sf = s[free] - on_len
        free_len = max(st.length - on_len, 1e-9)
        g_exit = math.pi / 2 - min(st.theta_exit, st.theta0 + st.length / r) + st.takeoff
        gamma = st.fall + (g_exit - st.fall) * libm.exp(-sf / max(st.droop, 1e-6))
        gamma = gamma - st.curl * _smooth((sf / free_len - st.curl_from) / (1 - st.curl_from))
        out = _out(phi[free])
        if st.flat:
            out[:, 2] *= 1.0 - st.flat
        step = ds * (libm.sin(gamma)[:, None] * out - libm.cos(gamma)[:, None] * UP)
        if st.lean:
            step[:, 2] -= st.lean * np.maximum(-step[:, 1], 0.0)
        # the root is always on the shell (s = 0 <= on_len): the free part starts there
        pts[free] = pts[np.flatnonzero(on)[-1]] + np.cumsum(step, axis=0)
    if st.wave_amp:
        ramp = _smooth(s / (0.25 * st.length))
        wave = (
            st.wave_amp
            * ramp
            * libm.sin(2 * math.pi * st.wave_freq * s / st.length + st.wave_phase)
        )
        pts += wave[:, None] * _side(phi)
    return pts


def resample(dense: np.ndarray, n: int) -> np.ndarray:
    """``n`` points at equal arc length along a dense polyline."""
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(target, arc, dense[:, i]) for i in range(3)], axis=1)


@dataclass(frozen=True)
class Look:
    """What every card of one hairstyle shares: ring spacing, root width and thickness,
    the share of triangle cards, the hair's volume (its lift off the scalp), and the
    grammar's scales of the corpus (``synthesize.*_scale``: 1 is as designed)."""

    spacing: float
    width: float
    thickness: float
    tri_share: float
    volume: float
    head: float = 1.0
    length: float = 1.0
    curl: float = 1.0
    cards: float = 1.0
    crown: float = 1.0

    def count(self, n: int) -> int:
        """A group's card count ``n`` scaled by the corpus's cards scale (at least 1)."""
        return max(1, round(n * self.cards))

    def scaled(self, head: Head, st: Strand) -> Strand:
        """``st`` with the corpus's scales: the root ``crown`` times as far down the
        crown (on the scalp shell), the length below the hair line ``length`` times as
        long, curl and wave ``curl`` times as strong. At 1 the strand itself."""
        if self.length == self.crown == self.curl == 1.0:
            return st
        r = head.radius + st.lift
        theta0 = st.theta0
        if st.theta_exit > st.theta0:  # a root on the shell, not at a tie
            theta0 = min(st.theta0 * self.crown, st.theta_exit)
        on, on_new = (max(r * (st.theta_exit - t), 0.0) for t in (st.theta0, theta0))
        length = st.length
        if st.length > on:  # a free part below the hair line
            length = on_new + (st.length - on) * self.length
        return replace(
            st,
            theta0=theta0,
            length=length,
            curl=st.curl * self.curl,
            wave_amp=st.wave_amp * self.curl,
        )


def card(
    rng,
    points: np.ndarray,
    look: Look,
    *,
    width: float = 1.0,
    taper: float = 0.8,
    apex: float = 0.5,
    k: int | None = None,
) -> CardDesign:
    """A card along ``points`` (dense), resampled at the look's spacing."""
    arc = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    n = int(np.clip(round(arc / look.spacing) + 1, MIN_POINTS, MAX_POINTS))
    pts = resample(points, n)
    u = np.linspace(0.0, 1.0, n)
    w0 = look.width * width * rng.uniform(0.75, 1.25)
    t0 = look.thickness * rng.uniform(0.75, 1.25)
    w = w0 * (1.0 - taper * libm.power(u, 1.3))
    t = t0 * (1.0 - 0.6 * u)
    if rng.random() < apex:
        w[-1] = t[-1] = 0.0
    if k is None:
        k = 3 if rng.random() < look.tri_share else 4
    return CardDesign(pts, w, t, k=k)


def strand_card(rng, head: Head, look: Look, st: Strand, **kw) -> CardDesign:
    """A card along strand ``st`` under the look's scales (:func:`card`'s ``kw``)."""
    return card(rng, centreline(head, look.scaled(head, st)), look, **kw)
