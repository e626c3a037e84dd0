"""The truth of a character: what a correct pipeline must find in it."""

from __future__ import annotations

import numpy as np

from pipeline.geometry.shapes import DIAMOND_K
from pipeline.run.params import GatesParams
from schemas import CardShape, Reason, Status
from stages.synthesize.design import CardDesign, Character
from stages.synthesize.tubes import HairBuild
from stages.synthesize.vrm import rot_y180

#: the paper's gates (supplementary B): the truth is the status a character has under
#: them, whatever a user's params.yaml says, so that the corpus does not move with it
PAPER_GATES = GatesParams(out="", min_recall=0.98, max_width_thickness=0.10, max_points=6000)
#: parameterize's default anchor percentile, which the truth's roots follow
ANCHOR_PERCENTILE = 95.0


#: how far the anchor of the data path may lie from the one :func:`guard_triangles`
#: estimates (metres): half the widest card, the mesh's reach beyond its centreline
ANCHOR_SLACK = 0.02


def guard_triangles(designs: list[CardDesign], others: np.ndarray) -> None:
    """Make diamonds of the triangle cards whose root the data path might take for their
    tip: the end nearer its anchor (0, y95, 0) of the normalized frame is the root, and a
    triangle card cannot be reversed exactly (its apex side follows the rebuilt frame).
    The anchor is estimated from the designs and ``others`` ((n, 3) points of the rest of
    the character, metres); a card is kept a triangle only when its root is nearer by
    more than the estimate's slack."""
    valid = [d for d in designs if d.defect is None]
    if not valid:
        return
    pts = np.concatenate([others, *(d.points for d in designs)])
    lo, hi = pts.min(0), pts.max(0)
    top = np.percentile([d.points[:, 1].max() for d in valid], ANCHOR_PERCENTILE)
    anchor = np.array([(lo[0] + hi[0]) / 2, top, (lo[2] + hi[2]) / 2])
    for d in valid:
        near_root = np.linalg.norm(d.points[0] - anchor)
        near_tip = np.linalg.norm(d.points[-1] - anchor)
        if d.k != DIAMOND_K and near_tip - near_root < 2 * ANCHOR_SLACK:
            d.k = DIAMOND_K


def expected(
    char: Character,
    designs: list[CardDesign],
    hair: HairBuild,
    norm_center: np.ndarray,
    norm_scale: float,
    gates: GatesParams,
) -> dict:
    """What a correct pipeline must find: status, reason, recall and the valid cards."""
    valid_card = np.array([d.defect is None for d in designs])
    used = np.unique(hair.faces)
    covered = np.zeros(len(hair.vertices), dtype=bool)
    covered[np.unique(hair.faces[valid_card[hair.face_card]])] = True
    recall = float(covered[used].mean()) if len(used) else 0.0
    turn = rot_y180 if char.vrm0 else (lambda a: a)
    cards = []
    for d in designs:
        if d.defect is not None:
            continue
        p = (turn(d.points) - norm_center) * norm_scale
        # extract turns VRM 0.x characters to face +z again
        p = rot_y180(p) if char.vrm0 else p
        w = d.width * norm_scale
        t = d.thickness * norm_scale
        cards.append(
            {
                "shape": CardShape.DIAMOND if d.k == DIAMOND_K else CardShape.TRIANGLE,
                "apex_side": 0 if d.k == DIAMOND_K else 1,
                "points": np.column_stack([p, w, t]),
            }
        )
    # root first as the data path decides it: the end nearer the anchor (0, y95, 0). A
    # card is designed root first; a card whose two ends lie on a bun may come out the
    # other way, and those are diamonds, whose reversal is exact
    if cards:
        top = np.percentile([c["points"][:, 1].max() for c in cards], ANCHOR_PERCENTILE)
        anchor = np.array([0.0, top, 0.0])
        for c in cards:
            p = c["points"]
            if np.linalg.norm(p[-1, :3] - anchor) < np.linalg.norm(p[0, :3] - anchor):
                if c["shape"] != CardShape.DIAMOND:
                    raise ValueError("a triangle card the data path would reverse")
                c["points"] = p[::-1].copy()
    # sequence order: atan2(mean_x, mean_z) ascending
    angle = np.array(
        [np.arctan2(c["points"][:, 0].mean(), c["points"][:, 2].mean()) for c in cards]
    )
    order = np.argsort(angle, kind="stable")
    cards = [cards[i] for i in order]
    n_points = int(sum(len(c["points"]) for c in cards))
    max_w = max((float(c["points"][:, 3:5].max()) for c in cards), default=0.0)
    if recall < gates.min_recall:
        reason = Reason.LOW_RECALL
    elif max_w > gates.max_width_thickness:
        reason = Reason.OUTLIER_WIDTH_THICKNESS
    elif n_points > gates.max_points:
        reason = Reason.TOO_MANY_POINTS
    else:
        reason = None
    causes: dict[str, int] = {}
    for d in designs:
        if d.defect:
            causes[d.defect] = causes.get(d.defect, 0) + 1
    return {
        "status": Status.ACCEPTED if reason is None else Status.REJECTED,
        "reason": reason,
        "recall": recall,
        "n_cards_valid": len(cards),
        "invalid_causes": causes,
        "cards": [{**c, "points": c["points"].tolist()} for c in cards],
    }
