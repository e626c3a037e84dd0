"""Shards: de-duplicated hairstyles with stable splits, the quality report, the metrics.

Output layout (DESIGN section 4)::

    OUT/shards/shard-00000.parquet   hairstyles, HAIRSTYLE_SCHEMA, zstd
    OUT/report.parquet               one row per input file
    OUT/metrics.json                 counts by status and reason, shard summary

Two hairstyles whose quantized control points are identical are one hairstyle: the
first by source path is kept, the others are reported as ``duplicate``. Splits are a
function of that geometry hash, so copies can never straddle train and test.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from pipeline import records as rec
from pipeline.io import (
    PARQUET_OPTIONS,
    atomic_path,
    read_report,
    stage_parts,
    write_json,
    write_report,
)
from pipeline.params import Params, ShardsParams
from pipeline.records import Hairstyle, report_row
from schemas import META_PARAMS_HASH, Reason, Status

log = logging.getLogger(__name__)

STAGE = "shards"
SHARDS_DIR = "shards"
SPLITS = ("train", "val", "test")


def geometry_hash(h: Hairstyle, quantum: float) -> str:
    """sha256 of the card lengths and the control points quantized to ``quantum``."""
    values = np.column_stack([h.points, h.width, h.thickness])
    q = np.round(values / quantum).astype(np.int64)
    digest = hashlib.sha256()
    digest.update(np.asarray(h.card_length, dtype=np.int64).tobytes())
    digest.update(q.tobytes())
    return digest.hexdigest()


def assign_splits(hashes: list[str], p: ShardsParams) -> list[str]:
    """Test: the ``test_size`` hairstyles of lowest hash; val: the next ``val_size``."""
    order = sorted(range(len(hashes)), key=lambda i: hashes[i])
    split = ["train"] * len(hashes)
    for rank, i in enumerate(order):
        if rank < p.test_size:
            split[i] = "test"
        elif rank < p.test_size + p.val_size:
            split[i] = "val"
    return split


class ShardWriter:
    """Writes rows into size-capped shards, each under a temporary name until closed."""

    def __init__(self, out_dir: Path, p: ShardsParams, metadata: dict[bytes, bytes]):
        self.dir = out_dir
        self.p = p
        self.schema = schemas.HAIRSTYLE_SCHEMA.with_metadata(
            {**schemas.HAIRSTYLE_SCHEMA.metadata, **metadata}
        )
        self.index = 0
        self.rows_in_shard = 0
        self.writer: pq.ParquetWriter | None = None
        self.tmp: Path | None = None
        self.paths: list[Path] = []

    def _open(self) -> None:
        path = self.dir / f"shard-{self.index:05d}.parquet"
        self.tmp = atomic_path(path)
        self.writer = pq.ParquetWriter(self.tmp, self.schema, **PARQUET_OPTIONS)
        self.paths.append(path)

    def _close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.tmp.replace(self.paths[-1])
            self.writer = None
            self.index += 1
            self.rows_in_shard = 0

    def write(self, table: pa.Table) -> None:
        start = 0
        while start < table.num_rows:
            if self.writer is None:
                self._open()
            room = self.p.hairstyles_per_shard - self.rows_in_shard
            chunk = table.slice(start, room)
            self.writer.write_table(
                chunk.replace_schema_metadata(self.schema.metadata),
                row_group_size=self.p.row_group_size,
            )
            self.rows_in_shard += chunk.num_rows
            start += chunk.num_rows
            if self.rows_in_shard >= self.p.hairstyles_per_shard:
                self._close()

    def close(self) -> list[Path]:
        self._close()
        return self.paths


def build_shards(param_dir: str | Path, out_dir: str | Path, params: Params) -> dict:
    """Dedup, split and write the shards, the final report and the metrics."""
    p = params.shards
    param_dir, out_dir = Path(param_dir), Path(out_dir)
    parts = stage_parts(param_dir)
    # pass 1: geometry hashes (one part in memory at a time)
    entries = []  # (source, part, row, hash, hairstyle_id)
    for pi, path in enumerate(parts):
        table = schemas.read_table(path, schemas.PARAMETERIZED_SCHEMA)
        for ri, h in enumerate(rec.hairstyles_from_table(table)):
            entries.append(
                (h.ident.source, pi, ri, geometry_hash(h, p.hash_quantum), h.ident.hairstyle_id)
            )
    entries.sort()
    first_of: dict[str, tuple[str, str]] = {}
    keep: dict[tuple[int, int], int] = {}
    duplicates: dict[tuple[int, int], tuple[str, str]] = {}
    for source, pi, ri, ghash, hid in entries:
        if ghash in first_of:
            duplicates[(pi, ri)] = first_of[ghash]
        else:
            first_of[ghash] = (source, hid)
            keep[(pi, ri)] = len(keep)
    kept_hashes = [None] * len(keep)
    for _source, pi, ri, ghash, _hid in entries:
        if (pi, ri) in keep:
            kept_hashes[keep[(pi, ri)]] = ghash
    splits = assign_splits(kept_hashes, p)

    # pass 2: write shards in source order
    shard_dir = out_dir / SHARDS_DIR
    shard_dir.mkdir(parents=True, exist_ok=True)
    for old in shard_dir.glob("*.parquet"):
        old.unlink()
    counts = Counter(splits)
    meta = {
        META_PARAMS_HASH: params.hash().encode(),
        b"animehair.n_hairstyles": str(len(keep)).encode(),
        **{f"animehair.n_{s}".encode(): str(counts.get(s, 0)).encode() for s in SPLITS},
    }
    writer = ShardWriter(shard_dir, p, meta)
    report = read_report(param_dir)
    order = {(pi, ri): n for n, (_s, pi, ri, _h, _i) in enumerate(entries)}
    n_points = 0
    for pi, path in enumerate(parts):
        table = schemas.read_table(path, schemas.PARAMETERIZED_SCHEMA)
        rows = rec.hairstyles_from_table(table)
        kept = []
        for ri, h in enumerate(rows):
            key = (pi, ri)
            if key in duplicates:
                src, hid = duplicates[key]
                report.append(
                    report_row(
                        h.ident,
                        status=Status.REJECTED,
                        reason=Reason.DUPLICATE,
                        stage=STAGE,
                        message=f"same geometry as {src} ({hid})",
                        stats=h.stats,
                    )
                )
                continue
            split = splits[keep[key]]
            kept.append((order[key], dataclasses.replace(h, split=split)))
            report.append(
                report_row(
                    h.ident,
                    status=Status.ACCEPTED,
                    reason=None,
                    stage=STAGE,
                    message=None,
                    stats=h.stats,
                )
            )
            n_points += len(h.points)
        kept.sort(key=lambda t: t[0])
        if kept:
            writer.write(rec.hairstyles_to_table([h for _, h in kept]))
    shard_paths = writer.close()
    write_report(report, out_dir)
    metrics = summarize(report, n_shards=len(shard_paths), n_points=n_points, split_counts=counts)
    write_json(metrics, out_dir / "metrics.json")
    return metrics


def summarize(report: list[dict], *, n_shards: int, n_points: int, split_counts: Counter) -> dict:
    """Counts by status and reason, totals and the shard summary."""
    status = Counter(r["status"] for r in report)
    reasons = Counter(r["reason"] for r in report if r["reason"])
    return {
        "inputs": len(report),
        "accepted": status.get(Status.ACCEPTED, 0),
        "rejected": status.get(Status.REJECTED, 0),
        "reasons": {r.value: reasons.get(r.value, 0) for r in Reason},
        "shards": {
            "files": n_shards,
            "hairstyles": sum(split_counts.values()),
            "control_points": n_points,
            **{s: split_counts.get(s, 0) for s in SPLITS},
        },
    }


def main() -> None:
    from pipeline.params import load_params

    logging.basicConfig(level=logging.INFO)
    params = load_params()
    metrics = build_shards(params.parameterize.out, params.shards.out, params)
    write_json(metrics, Path("metrics") / "shards.json")


if __name__ == "__main__":
    main()
