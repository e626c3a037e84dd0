"""Stats: what is in the shards, as DVC metrics and plots (:mod:`pipeline.dataset.statistics`)."""

from __future__ import annotations

import logging

from pipeline.dataset.statistics import compute_stats, format_table
from pipeline.run.errors import stage_entry
from pipeline.run.io import write_json
from pipeline.run.layout import report_path
from pipeline.run.params import load_params

log = logging.getLogger(__name__)

STAGE = "stats"


@stage_entry("stats")
def main() -> None:
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    shards = params.shards.out
    summary = compute_stats(shards, report=report_path(shards), plot_dir=params.stats.out)
    write_json(summary, params.stats.metrics)
    log.info("\n%s", format_table(summary))


if __name__ == "__main__":
    main()
