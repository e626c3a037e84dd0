"""The hairstyle design: a VRoid-like skeleton and cards as control points in metres.

The cards come from the style grammar of :mod:`.styles` (:func:`design_hairstyle` of the
package puts them together).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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
    style: str = ""
