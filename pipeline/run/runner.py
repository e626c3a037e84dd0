"""Running per-hairstyle stages: over DVC artifacts part by part, or chained in memory.

A per-hairstyle stage is a pure function ``record -> record | Rejected`` plus the
:class:`StageSpec` its module declares (``SPEC``): its upstream, schemas and the
reader / writer of its records. This runner knows no stage by name; it maps a spec over
its upstream artifact's parts (one output part per input part, same index) for
``python -m stages.<name>``, or chains several specs in memory per partition of input
files (``animehair build``). Either way the report rows of rejected files travel with the
artifact (``report.parquet``: every rejection so far).

The first stage of a chain reads input files: its spec has ``upstream=None`` and its
function takes a :class:`SourceFile`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from pipeline.dataset import arrow
from pipeline.dataset.records import Identity, Rejected, placeholder_identity, rejected_row
from pipeline.run.claims import Claims
from pipeline.run.executor import Isolation, map_tasks
from pipeline.run.io import input_files, read_report, reset_dir, write_report, write_table
from pipeline.run.layout import claims_dir, part_path, stage_parts, sub_part_path
from pipeline.run.params import Params, load_params

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SourceFile:
    """One input file: its path and its name relative to the input folder."""

    path: Path
    source: str


@dataclass(frozen=True)
class StageSpec:
    """What a per-hairstyle stage is, for the runner.

    ``fn(record, section)`` gets the stage's own params section (``params.<name>``),
    or what ``section(params)`` picks when the stage reads more than its own.
    ``upstream`` names the params section whose ``out`` is the input artifact, or None
    for the stage that reads the input files (``in_schema`` and ``read`` unused then).
    """

    name: str
    upstream: str | None
    in_schema: pa.Schema | None
    out_schema: pa.Schema
    read: Callable[[pa.Table], list] | None
    write: Callable[[Sequence], pa.Table]
    fn: Callable
    section: Callable[[Params], Any] | None = None
    #: ``key(record)``: records of equal keys are one hairstyle, so in a run over input
    #: files only the first by source goes on past this stage (pipeline/run/claims.py)
    key: Callable[[Any], str] | None = None

    def params_of(self, params: Params):
        return self.section(params) if self.section else getattr(params, self.name)


def apply_chain(record, specs: Sequence[StageSpec], params: Params, claims: Claims | None = None):
    """Run one record through ``specs`` in order; stops at the first rejection. With
    ``claims`` (a run over input files, see :class:`FileTask`), None when an earlier file
    by source has the key of a spec that declares one (its ``duplicate`` row comes from
    :meth:`Claims.resolve`)."""
    for spec in specs:
        if isinstance(record, Rejected):
            return record
        record = spec.fn(record, spec.params_of(params))
        if claims is None or spec.key is None or isinstance(record, Rejected):
            continue
        template = Rejected(record.ident, schemas.Reason.DUPLICATE, spec.name, "")
        if not claims.claim(spec.key(record), template):
            return None
    return record


def _kept_and_rejected(outputs) -> tuple[list, list[dict]]:
    kept = [o for o in outputs if not isinstance(o, Rejected)]
    return kept, [rejected_row(o) for o in outputs if isinstance(o, Rejected)]


# ------------------------------------------------------------------ partition tasks


@dataclass(frozen=True)
class FileTask:
    """A partition of input files through a chain that starts at the file-reading stage."""

    root: str
    files: tuple[str, ...]
    out: str
    params: Params
    specs: tuple[StageSpec, ...]
    claims: str


def file_part(task: FileTask) -> list[dict]:
    """One partition of input files through the task's chain; returns its report rows."""
    claims = Claims(task.claims, out=task.out)
    outputs = [
        apply_chain(SourceFile(Path(task.root) / f, f), task.specs, task.params, claims)
        for f in task.files
    ]
    kept, rows = _kept_and_rejected([o for o in outputs if o is not None])
    if Path(task.out).parent.is_dir():  # else the run is over: a task given up for dead
        write_table(task.specs[-1].write(kept), task.out)
    return rows


def _chain_name(specs: Sequence[StageSpec]) -> str:
    return specs[0].name if len(specs) == 1 else f"{specs[0].name}..{specs[-1].name}"


def _crash_row(ident: Identity, stage: str, message: str) -> dict:
    return rejected_row(
        Rejected(
            ident,
            schemas.Reason.WORKER_CRASHED,
            stage,
            f"the worker died running this file, twice ({message})",
        )
    )


def _split_files(task: FileTask) -> list[FileTask]:
    Path(task.out).unlink(missing_ok=True)  # a part the dead worker may have finished
    if len(task.files) <= 1:
        return [task]
    return [
        dataclasses.replace(task, files=(f,), out=str(sub_part_path(task.out, j)))
        for j, f in enumerate(task.files)
    ]


def _crashed_file(task: FileTask, message: str) -> list[dict]:
    (source,) = task.files
    path = Path(task.root) / source
    try:
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        sha = "0" * 64
    return [_crash_row(placeholder_identity(source, sha), _chain_name(task.specs), message)]


def _concat(parts: list[list[dict]]) -> list[dict]:
    return [r for p in parts for r in p]


FILE_ISOLATION = Isolation(split=_split_files, crashed=_crashed_file, combine=_concat)


@dataclass(frozen=True)
class PartTask:
    """One upstream part (or some of its rows) through one stage."""

    spec: StageSpec
    src: str
    out: str
    params: Params
    rows: tuple[int, ...] | None = None  # all of them


