"""Report: the HTML page of the shards (:mod:`pipeline.dataset.html_report`), with the
rejected files' hair from the split stage's components (what the data path read)."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq

from pipeline.dataset import records as rec
from pipeline.dataset.html_report import write_report_page
from pipeline.run.errors import stage_entry
from pipeline.run.layout import stage_parts
from pipeline.run.params import load_params

STAGE = "report"


def split_meshes(split_dir: str | Path):
    """The components of the given hairstyle ids in a split artifact, a part at a time
    (only their rows are read)."""

    def meshes(ids: set[str]) -> Iterator[rec.Components]:
        if not ids:
            return
        for part in stage_parts(split_dir):
            table = pq.read_table(part, filters=[("hairstyle_id", "in", sorted(ids))])
            if table.num_rows:
                yield from rec.components_from_table(table)

    return meshes


@stage_entry("report")
def main() -> None:
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    write_report_page(
        params.shards.out,
        params.report.out,
        params.execution,
        rejected_meshes=split_meshes(params.split.out),
    )


if __name__ == "__main__":
    main()
