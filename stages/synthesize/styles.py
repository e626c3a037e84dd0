"""A hairstyle grammar modelled on how VRoid Studio builds hair: groups of cards.

VRoid Studio makes hair from groups, each a guide on or off the scalp with a count of
cards and their parameters (length and its spread, curl and wave, bend in or out, taper,
width). A style here is a mix of such groups laid on a head whose size varies:

- ``shell``: the hair's mass, cards from the crown down over the scalp, leaving it at a
  hair line and falling from there (straight, layered, a bob curling under, short spiky
  cards standing off the head, waves);
- ``bangs``: from the crown over the forehead (straight, swept, parted or asymmetric);
- ``side``: locks in front of the ears;
- ``tail``: ponytails and twin tails gathered at a tie and hanging from it, over a shell
  slicked to the ties or, for some twin tails, over long hair (:mod:`.gathered`);
- ``bun``: cards wrapped round a sphere at the side of the head (:mod:`.gathered`);
- ``ahoge``: a card that rises from the crown and arches over.

The ``fringe`` style is the front alone (bangs and side locks): real files whose other hair
is not cards, or not valid ones, give such hairstyles. ``short_straight`` is short hair
hanging straight from the crown (a boy's cut, a blunt bob), where the bob curls under.

Every card is a :class:`~stages.synthesize.design.CardDesign`: control points in metres,
root first, widths and thicknesses per point. Only :mod:`pipeline.geometry.libm` and
:mod:`math` give transcendental values, so the designs are the same on every CPU.
"""

from __future__ import annotations

import math

from stages.synthesize.design import HEAD_CENTER, HEAD_RADIUS, CardDesign
from stages.synthesize.gathered import bun, tail
from stages.synthesize.strands import Head, Look, Strand, strand_card

#: the styles of the embedded corpus; ``synthesize.style_<name>`` is each one's share
STYLES = (
    "long_straight",
    "bob",
    "short_spiky",
    "ponytail",
    "twin_tails",
    "side_buns",
    "wavy_long",
    "hime",
    "fringe",
    "short_straight",
)
#: the bang variants; ``synthesize.bangs_<name>`` are the shares, the rest straight
BANGS = ("swept", "parted", "asymmetric")


def on_scalp(head: Head, lift: float, theta0: float, theta_exit: float) -> float:
    """The arc (metres) a card runs on the scalp shell from its root to its hair line."""
    return (head.radius + lift) * max(theta_exit - theta0, 0.0)


def shell(
    rng,
    head: Head,
    look: Look,
    n: int,
    *,
    phi_from: float,
    phi_to: float,
    length,
    exit_,
    width: float = 1.0,
    **strand,
) -> list[CardDesign]:
    """``n`` cards from the crown, their azimuths spread over [phi_from, phi_to];
    ``exit_(phi)`` gives each card's hair line and ``length(phi)`` its length below it."""
    out = []
    for j in range(n):
        phi = phi_from + (j + rng.uniform(0.2, 0.8)) / n * (phi_to - phi_from)
        theta0, theta_exit = rng.uniform(0.05, 0.65), exit_(phi) + rng.normal(0.0, 0.05)
        lift = look.volume * rng.uniform(0.5, 1.5)
        st = Strand(
            theta0=theta0,
            phi0=phi,
            length=on_scalp(head, lift, theta0, theta_exit) + length(phi) * rng.uniform(0.9, 1.1),
            theta_exit=theta_exit,
            lift=lift,
            **{k: (v(rng) if callable(v) else v) for k, v in strand.items()},
        )
        out.append(strand_card(rng, head, look, st, width=width))
    return out


def back_weight(phi: float) -> float:
    """0 at the face, 1 at the back of the head."""
    return (1.0 - math.cos(phi)) / 2.0


def bangs(rng, head: Head, look: Look, variant: str) -> list[CardDesign]:
    """Cards over the forehead, ending above the eyes (or over one, asymmetric)."""
    sc = head.scale
    n = look.count(int(rng.integers(6, 15)))
    spread = rng.uniform(0.8, 1.25)
    part = rng.uniform(-0.5, 0.5)
    sweep_all = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.7)
    long_side = rng.choice([-1.0, 1.0])
    base = rng.uniform(0.03, 0.07) * sc  # fall below the hair line
    out = []
    for j in range(n):
        phi = -spread + (j + rng.uniform(0.3, 0.7)) / n * 2 * spread
        fall_len, sweep = base, 0.0
        if variant == "swept":
            sweep = sweep_all
            fall_len = base * (
                1.0 + 0.8 * (phi * math.copysign(1.0, sweep_all) + spread) / (2 * spread)
            )
        elif variant == "parted":
            sweep = math.copysign(rng.uniform(0.2, 0.5), phi - part)
            fall_len = base * (0.8 + 0.6 * min(abs(phi - part) / spread, 1.0))
        elif variant == "asymmetric":
            fall_len = base * (2.2 if phi * long_side > 0 else 0.7)
        theta_exit = rng.uniform(1.05, 1.3)
        theta0 = rng.uniform(0.02, 0.3)
        r = head.radius + look.volume
        st = Strand(
            theta0=theta0,
            phi0=phi,
            length=r * (theta_exit - theta0) + fall_len * rng.uniform(0.85, 1.15),
            theta_exit=theta_exit,
            lift=look.volume * rng.uniform(0.5, 1.2),
            takeoff=rng.uniform(0.0, 0.15),
            droop=rng.uniform(0.01, 0.03),
            fall=rng.uniform(-0.1, 0.1),
            curl=rng.uniform(0.0, 0.5),
            sweep=sweep,
        )
        out.append(strand_card(rng, head, look, st, width=rng.uniform(0.8, 1.2)))
    return out


