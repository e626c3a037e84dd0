"""Artifact I/O: atomic Parquet writes, stage directories, input discovery."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from pipeline.dataset import arrow
from pipeline.run.errors import existing_dir
from pipeline.run.layout import report_path

INPUT_SUFFIXES = (".vrm", ".glb", ".gltf")
#: Parquet settings shared by every artifact (deterministic bytes for equal tables).
#: Dictionary encoding is only worth it for strings; floating-point columns are written
#: byte-stream-split, which zstd compresses better and faster.
PARQUET_OPTIONS = {"compression": "zstd", "write_statistics": True}


def parquet_options(schema: pa.Schema) -> dict:
    """Writer options for a table of ``schema``."""
    floats, strings = [], []
    for f in schema:
        t = f.type
        inner = t.value_type if pa.types.is_list(t) else t
        path = f"{f.name}.list.element" if pa.types.is_list(t) else f.name
        if pa.types.is_floating(inner):
            floats.append(path)
        elif pa.types.is_string(inner):
            strings.append(path)
    return {
        **PARQUET_OPTIONS,
        "use_dictionary": strings or False,
        "use_byte_stream_split": floats or False,
    }


def atomic_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def write_table(
    table: pa.Table,
    path: str | Path,
    *,
    row_group_size: int | None = None,
    metadata: dict[bytes, bytes] | None = None,
) -> Path:
    """Write Parquet under a temporary name, fsync, then rename into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if metadata:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **metadata})
    tmp = atomic_path(path)
    try:
        pq.write_table(table, tmp, row_group_size=row_group_size, **parquet_options(table.schema))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json(obj, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = atomic_path(path)
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)
    return path


def reset_dir(path: str | Path) -> Path:
    """Empty a stage's output directory (DVC also removes outs before running a stage);
    returns its absolute path (tasks name their files absolutely, for any worker)."""
    import shutil

    path = Path(path).resolve()
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


def remove_tree(path: str | Path, *, settle_s: float = 10.0) -> None:
    """``shutil.rmtree`` that outlasts a late writer: a task the scheduler gave up on
    (its worker was declared dead) may still be finishing its last write into a run's
    folder. Retried for ``settle_s`` seconds, then the error is raised."""
    import shutil
    import time

    path = Path(path)
    deadline = time.monotonic() + settle_s
    while path.exists():
        try:
            shutil.rmtree(path)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def report_table(rows: Sequence[dict]) -> pa.Table:
    """Report rows (dicts; a missing key is null) as ``REPORT_SCHEMA``."""
    rows = list(rows)
    s = schemas.REPORT_SCHEMA
    columns = [arrow.array([r.get(f.name) for r in rows], f.type) for f in s]
    return pa.Table.from_arrays(columns, schema=s)


def read_report(stage_dir: str | Path) -> list[dict]:
    path = report_path(stage_dir)
    if not path.exists():
        return []
    return schemas.read_table(path, schemas.REPORT_SCHEMA).to_pylist()


def write_report(rows: Sequence[dict], stage_dir: str | Path) -> Path:
    rows = sorted(rows, key=lambda r: r["source"])
    return write_table(report_table(rows), report_path(stage_dir))


def input_files(root: str | Path) -> list[str]:
    """Character files under ``root`` (relative POSIX paths, sorted)."""
    root = existing_dir(root, "input folder")
    found = [
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and p.suffix.lower() in INPUT_SUFFIXES and not p.name.startswith(".")
    ]
    return sorted(found)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
