"""Standardize: triangle units become diamonds (paper, supplementary C).

The apex of an isosceles triangle ring is reflected across its base edge: the diamond's
centre is the base midpoint, its diagonals the base (w) and twice the height (t). The
original shape stays in ``card_k`` and the apex side is recorded at parameterization,
so the triangle can be rebuilt.
"""

from __future__ import annotations

import dataclasses

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import Cards
from pipeline.geometry.arrays import card_index
from pipeline.geometry.shapes import triangles_to_diamonds
from pipeline.run.errors import stage_entry
from pipeline.run.params import StandardizeParams
from pipeline.run.runner import StageSpec, run_stage

STAGE = "standardize"


def standardize_cards(cards: Cards, p: StandardizeParams | None = None) -> Cards:
    if cards.standardized:
        return cards
    point_k = cards.card_k[card_index(cards.card_length)]
    points, axis_b = triangles_to_diamonds(cards.points, cards.axis_b, point_k)
    return dataclasses.replace(cards, points=points, axis_b=axis_b, standardized=True)


SPEC = StageSpec(
    name=STAGE,
    upstream="gates",
    in_schema=schemas.CARDS_SCHEMA,
    out_schema=schemas.CARDS_SCHEMA,
    read=rec.cards_from_table,
    write=rec.cards_to_table,
    fn=standardize_cards,
)


@stage_entry("standardize")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