def side_locks(
    rng, head: Head, look: Look, length: float, *, drape: float = 0.0, **strand
) -> list[CardDesign]:
    """Locks in front of the ears, on both sides, ``length`` below their hair line,
    turning ``drape`` towards the face as they fall."""
    out = []
    per_side = look.count(int(rng.integers(1, 4)))
    for side in (-1.0, 1.0):
        for _ in range(per_side):
            theta0, theta_exit = rng.uniform(0.3, 0.8), rng.uniform(1.45, 1.75)
            lift = look.volume * rng.uniform(0.8, 1.5)
            free = length * rng.uniform(0.85, 1.15)
            st = Strand(
                theta0=theta0,
                phi0=side * rng.uniform(1.05, 1.55),
                sweep=-side * drape,
                length=on_scalp(head, lift, theta0, theta_exit) + free,
                theta_exit=theta_exit,
                lift=lift,
                droop=rng.uniform(0.02, 0.05),
                fall=rng.uniform(0.0, 0.15),
                **{k: (v(rng) if callable(v) else v) for k, v in strand.items()},
            )
            out.append(strand_card(rng, head, look, st))
    return out


def ahoge(rng, head: Head, look: Look) -> list[CardDesign]:
    """One or two cards that rise from the crown and arch forward or back."""
    out = []
    for _ in range(int(rng.integers(1, 3))):
        theta0 = rng.uniform(0.0, 0.25)
        st = Strand(
            theta0=theta0,
            phi0=rng.choice([0.0, math.pi]) + rng.normal(0.0, 0.3),
            length=rng.uniform(0.06, 0.14) * head.scale,
            theta_exit=theta0,
            lift=look.volume,
            takeoff=math.pi / 2 + rng.uniform(0.2, 0.6),  # from the scalp's tangent: up
            droop=rng.uniform(0.03, 0.06),
            fall=rng.uniform(0.6, 1.4),
        )
        # its tip may come nearer the crown than its root: a diamond, reversible exactly
        out.append(strand_card(rng, head, look, st, width=0.6, taper=0.9, apex=1.0, k=4))
    return out


def long_shell(
    rng, head: Head, look: Look, n: int, *, wavy: bool
) -> tuple[list[CardDesign], float, float]:
    """Long hair from the crown round the back (straight or wavy, maybe layered): its
    cards, its length below the hair line at the back and its wave amplitude."""
    sc = head.scale
    long_len = rng.uniform(0.3, 1.0 if wavy else 0.6) * sc
    layered = rng.random() < 0.4
    wave = rng.uniform(0.01, 0.1) * sc if wavy else 0.0
    spread = rng.uniform(0.0, 0.6 if wavy else 0.2)
    # half the time the hair lies on the back, fanning sideways, as long hair does over a
    # body; otherwise it stands off the head and falls free
    flat = rng.uniform(0.6, 0.95) if rng.random() < 0.5 else 0.0
    lean = rng.uniform(0.1, 0.5)  # and it drifts back as it falls, over the back

    def length(phi):
        tier = rng.choice([0.65, 1.0]) if layered else 1.0
        return long_len * (0.55 + 0.45 * back_weight(phi)) * tier

    cards = shell(
        rng,
        head,
        look,
        n,
        phi_from=1.2,
        phi_to=2 * math.pi - 1.2,
        length=length,
        exit_=lambda phi: 1.7 + 0.5 * back_weight(phi),
        flat=flat,
        lean=lean,
        droop=lambda g: g.uniform(0.02, 0.05),
        fall=lambda g: g.uniform(0.0, 0.05) + spread,
        curl=lambda g: g.uniform(-0.2, 0.4),
        wave_amp=wave,
        wave_freq=lambda g: g.uniform(1.5, 3.5),
        wave_phase=lambda g: g.uniform(0, 6.28),
    )
    return cards, long_len, wave


