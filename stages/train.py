"""Train: the CHARM transformer (the cpu_tiny preset by default) on the curated shards.

The model code lives in ``model/``; this is the DVC stage's thin entry point.
"""

from __future__ import annotations


def main() -> None:
    from model.train import stage_main

    stage_main()


if __name__ == "__main__":
    main()
