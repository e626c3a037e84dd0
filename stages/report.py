"""Report: the HTML page of the shards (:mod:`pipeline.dataset.html_report`)."""

from __future__ import annotations

import logging

from pipeline.dataset.html_report import write_report_page
from pipeline.run.errors import stage_entry
from pipeline.run.params import load_params

STAGE = "report"


@stage_entry("report")
def main() -> None:
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    write_report_page(params.shards.out, params.report.out, params.execution)


if __name__ == "__main__":
    main()
