"""The per-hairstyle stages as one table, and the runners that DVC and `build` share.

Each per-hairstyle stage is a pure function ``record -> record | Rejected``. A DVC stage
maps it over the upstream artifact's parts (one output part per input part, same
index); ``animehair build`` chains the same functions in memory per partition of files.
Either way the report rows of rejected files travel with the artifact
(``report.parquet``: every rejection so far).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

import schemas
from pipeline import records as rec
from pipeline.executor import map_tasks
from pipeline.io import (
    input_files,
    part_path,
    read_report,
    reset_dir,
    stage_parts,
    write_report,
    write_table,
)
from pipeline.params import Params, load_params
from pipeline.records import Rejected, rejected_row

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StageSpec:
    name: str
    upstream: str  # params section whose `out` is the input artifact
    in_schema: pa.Schema
    out_schema: pa.Schema
    read: Callable[[pa.Table], list]
    write: Callable[[list], pa.Table]
    fn: Callable  # (record, section params) -> record | Rejected


@functools.cache
def _specs() -> dict[str, StageSpec]:
    from stages.gates import gate_cards
    from stages.merge import merge_mesh
    from stages.parameterize import parameterize_cards
    from stages.split import split_components
    from stages.standardize import standardize_cards
    from stages.units import find_units

    S = schemas
    return {
        "merge": StageSpec(
            "merge",
            "extract",
            S.HAIR_MESH_SCHEMA,
            S.HAIR_MESH_SCHEMA,
            rec.hair_meshes_from_table,
            rec.hair_meshes_to_table,
            merge_mesh,
        ),
        "split": StageSpec(
            "split",
            "merge",
            S.HAIR_MESH_SCHEMA,
            S.COMPONENTS_SCHEMA,
            rec.hair_meshes_from_table,
            rec.components_to_table,
            split_components,
        ),
        "units": StageSpec(
            "units",
            "split",
            S.COMPONENTS_SCHEMA,
            S.CARDS_SCHEMA,
            rec.components_from_table,
            rec.cards_to_table,
            find_units,
        ),
        "gates": StageSpec(
            "gates",
            "units",
            S.CARDS_SCHEMA,
            S.CARDS_SCHEMA,
            rec.cards_from_table,
            rec.cards_to_table,
            gate_cards,
        ),
        "standardize": StageSpec(
            "standardize",
            "gates",
            S.CARDS_SCHEMA,
            S.CARDS_SCHEMA,
            rec.cards_from_table,
            rec.cards_to_table,
            standardize_cards,
        ),
        "parameterize": StageSpec(
            "parameterize",
            "standardize",
            S.CARDS_SCHEMA,
            S.PARAMETERIZED_SCHEMA,
            rec.cards_from_table,
            lambda rows: rec.hairstyles_to_table(rows, S.PARAMETERIZED_SCHEMA),
            parameterize_cards,
        ),
    }


#: the per-hairstyle chain after extract, in order
CHAIN = ("merge", "split", "units", "gates", "standardize", "parameterize")


def apply_chain(record, params: Params, *, upto: str = "parameterize"):
    """Run one extracted record through the chain in memory; stops at a rejection."""
    specs = _specs()
    for name in CHAIN:
        if isinstance(record, Rejected):
            return record
        record = specs[name].fn(record, getattr(params, name))
        if name == upto:
            break
    return record


# ------------------------------------------------------------------ partition tasks


@dataclass(frozen=True)
class ExtractTask:
    root: str
    files: tuple[str, ...]
    out: str
    params: Params
    chain: bool = False  # True: run the whole chain in memory (build)


def extract_part(task: ExtractTask) -> list[dict]:
    """Extract (and, for build, parameterize) one partition of input files."""
    from stages.extract import extract_file

    kept, rejected = [], []
    for source in task.files:
        out = extract_file(Path(task.root) / source, source, task.params.extract)
        if task.chain:
            out = apply_chain(out, task.params)
        (rejected if isinstance(out, Rejected) else kept).append(out)
    if task.chain:
        table = rec.hairstyles_to_table(kept, schemas.PARAMETERIZED_SCHEMA)
    else:
        table = rec.hair_meshes_to_table(kept)
    write_table(table, task.out)
    return [rejected_row(r) for r in rejected]


@dataclass(frozen=True)
class PartTask:
    stage: str
    src: str
    out: str
    params: Params


def stage_part(task: PartTask) -> list[dict]:
    """One upstream part through one stage."""
    spec = _specs()[task.stage]
    table = schemas.read_table(task.src, spec.in_schema)
    kept, rejected = [], []
    section = getattr(task.params, task.stage)
    for record in spec.read(table):
        out = spec.fn(record, section)
        (rejected if isinstance(out, Rejected) else kept).append(out)
    write_table(spec.write(kept), task.out)
    return [rejected_row(r) for r in rejected]


def partitions(files: list[str], size: int) -> list[tuple[str, ...]]:
    """Consecutive, deterministic partitions of the sorted input list."""
    return [tuple(files[i : i + size]) for i in range(0, len(files), size)] or [()]


def run_extract(params: Params, out_dir: str | Path, *, chain: bool = False) -> Path:
    """Extract every input file, one part per partition; the report holds the rejects."""
    root = params.input.dir
    out_dir = reset_dir(out_dir)
    files = input_files(root)
    tasks = [
        ExtractTask(str(root), part, str(part_path(out_dir, i)), params, chain)
        for i, part in enumerate(partitions(files, params.extract.partition_size))
    ]
    rows = map_tasks(extract_part, tasks, execution=params.execution, desc="extract")
    write_report([r for part in rows for r in part], out_dir)
    log.info("extract: %d files, %d rejected", len(files), sum(len(p) for p in rows))
    return out_dir


def run_stage_dirs(name: str, params: Params, src_dir: str | Path, out_dir: str | Path) -> Path:
    src_dir = Path(src_dir)
    out_dir = reset_dir(out_dir)
    parts = stage_parts(src_dir)
    tasks = [
        PartTask(name, str(p), str(part_path(out_dir, i)), params) for i, p in enumerate(parts)
    ]
    rows = map_tasks(stage_part, tasks, execution=params.execution, desc=name)
    write_report(read_report(src_dir) + [r for part in rows for r in part], out_dir)
    return out_dir


def run_stage(name: str, params: Params | None = None) -> Path:
    """Entry point of ``python -m stages.<name>``: paths come from ``params.yaml``."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    params = params or load_params()
    if name == "extract":
        return run_extract(params, params.extract.out)
    spec = _specs()[name]
    return run_stage_dirs(
        name, params, getattr(params, spec.upstream).out, getattr(params, name).out
    )
