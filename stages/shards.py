"""Shards: de-duplicated hairstyles with stable splits, the quality report, the metrics.

Output layout::

    OUT/shards/shard-SPLIT-00000.parquet  hairstyles of one split, HAIRSTYLE_SCHEMA, zstd
    OUT/DATASET.md                   the dataset card (pipeline/dataset/dataset_card.py)
    OUT/report.parquet               one row per input file
    OUT/metrics.json                 counts by status and reason, shard summary

Two hairstyles whose quantized control points are identical are one hairstyle: the
first by source path is kept, the others are reported as ``duplicate``. (Exact copies
never get here: extract's key stops them, pipeline/run/claims.py.) Splits are a function of
that geometry hash, so copies can never straddle train and test.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections import Counter
from collections.abc import Callable
from pathlib import Path, PurePosixPath

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from pipeline.dataset import arrow
from pipeline.dataset import records as rec
from pipeline.dataset.dataset_card import write_card
from pipeline.dataset.records import report_row
from pipeline.formats.provenance import Provenance
from pipeline.run.errors import stage_entry
from pipeline.run.io import atomic_path, parquet_options, read_report, write_json, write_report
from pipeline.run.layout import metrics_path, shard_path, shards_dir, stage_parts
from pipeline.run.params import Params, ShardsParams, load_params
from schemas import META_PARAMS_HASH, Reason, Status

log = logging.getLogger(__name__)

STAGE = "shards"
SPLITS = ("train", "val", "test")


def _hash_rows(card_length: np.ndarray, values: np.ndarray, quantum: float) -> str:
    """sha256 of the card lengths and the (p, 5) control points quantized to ``quantum``."""
    q = np.round(values / quantum).astype(np.int64)
    digest = hashlib.sha256()
    digest.update(card_length.astype(np.int64).tobytes())
    digest.update(np.ascontiguousarray(q).tobytes())
    return digest.hexdigest()


HASH_COLUMNS = ["x", "y", "z", "width", "thickness"]


def table_hashes(table: pa.Table, quantum: float) -> list[str]:
    """The geometry hash (:func:`_hash_rows`) of every row of a hairstyle table."""
    cols = [table.column(c).combine_chunks() for c in HASH_COLUMNS]
    offsets = arrow.list_offsets(cols[0])
    values = np.stack([arrow.to_numpy(c.values).astype(np.float64) for c in cols], axis=1)  # (p, 5)
    lens = table.column("card_length").combine_chunks()
    loff, lval = arrow.list_offsets(lens), arrow.to_numpy(lens.values)
    return [
        _hash_rows(lval[loff[i] : loff[i + 1]], values[offsets[i] : offsets[i + 1]], quantum)
        for i in range(table.num_rows)
    ]


def assign_splits(hashes: list[str], p: ShardsParams, train: list[bool] | None = None) -> list[str]:
    """Test: the ``test_size`` hairstyles of lowest hash; val: the next ``val_size``; the
    rest, and every one that ``train`` marks, train."""
    train = train or [False] * len(hashes)
    order = sorted((i for i in range(len(hashes)) if not train[i]), key=lambda i: hashes[i])
    split = ["train"] * len(hashes)
    for rank, i in enumerate(order):
        if rank < p.test_size:
            split[i] = "test"
        elif rank < p.test_size + p.val_size:
            split[i] = "val"
    return split


def read_train_list(path: str | Path) -> set[str]:
    """The ids of an official ``train_list.json`` (``d/id``, PAniC-3D's VroidHub layout)."""
    ids = json.loads(Path(path).read_text())
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise ValueError(f"{path}: not a JSON list of ids")
    return {i.strip("/") for i in ids}


def holds_listed_id(source: str, ids: set[str]) -> bool:
    """Whether the path holds one of ``ids`` as consecutive components (the file's name
    without its suffix standing for the last): ``vroid/3/123.vrm`` holds ``3/123``."""
    parts = PurePosixPath(source).with_suffix("").parts
    return any(
        "/".join(parts[i:j]) in ids for i in range(len(parts)) for j in range(i + 1, len(parts) + 1)
    )


class ShardWriter:
    """Writes rows into size-capped shards of full row groups, each shard under a temporary
    name until closed.

    Rows are buffered into groups of exactly ``row_group_size`` (the last of a shard may
    be shorter), so the bytes do not depend on how the input was partitioned.
    ``on_group(shard, index, table)``, when given, gets every row group as it is written:
    the shard's final path, the group's index in it and its rows.
    """

    def __init__(
        self,
        root: Path,
        split: str,
        p: ShardsParams,
        metadata: dict[bytes, bytes],
        on_group: Callable[[Path, int, pa.Table], None] | None = None,
    ):
        self.root, self.split = root, split
        self.p = p
        self.on_group = on_group
        self.group = min(p.row_group_size, p.hairstyles_per_shard)
        self.schema = schemas.HAIRSTYLE_SCHEMA.with_metadata(
            {**schemas.HAIRSTYLE_SCHEMA.metadata, **metadata}
        )
        self.index = 0
        self.rows_in_shard = 0
        self.pending: list[pa.Table] = []
        self.n_pending = 0
        self.writer: pq.ParquetWriter | None = None
        self.tmp: Path | None = None
        self.paths: list[Path] = []

    def _open(self) -> None:
        path = shard_path(self.root, self.split, self.index)
        self.tmp = atomic_path(path)
        self.writer = pq.ParquetWriter(self.tmp, self.schema, **parquet_options(self.schema))
        self.paths.append(path)

    def _close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.tmp.replace(self.paths[-1])
            self.writer = None
            self.index += 1
            self.rows_in_shard = 0

    def _emit(self, n: int) -> None:
        """Write the first ``n`` pending rows as one row group."""
        table = pa.concat_tables(self.pending)
        if self.writer is None:
            self._open()
        group = table.slice(0, n).replace_schema_metadata(self.schema.metadata)
        self.writer.write_table(group, row_group_size=n)
        if self.on_group is not None:  # every earlier group of this shard is a full one
            self.on_group(self.paths[-1], self.rows_in_shard // self.group, group)
        rest = table.slice(n)
        self.pending, self.n_pending = ([rest] if rest.num_rows else []), rest.num_rows
        self.rows_in_shard += n
        if self.rows_in_shard >= self.p.hairstyles_per_shard:
            self._close()

    def _room(self) -> int:
        return min(self.group, self.p.hairstyles_per_shard - self.rows_in_shard)

    def write(self, table: pa.Table) -> None:
        if table.num_rows:
            self.pending.append(table)
            self.n_pending += table.num_rows
        while self.n_pending >= self._room():
            self._emit(self._room())

    def close(self) -> list[Path]:
        if self.n_pending:
            self._emit(self.n_pending)
        self._close()
        return self.paths


def build_shards(
    param_dir: str | Path,
    out_dir: str | Path,
    params: Params,
    *,
    on_group: Callable[[Path, int, pa.Table], None] | None = None,
) -> dict:
    """Dedup, split and write the shards, the final report and the metrics.

    ``on_group`` gets each shard row group as it is written (:class:`ShardWriter`).
    """
    p = params.shards
    param_dir, out_dir = Path(param_dir), Path(out_dir)
    parts = stage_parts(param_dir)
    # pass 1: geometry hashes (one part in memory at a time)
    entries = []  # (source, part, row, hash, hairstyle_id)
    for pi, path in enumerate(parts):
        table = schemas.read_table(path, schemas.PARAMETERIZED_SCHEMA)
        sources = table.column("source").to_pylist()
        ids = table.column("hairstyle_id").to_pylist()
        for ri, ghash in enumerate(table_hashes(table, p.hash_quantum)):
            entries.append((sources[ri], pi, ri, ghash, ids[ri]))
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
    kept_hashes, kept_train = [None] * len(keep), [False] * len(keep)
    listed = read_train_list(p.train_list) if p.train_list else set()
    for source, pi, ri, ghash, _hid in entries:
        if (pi, ri) in keep:
            kept_hashes[keep[(pi, ri)]] = ghash
            kept_train[keep[(pi, ri)]] = bool(listed) and holds_listed_id(source, listed)
    splits = assign_splits(kept_hashes, p, kept_train)

    # pass 2: write shards in source order, straight from the Arrow columns
    shard_dir = shards_dir(out_dir)
    shard_dir.mkdir(parents=True, exist_ok=True)
    for old in shard_dir.glob("*.parquet"):
        old.unlink()
    counts = Counter(splits)
    meta = {
        META_PARAMS_HASH: params.hash().encode(),
        b"animehair.n_hairstyles": str(len(keep)).encode(),
        **{f"animehair.n_{s}".encode(): str(counts.get(s, 0)).encode() for s in SPLITS},
    }
    writers = {s: ShardWriter(out_dir, s, p, meta, on_group) for s in SPLITS}
    report = read_report(param_dir)
    rank = {(pi, ri): n for n, (_s, pi, ri, _h, _i) in enumerate(entries)}
    n_points = 0
    stat_cols = [n for n in schemas.REPORT_SCHEMA.names if n in schemas.PARAMETERIZED_SCHEMA.names]
    for pi, path in enumerate(parts):
        table = schemas.read_table(path, schemas.PARAMETERIZED_SCHEMA)
        info = table.select(stat_cols).to_pylist()
        kept_rows, kept_splits = [], []
        for ri, row in enumerate(info):
            key = (pi, ri)
            stats = {k: row.get(k) for k in schemas.STAT_NAMES}
            prov = Provenance(**{k: row[k] for k in schemas.PROVENANCE_NAMES})
            ident = rec.Identity(row["hairstyle_id"], row["source"], "", np.zeros(3), 1.0, "", prov)
            if key in duplicates:
                src, hid = duplicates[key]
                report.append(
                    report_row(
                        ident,
                        status=Status.REJECTED,
                        reason=Reason.DUPLICATE,
                        stage=STAGE,
                        message=f"same geometry as {src} ({hid})",
                        stats=stats,
                    )
                )
                continue
            kept_rows.append(ri)
            kept_splits.append(splits[keep[key]])
            report.append(
                report_row(
                    ident,
                    status=Status.ACCEPTED,
                    reason=None,
                    stage=STAGE,
                    message=None,
                    stats=stats,
                )
            )
            n_points += int(row["n_points"])
        if not kept_rows:
            continue
        order = sorted(range(len(kept_rows)), key=lambda i: rank[(pi, kept_rows[i])])
        rows = table.take(arrow.array([kept_rows[i] for i in order], pa.int64()))
        row_split = [kept_splits[i] for i in order]
        rows = rows.append_column("split", arrow.array(row_split, pa.string()))
        rows = rows.select(schemas.HAIRSTYLE_SCHEMA.names).cast(schemas.HAIRSTYLE_SCHEMA)
        for s, w in writers.items():
            w.write(rows.filter(arrow.array(np.array(row_split) == s, pa.bool_())))
    shard_paths = [path for w in writers.values() for path in w.close()]
    write_report(report, out_dir)
    metrics = summarize(report, n_shards=len(shard_paths), n_points=n_points, split_counts=counts)
    write_json(metrics, metrics_path(out_dir))
    write_card(out_dir, report, metrics, params.hash())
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


@stage_entry("shards")
def main() -> None:
    logging.basicConfig(level=logging.INFO)
    params = load_params()
    metrics = build_shards(params.parameterize.out, params.shards.out, params)
    write_json(metrics, params.shards.metrics)


if __name__ == "__main__":
    main()