def stage_part(task: PartTask) -> list[dict]:
    spec = task.spec
    table = schemas.read_table(task.src, spec.in_schema)
    if task.rows is not None:
        table = table.take(arrow.array(task.rows, pa.int64()))
    section = spec.params_of(task.params)
    kept, rows = _kept_and_rejected([spec.fn(r, section) for r in spec.read(table)])
    write_table(spec.write(kept), task.out)
    return rows


def _split_rows(task: PartTask) -> list[PartTask]:
    Path(task.out).unlink(missing_ok=True)
    n = pq.ParquetFile(task.src).metadata.num_rows
    rows = task.rows if task.rows is not None else tuple(range(n))
    if len(rows) <= 1:
        return [dataclasses.replace(task, rows=tuple(rows))]
    return [dataclasses.replace(task, rows=(r,), out=str(sub_part_path(task.out, r))) for r in rows]


def _crashed_row(task: PartTask, message: str) -> list[dict]:
    table = pq.read_table(task.src, columns=["source", "source_sha256"])
    row = table.slice(task.rows[0], 1).to_pylist()[0]
    ident = placeholder_identity(row["source"], row["source_sha256"])
    return [_crash_row(ident, task.spec.name, message)]


PART_ISOLATION = Isolation(split=_split_rows, crashed=_crashed_row, combine=_concat)


def partitions(files: list[str], size: int) -> list[tuple[str, ...]]:
    """Consecutive, deterministic partitions of the sorted input list."""
    return [tuple(files[i : i + size]) for i in range(0, len(files), size)] or [()]


def run_files(
    params: Params, out_dir: str | Path, specs: Sequence[StageSpec], *, keep_claims: bool = False
) -> Path:
    """Every input file through ``specs``, one output part per partition; the report
    holds the rejects. ``keep_claims`` leaves the claims folder (``claims_dir(out_dir)``,
    thousands of small files) for a caller that deletes ``out_dir`` later anyway, at a
    moment when the workers are busy (``animehair build``)."""
    root = Path(params.input.dir).resolve()  # tasks may run on other machines' workers
    out_dir = reset_dir(out_dir)
    files = input_files(root)
    claims = Claims(claims_dir(out_dir))
    claims.root.mkdir()
    part_path(out_dir, 0).parent.mkdir()
    tasks = [
        FileTask(
            str(root), part, str(part_path(out_dir, i)), params, tuple(specs), str(claims.root)
        )
        for i, part in enumerate(partitions(files, params.extract.partition_size))
    ]
    desc = _chain_name(specs)
    rows = map_tasks(
        file_part,
        tasks,
        execution=params.execution,
        desc=desc,
        isolation=FILE_ISOLATION,
        cost=[sum(_size(root / f) for f in t.files) for t in tasks],
    )
    duplicates, late = claims.resolve()
    drops = [DropTask(p, tuple(sorted(s)), specs[-1].out_schema) for p, s in sorted(late.items())]
    map_tasks(drop_sources, drops, execution=params.execution, desc="late duplicates")
    if not keep_claims:
        claims.remove()
    # a later file of a key that went on (it claimed first) and was rejected further down
    # has a row of its own too: its duplicate row replaces it, one row per file
    superseded = {r["source"] for r in duplicates}
    report = [r for part in rows for r in part if r["source"] not in superseded] + duplicates
    write_report(report, out_dir)
    log.info(
        "%s: %d files, %d rejected, %d exact duplicates (%d found late)",
        desc,
        len(files),
        len(report),
        len(duplicates),
        sum(len(s) for s in late.values()),
    )
    return out_dir


def _size(path: Path) -> int:
    """A file's bytes: a partition's cost is about its files' bytes (0 for a file gone
    since the listing; its task reports it)."""
    try:
        return path.stat().st_size
    except OSError:
        return 0


@dataclass(frozen=True)
class DropTask:
    """A part to rewrite without the rows of ``sources``, read as ``schema``."""

    part: str
    sources: tuple[str, ...]
    schema: pa.Schema


def drop_sources(task: DropTask) -> None:
    """Rewrite a part without the rows of ``task.sources``: the later files of a key whose
    chain went on because they claimed it first (both tasks running at once). It is
    written as its task would have written it without them. One task per part, on the
    workers: they are idle between the chain and the next step."""
    import pyarrow.compute as pc  # slow to import: kept out of the workers' start-up

    table = schemas.read_table(task.part, task.schema)
    sources = arrow.array(list(task.sources), pa.string())
    keep = pc.invert(pc.is_in(table.column("source"), sources))
    write_table(table.filter(keep).combine_chunks(), task.part)


def run_parts(spec: StageSpec, params: Params, src_dir: str | Path, out_dir: str | Path) -> Path:
    """One stage over every part of its upstream artifact."""
    src_dir = Path(src_dir).resolve()
    out_dir = reset_dir(out_dir)
    tasks = [
        PartTask(spec, str(p), str(part_path(out_dir, i)), params)
        for i, p in enumerate(stage_parts(src_dir))
    ]
    rows = map_tasks(
        stage_part, tasks, execution=params.execution, desc=spec.name, isolation=PART_ISOLATION
    )
    write_report(read_report(src_dir) + [r for part in rows for r in part], out_dir)
    return out_dir


def run_stage(spec: StageSpec, params: Params | None = None) -> Path:
    """``python -m stages.<name>``: the stage's artifact from its upstream's, paths from
    ``params.yaml``."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    params = params or load_params()
    out = getattr(params, spec.name).out
    if spec.upstream is None:
        return run_files(params, out, [spec])
    return run_parts(spec, params, getattr(params, spec.upstream).out, out)
