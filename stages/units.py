"""Units: find each component's two ends, walk its rings, validate the repeating unit
(the rules: :mod:`pipeline.geometry.rings`), and count the vertex recall."""

from __future__ import annotations

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.records import Cards, Components, with_stats
from pipeline.geometry.rings import analyze_cards
from pipeline.run.errors import stage_entry
from pipeline.run.params import UnitsParams
from pipeline.run.runner import StageSpec, run_stage
from schemas import CARD_CAUSES

STAGE = "units"


def valid_card_faces(comps: Components, *, min_rings: int = 3) -> np.ndarray:
    """The faces of ``comps`` that belong to valid cards, (f, 3) int64."""
    res = analyze_cards(
        comps.vertices,
        comps.faces,
        comps.face_component,
        comps.component_watertight,
        min_rings=min_rings,
    )
    return comps.faces[(res["cause"] == 0)[comps.face_component]]


def find_units(comps: Components, p: UnitsParams) -> Cards:
    res = analyze_cards(
        comps.vertices,
        comps.faces,
        comps.face_component,
        comps.component_watertight,
        min_rings=p.min_rings,
    )
    cause = res["cause"]
    valid = cause == 0
    # recall: merged vertices covered by a valid card
    covered = np.zeros(comps.n_merged_vertices, dtype=bool)
    covered[comps.vertex_origin[valid[res["vertex_component"]]]] = True
    recall = float(covered.mean()) if comps.n_merged_vertices else 0.0
    counts = np.bincount(cause, minlength=len(CARD_CAUSES) + 1)
    stats = {f"n_cards_{cc.value}": int(counts[i + 1]) for i, cc in enumerate(CARD_CAUSES)}
    cards = Cards(
        comps.ident,
        res["card_length"],
        res["card_k"],
        res["points"],
        res["axis_a"],
        res["axis_b"],
        standardized=False,
        stats=comps.stats,
    )
    return with_stats(
        cards,
        n_cards_valid=int(valid.sum()),
        n_cards_invalid=int((~valid).sum()),
        recall=recall,
        **stats,
    )


SPEC = StageSpec(
    name=STAGE,
    upstream="split",
    in_schema=schemas.COMPONENTS_SCHEMA,
    out_schema=schemas.CARDS_SCHEMA,
    read=rec.components_from_table,
    write=rec.cards_to_table,
    fn=find_units,
)


@stage_entry("units")
def main() -> None:
    run_stage(SPEC)


if __name__ == "__main__":
    main()
