"""`animehair build`: the whole data path in memory per partition, same functions as DVC."""

from __future__ import annotations

import dataclasses
import logging
import shutil
from pathlib import Path

from pipeline.params import Params
from pipeline.stage import run_extract

log = logging.getLogger(__name__)


def build(
    input_dir: str | Path, out: str | Path, params: Params, *, pointclouds: bool = True
) -> dict:
    """extract -> ... -> parameterize per partition, then shards (+ point clouds) into ``out``."""
    from stages.pointclouds import build_pointclouds
    from stages.shards import SHARDS_DIR, build_shards

    out = Path(out)
    params = dataclasses.replace(
        params, input=dataclasses.replace(params.input, dir=str(input_dir))
    )
    work = out / "work"
    run_extract(params, work / "parameterized", chain=True)
    metrics = build_shards(work / "parameterized", out, params)
    if pointclouds:
        build_pointclouds(out / SHARDS_DIR, out / "pointclouds", params)
    shutil.rmtree(work)
    return metrics
