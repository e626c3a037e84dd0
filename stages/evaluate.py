"""Evaluate: generate from the test split's point clouds and score (model/evaluate.py)."""

from __future__ import annotations

from pipeline.run.errors import stage_entry


@stage_entry("evaluate")
def main() -> None:
    from model.evaluate import stage_main

    stage_main()


if __name__ == "__main__":
    main()
