"""Hair gathered: tails hanging from a tie, buns wrapped round a sphere (metres, root first).

Only :mod:`pipeline.geometry.libm` and :mod:`math` give transcendental values, so the
designs are the same on every CPU.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.geometry import libm
from stages.synthesize.design import CardDesign
from stages.synthesize.strands import STEPS, UP, Head, Look, Strand, card, strand_card


def tail(
    rng,
    head: Head,
    look: Look,
    phi: float,
    theta: float,
    n: int,
    length: float,
    *,
    flare: float = 0.1,
    wave: float = 0.0,
) -> list[CardDesign]:
    """``n`` cards gathered at a tie (azimuth ``phi``, polar ``theta`` on the scalp),
    leaving it outwards and hanging."""
    out = []
    for _ in range(n):
        jit_t, jit_p = rng.normal(0.0, 0.08), rng.normal(0.0, 0.08)
        st = Strand(
            theta0=theta + jit_t,
            phi0=phi + jit_p,
            length=length * rng.uniform(0.75, 1.1),
            theta_exit=theta + jit_t,
            lift=look.volume * 1.5,
            takeoff=rng.uniform(0.2, 0.6),
            droop=rng.uniform(0.03, 0.08),
            fall=flare + rng.normal(0.0, 0.08),
            curl=rng.uniform(-0.3, 0.4),
            sweep=rng.normal(0.0, 0.15),
            wave_amp=wave * rng.uniform(0.5, 1.5) * head.scale,
            wave_freq=rng.uniform(1.0, 3.0),
            wave_phase=rng.uniform(0.0, 2 * math.pi),
        )
        out.append(strand_card(rng, head, look, st, width=rng.uniform(0.8, 1.3)))
    return out


def bun(rng, head: Head, look: Look, phi: float, theta: float) -> list[CardDesign]:
    """Cards wrapped round a sphere that sits on the scalp at (``theta``, ``phi``)."""
    rb = rng.uniform(0.035, 0.055) * head.scale
    axis = np.array(
        [math.sin(theta) * math.sin(phi), math.cos(theta), math.sin(theta) * math.cos(phi)]
    )
    centre = head.center + axis * (head.radius + 0.6 * rb)
    u = np.cross(axis, UP if abs(axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0]))
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    n = look.count(int(rng.integers(8, 15)))
    out = []
    for i in range(n):
        psi = 2 * math.pi * (i + rng.uniform(0.3, 0.7)) / n
        t = np.linspace(rng.uniform(0.25, 0.5), rng.uniform(2.3, 2.9), STEPS + 1)
        radial = math.cos(psi) * u + math.sin(psi) * w
        rr = rb * rng.uniform(1.0, 1.15)
        pts = centre + rr * (libm.cos(t)[:, None] * -axis + libm.sin(t)[:, None] * radial)
        # round the bun, both ends on it: diamonds, whichever end the data path calls root
        out.append(card(rng, pts, look, width=rng.uniform(0.9, 1.3), taper=0.5, k=4))
    return out
