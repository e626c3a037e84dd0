"""The hairstyle design: a VRoid-like skeleton and cards as control points in metres.

Bangs, side locks, crown and back hair laid along the scalp (width tangent to the head,
thickness radial, bending in their thickness direction, as real cards do), some
bundled at a shared tip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.geometry import libm

#: reference body height (metres) of the VRoid-like skeleton below
BODY_HEIGHT = 1.6
#: approximate normalization used while designing (the real one is measured afterwards)
DESIGN_SCALE = 1.0 / BODY_HEIGHT

#: joint name, parent, humanoid bone, position at BODY_HEIGHT (metres, facing +z)
SKELETON = [
    ("Root", None, None, (0.0, 0.0, 0.0)),
    ("J_Bip_C_Hips", "Root", "hips", (0.0, 0.92, 0.0)),
    ("J_Bip_C_Spine", "J_Bip_C_Hips", "spine", (0.0, 1.02, 0.0)),
    ("J_Bip_C_Chest", "J_Bip_C_Spine", "chest", (0.0, 1.14, 0.0)),
    ("J_Bip_C_Neck", "J_Bip_C_Chest", "neck", (0.0, 1.33, 0.0)),
    ("J_Bip_C_Head", "J_Bip_C_Neck", "head", (0.0, 1.40, 0.0)),
    ("J_Adj_L_FaceEye", "J_Bip_C_Head", "leftEye", (0.032, 1.46, 0.075)),
    ("J_Adj_R_FaceEye", "J_Bip_C_Head", "rightEye", (-0.032, 1.46, 0.075)),
    ("J_Bip_L_UpperArm", "J_Bip_C_Chest", "leftUpperArm", (0.17, 1.30, 0.0)),
    ("J_Bip_L_LowerArm", "J_Bip_L_UpperArm", "leftLowerArm", (0.42, 1.30, 0.0)),
    ("J_Bip_L_Hand", "J_Bip_L_LowerArm", "leftHand", (0.64, 1.30, 0.0)),
    ("J_Bip_R_UpperArm", "J_Bip_C_Chest", "rightUpperArm", (-0.17, 1.30, 0.0)),
    ("J_Bip_R_LowerArm", "J_Bip_R_UpperArm", "rightLowerArm", (-0.42, 1.30, 0.0)),
    ("J_Bip_R_Hand", "J_Bip_R_LowerArm", "rightHand", (-0.64, 1.30, 0.0)),
    ("J_Bip_L_UpperLeg", "J_Bip_C_Hips", "leftUpperLeg", (0.09, 0.88, 0.0)),
    ("J_Bip_L_LowerLeg", "J_Bip_L_UpperLeg", "leftLowerLeg", (0.09, 0.48, 0.0)),
    ("J_Bip_L_Foot", "J_Bip_L_LowerLeg", "leftFoot", (0.09, 0.08, -0.02)),
    ("J_Bip_R_UpperLeg", "J_Bip_C_Hips", "rightUpperLeg", (-0.09, 0.88, 0.0)),
    ("J_Bip_R_LowerLeg", "J_Bip_R_UpperLeg", "rightLowerLeg", (-0.09, 0.48, 0.0)),
    ("J_Bip_R_Foot", "J_Bip_R_LowerLeg", "rightFoot", (-0.09, 0.08, -0.02)),
]
HEAD_CENTER = np.array([0.0, 1.47, 0.0])
HEAD_RADIUS = 0.105


@dataclass
class CardDesign:
    """One card as control points in metres (root to tip)."""

    points: np.ndarray  # (n, 3)
    width: np.ndarray  # (n,)
    thickness: np.ndarray  # (n,)
    k: int = 4  # 4 diamond, 3 triangle, other: irregular test rings
    defect: str | None = None  # a CardCause value when the card must be rejected
    bundle: int = -1  # cards of one bundle share their tip vertex


@dataclass
class Character:
    name: str
    kind: str
    height: float
    cards: list[CardDesign] = field(default_factory=list)
    vrm0: bool = False
    skinned: bool = False


def curve(rng, head_c, radius, phi, theta0, theta_exit, length, n, flare, curl, sway):
    """Centreline of a card: along the scalp in the plane of azimuth ``phi``, then falling.

    Returns (n, 3) points (metres) at equal arc length.
    """
    e_out = np.array([math.sin(phi), 0.0, math.cos(phi)])
    e_side = np.array([math.cos(phi), 0.0, -math.sin(phi)])
    steps = 400
    ds = length / steps
    arc_len = max(radius * (theta_exit - theta0), 0.0)
    s = np.arange(steps + 1) * ds
    h = np.empty(steps + 1)
    v = np.empty(steps + 1)
    on = s <= arc_len
    th = theta0 + s[on] / radius
    h[on] = radius * libm.sin(th)
    v[on] = radius * libm.cos(th)
    off = ~on
    if off.any():
        h0, v0 = radius * math.sin(theta_exit), radius * math.cos(theta_exit)
        g_exit = np.pi / 2 - theta_exit
        sf = s[off] - arc_len
        fall = max(length - arc_len, 1e-9)
        gamma = flare + (g_exit - flare) * libm.exp(-sf / 0.03) + curl * libm.power(sf / fall, 3.0)
        dh = libm.sin(gamma) * ds
        dv = -libm.cos(gamma) * ds
        h[off] = h0 + np.cumsum(dh)
        v[off] = v0 + np.cumsum(dv)
    lateral = sway * libm.sin(np.pi * s / length * rng.uniform(0.5, 1.5))
    dense = (
        head_c
        + h[:, None] * e_out
        + v[:, None] * np.array([0.0, 1.0, 0.0])
        + lateral[:, None] * e_side
    )
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(target, arc, dense[:, i]) for i in range(3)], axis=1)


def profile(n, w0, t0, apex_tip):
    s = np.linspace(0.0, 1.0, n)
    w = w0 * (1.0 - 0.8 * libm.power(s, 1.4))
    t = t0 * (1.0 - 0.6 * s)
    if apex_tip:
        w[-1] = 0.0
        t[-1] = 0.0
    return w, t


def design_hairstyle(rng, scale: float, *, n_cards: int, tri_share: float) -> list[CardDesign]:
    """Bangs, side locks, back hair and crown cards, some bundled at a shared tip."""
    head_c = HEAD_CENTER * scale
    r = HEAD_RADIUS * scale * 1.08
    long_back = rng.uniform(0.15, 0.75) * scale
    groups = {
        "bang": int(round(n_cards * rng.uniform(0.15, 0.25))),
        "side": int(round(n_cards * rng.uniform(0.1, 0.2))),
        "crown": int(round(n_cards * rng.uniform(0.05, 0.1))),
    }
    groups["back"] = max(n_cards - sum(groups.values()), 1)
    designs: list[CardDesign] = []
    spacing = rng.uniform(0.0055, 0.0075) * scale
    for group, count in groups.items():
        for j in range(count):
            layer = rng.uniform(0.0, 0.012) * scale
            if group == "bang":
                phi = (j + 0.5) / count * np.deg2rad(140) - np.deg2rad(70) + rng.normal(0, 0.05)
                theta0, theta_exit = np.deg2rad(rng.uniform(15, 40)), np.deg2rad(85)
                length = rng.uniform(0.1, 0.17) * scale
                flare, curl = np.deg2rad(rng.uniform(0, 10)), rng.uniform(-0.4, 0.2)
            elif group == "side":
                side = 1.0 if j % 2 == 0 else -1.0
                phi = side * np.deg2rad(rng.uniform(70, 110))
                theta0, theta_exit = np.deg2rad(rng.uniform(25, 50)), np.deg2rad(95)
                length = rng.uniform(0.18, 0.34) * scale
                flare, curl = np.deg2rad(rng.uniform(1, 7)), rng.uniform(-0.2, 0.2)
            elif group == "crown":
                phi = np.pi + rng.uniform(-1.2, 1.2)
                theta0, theta_exit = np.deg2rad(rng.uniform(3, 15)), np.deg2rad(100)
                length = rng.uniform(0.1, 0.16) * scale
                flare, curl = np.deg2rad(rng.uniform(3, 12)), rng.uniform(-0.2, 0.3)
            else:
                phi = np.deg2rad(110) + (j + 0.5) / count * np.deg2rad(140) + rng.normal(0, 0.04)
                theta0, theta_exit = (
                    np.deg2rad(rng.uniform(15, 60)),
                    np.deg2rad(rng.uniform(100, 112)),
                )
                length = long_back * rng.uniform(0.7, 1.05)
                # long hair hangs close: less flare the longer the card
                flare = np.deg2rad(rng.uniform(1, 6)) * min(1.0, 0.25 * scale / length)
                curl = rng.uniform(-0.2, 0.3)
            n = int(np.clip(round(length / spacing), rng.integers(20, 30), 90))
            pts = curve(
                rng,
                head_c,
                r + layer,
                phi,
                theta0,
                theta_exit,
                length,
                n,
                flare,
                curl,
                sway=rng.uniform(0.0, 0.003) * scale,
            )
            apex_tip = rng.random() < 0.5
            w0 = rng.uniform(0.022, 0.045) * scale
            t0 = rng.uniform(0.006, 0.012) * scale
            w, t = profile(n, w0, t0, apex_tip)
            k = 3 if rng.random() < tri_share else 4
            designs.append(CardDesign(pts, w, t, k=k))
    # bundles: 2-4 cards converging on one shared apex tip
    for b in range(int(rng.integers(1, 5))):
        base = designs[int(rng.integers(len(designs)))]
        if base.bundle >= 0 or len(base.points) < 20:
            continue
        base.width[-1] = base.thickness[-1] = 0.0
        base.bundle = b
        n = len(base.points)
        tau = base.points[-1] - base.points[0]
        side = np.cross(tau, [0.0, 1.0, 0.0])
        side /= max(np.linalg.norm(side), 1e-9)
        fade = (1.0 - np.linspace(0.0, 1.0, n))[:, None]
        for m in range(int(rng.integers(1, 4))):
            delta = (m + 1) * rng.uniform(0.012, 0.02) * scale * (1 if m % 2 else -1)
            pts = base.points + fade * side * delta
            designs.append(
                CardDesign(pts, base.width.copy(), base.thickness.copy(), k=base.k, bundle=b)
            )
    return designs
