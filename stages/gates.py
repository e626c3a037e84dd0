"""Gates: at least one valid card and the vertex recall, then outlier widths/thicknesses,
then the point budget."""

from __future__ import annotations

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import Cards, Rejected, with_stats
from pipeline.geometry.arrays import card_index
from pipeline.geometry.shapes import unit_dims
from pipeline.run.errors import stage_entry
from pipeline.run.params import GatesParams
from pipeline.run.runner import StageSpec, run_stage
from schemas import Reason

STAGE = "gates"


def gate_cards(cards: Cards, p: GatesParams) -> Cards | Rejected:
    """Pass the hairstyle on, or reject it with the first gate it fails."""
    point_k = cards.card_k[card_index(cards.card_length)]
    da, db = unit_dims(cards.axis_a, cards.axis_b, point_k, standardized=cards.standardized)
    big = float(np.maximum(da, db).max()) if len(da) else 0.0
    small = float(np.minimum(da, db).max()) if len(da) else 0.0
    n_points = int(len(cards.points))
    cards = with_stats(cards, max_width=big, max_thickness=small, n_points=n_points)
    recall = cards.stats["recall"]
    if len(cards.card_length) == 0:  # whatever min_recall says: nothing to keep
        msg = f"no valid card (vertex recall {recall:.4f})"
        return Rejected(cards.ident, Reason.LOW_RECALL, STAGE, msg, cards.stats)
    if recall < p.min_recall:
        msg = f"vertex recall {recall:.4f} < {p.min_recall}"
        return Rejected(cards.ident, Reason.LOW_RECALL, STAGE, msg, cards.stats)
    if big > p.max_width_thickness:
        msg = f"a width or thickness of {big:.4f} > {p.max_width_thickness}"
        return Rejected(cards.ident, Reason.OUTLIER_WIDTH_THICKNESS, STAGE, msg, cards.stats)
    if n_points > p.max_points:
        msg = f"{n_points} control points > {p.max_points}"
        return Rejected(cards.ident, Reason.TOO_MANY_POINTS, STAGE, msg, cards.stats)
    return cards


SPEC = StageSpec(
    name=STAGE,
    upstream="units",
    in_schema=schemas.CARDS_SCHEMA,
    out_schema=schemas.CARDS_SCHEMA,
    read=rec.cards_from_table,
    write=rec.cards_to_table,
    fn=gate_cards,
)


@stage_entry("gates")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