def design_style(rng, style: str, bang_variant: str, scale: float, look: Look) -> list[CardDesign]:
    """The cards of one hairstyle of ``style`` (metres, a character of ``scale``)."""
    sc = scale
    head = Head(HEAD_CENTER * sc, HEAD_RADIUS * sc * rng.uniform(0.93, 1.08) * look.head, sc)
    cards: list[CardDesign] = []
    n_shell = look.count(int(rng.integers(28, 56)))
    if style in ("long_straight", "wavy_long", "hime"):
        wavy = style == "wavy_long"
        hair, long_len, wave = long_shell(rng, head, look, n_shell, wavy=wavy)
        cards += hair
        lock = rng.uniform(0.06, 0.12) * sc if style == "hime" else long_len * rng.uniform(0.6, 1.0)
        # long locks drape forward over the shoulders
        drape = rng.uniform(0.0, 0.6) if style != "hime" else 0.0
        cards += side_locks(rng, head, look, lock, wave_amp=wave, drape=drape)
    elif style in ("bob", "side_buns"):
        bob_len = rng.uniform(0.04, 0.14) * sc
        cards += shell(
            rng,
            head,
            look,
            n_shell,
            phi_from=1.0,
            phi_to=2 * math.pi - 1.0,
            length=lambda phi: bob_len * (0.7 + 0.3 * back_weight(phi)),
            exit_=lambda phi: 1.6 + 0.4 * back_weight(phi),
            droop=lambda g: g.uniform(0.02, 0.05),
            fall=lambda g: g.uniform(-0.15, 0.1),
            curl=lambda g: g.uniform(0.9, 2.0),
            curl_from=lambda g: g.uniform(0.3, 0.6),
            width=rng.uniform(1.0, 1.5),
        )
        cards += side_locks(
            rng, head, look, bob_len * rng.uniform(0.9, 1.4), curl=lambda g: g.uniform(0.3, 1.2)
        )
        if style == "side_buns":
            theta, phi = rng.uniform(0.55, 0.95), rng.uniform(1.0, 1.8)
            cards += bun(rng, head, look, phi, theta) + bun(rng, head, look, -phi, theta)
    elif style == "fringe":  # the back's hair is no cards: bangs in 2-3 layers, side locks
        cards += side_locks(rng, head, look, rng.uniform(0.02, 0.1) * sc)
        for _ in range(int(rng.integers(1, 3))):
            cards += bangs(rng, head, look, "straight")
    elif style == "short_straight":  # short hair hanging straight: a boy's cut, a blunt bob
        cut = rng.uniform(0.03, 0.12) * sc
        cards += shell(
            rng,
            head,
            look,
            n_shell,
            phi_from=0.9,
            phi_to=2 * math.pi - 0.9,
            length=lambda phi: cut * (0.7 + 0.3 * back_weight(phi)),
            exit_=lambda phi: 1.5 + 0.5 * back_weight(phi),
            droop=lambda g: g.uniform(0.02, 0.06),
            fall=lambda g: g.uniform(-0.05, 0.2),
            curl=lambda g: g.uniform(-0.1, 0.4),
            width=rng.uniform(0.9, 1.3),
        )
        cards += side_locks(rng, head, look, cut * rng.uniform(0.8, 1.3))
    elif style == "short_spiky":
        cards += shell(
            rng,
            head,
            look,
            n_shell + look.count(10),
            phi_from=0.9,
            phi_to=2 * math.pi - 0.9,
            length=lambda phi: rng.uniform(0.03, 0.09) * sc,
            exit_=lambda phi: rng.uniform(0.6, 1.5),
            takeoff=lambda g: g.uniform(0.2, 0.8),
            droop=lambda g: g.uniform(0.04, 0.15),
            fall=lambda g: g.uniform(0.4, 1.2),
            sweep=lambda g: g.normal(0.0, 0.3),
        )
    else:  # ponytail, twin_tails: the tails over a shell slicked to the ties or long hair
        if style == "twin_tails" and rng.random() < 0.4:  # half up: long hair below
            hair, _, _ = long_shell(rng, head, look, n_shell, wavy=rng.random() < 0.5)
            cards += hair
        else:
            cards += shell(
                rng,
                head,
                look,
                n_shell,
                phi_from=1.1,
                phi_to=2 * math.pi - 1.1,
                length=lambda phi: rng.uniform(0.005, 0.02) * sc,
                exit_=lambda phi: rng.uniform(1.5, 2.0),
                curl=0.0,
            )
        cards += side_locks(rng, head, look, rng.uniform(0.03, 0.2) * sc)
        tail_len = rng.uniform(0.25, 0.8) * sc
        wave = rng.uniform(0.01, 0.05) if rng.random() < 0.5 else 0.0
        if style == "ponytail":
            theta = rng.uniform(1.1, 1.9)
            cards += tail(
                rng,
                head,
                look,
                math.pi,
                theta,
                look.count(int(rng.integers(10, 22))),
                tail_len,
                wave=wave,
            )
        else:
            theta, phi = rng.uniform(0.4, 1.1), rng.uniform(1.4, 2.3)
            count = look.count(int(rng.integers(6, 17)))
            wild = rng.random() < 0.3  # wide, curling tails
            flare = rng.uniform(0.5, 1.0) if wild else rng.uniform(0.0, 0.2)
            if wild:
                wave = rng.uniform(0.04, 0.1)
            for side in (-1.0, 1.0):
                cards += tail(
                    rng,
                    head,
                    look,
                    side * phi,
                    theta,
                    count,
                    tail_len,
                    flare=flare,
                    wave=wave,
                )
    cards += bangs(rng, head, look, bang_variant)
    if rng.random() < 0.35:
        cards += ahoge(rng, head, look)
    return cards
