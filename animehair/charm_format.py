"""The official CHARM data format, both ways.

``export``: a shards root -> ``OUT/<hairstyle_id>/hair.json`` (the official strands:
``{"shape": "square", "seq": [[x, y, z, width, thickness], ...]}``, root first) and
``OUT/<hairstyle_id>/hair_reform.ply`` (the surface cloud in [-0.5, 0.5], with normals),
with ``OUT/{train,val,test}_list.json``: the ids of each split, as the official
``HairDataset`` takes a file list and a file folder.

``import``: a folder of official ``hair.json`` files (searched recursively) -> a shards
root, through the shards stage itself: the same duplicates, splits, report and dataset
card as a build. A strand is one card of diamonds; a file that is no strand list is
rejected as ``unreadable`` with its reason.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tempfile
from pathlib import Path

import numpy as np

import schemas
from pipeline.dataset import records as rec
from pipeline.dataset.readers import find_clouds, iter_hairstyles
from pipeline.formats.provenance import UNKNOWN
from pipeline.run.io import write_report, write_table
from pipeline.run.layout import default_clouds, part_path
from pipeline.run.params import Params
from schemas import CardShape, NormSource, Reason, Status

#: the official hair file and point cloud of one hairstyle
HAIR_JSON, HAIR_PLY = "hair.json", "hair_reform.ply"
SPLITS = ("train", "val", "test")
#: hairstyles held at once, both ways
BATCH = 256


def export_charm(shards: str | Path, out: str | Path, clouds: str | Path | None = None) -> dict:
    """Write every hairstyle of ``shards`` in the official format; returns counts by split."""
    from model.charm_io import hair_json
    from model.charm_ply import write_cloud

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cloud_dir = Path(clouds) if clouds else default_clouds(shards)
    lists: dict[str, list[str]] = {s: [] for s in SPLITS}
    # a batch of hairstyles at a time: their clouds in one pass over the cloud files
    hairstyles = iter_hairstyles(shards)
    while batch := list(itertools.islice(hairstyles, BATCH)):
        clouds_of = find_clouds(cloud_dir, [h.ident.hairstyle_id for h in batch])
        for h in batch:
            folder = out / h.ident.hairstyle_id
            folder.mkdir(exist_ok=True)
            ends = np.cumsum(h.card_length)[:-1]
            rows = np.column_stack([h.points, h.width, h.thickness]).astype(np.float32)
            _write_json(folder / HAIR_JSON, hair_json(np.split(rows, ends)))
            cloud = clouds_of[h.ident.hairstyle_id]
            write_cloud(folder / HAIR_PLY, cloud[:, :3], cloud[:, 3:])
            lists.setdefault(h.split, []).append(h.ident.hairstyle_id)
    for split, ids in lists.items():
        _write_json(out / f"{split}_list.json", ids)
    return {s: len(ids) for s, ids in lists.items()}


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)


def read_hair_json(data: bytes, source: str) -> rec.Hairstyle:
    """One official ``hair.json`` as a hairstyle, in its own strand order.

    Raises
    ------
    ValueError
        When the file is no list of strands of 5-number points.
    """
    strands = json.loads(data)
    if not isinstance(strands, list) or not strands:
        raise ValueError("not a non-empty list of strands")
    seqs = []
    for i, s in enumerate(strands):
        seq = np.asarray(s.get("seq") if isinstance(s, dict) else None, dtype=np.float64)
        if seq.ndim != 2 or seq.shape[1] != 5 or len(seq) == 0 or not np.isfinite(seq).all():
            raise ValueError(f"strand {i} is no list of [x, y, z, width, thickness] points")
        seqs.append(seq)
    rows = np.concatenate(seqs)
    sha = hashlib.sha256(data).hexdigest()
    ident = rec.Identity(
        rec.hairstyle_id(sha), source, sha, np.zeros(3), 1.0, NormSource.HAIR.value, UNKNOWN
    )
    lengths = np.array([len(s) for s in seqs], dtype=np.int64)
    stats = {**rec.empty_stats(), "n_points": int(lengths.sum())}
    return rec.Hairstyle(
        ident,
        lengths,
        [CardShape.DIAMOND.value] * len(seqs),
        np.zeros(len(seqs), dtype=np.int8),
        rows[:, :3],
        rows[:, 3],
        rows[:, 4],
        stats=stats,
    )


def import_charm(folder: str | Path, out: str | Path, params: Params) -> dict:
    """Official ``hair.json`` files under ``folder`` -> shards under ``out``; the
    metrics of the shards stage."""
    from stages.shards import build_shards

    folder = Path(folder)
    files = sorted(p for p in folder.rglob(HAIR_JSON) if p.is_file())
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp)
        report: list[dict] = []
        # a part of BATCH hairstyles at a time, as the stages write them
        for n, start in enumerate(range(0, len(files), BATCH)):
            accepted = []
            for path in files[start : start + BATCH]:
                source = path.relative_to(folder).as_posix()
                data = path.read_bytes()
                try:
                    accepted.append(read_hair_json(data, source))
                except (ValueError, TypeError, AttributeError) as exc:
                    ident = rec.placeholder_identity(source, hashlib.sha256(data).hexdigest())
                    report.append(
                        rec.report_row(
                            ident,
                            status=Status.REJECTED,
                            reason=Reason.UNREADABLE,
                            stage="import",
                            message=str(exc),
                            stats=rec.empty_stats(),
                        )
                    )
            if accepted:
                table = rec.hairstyles_to_table(accepted, schema=schemas.PARAMETERIZED_SCHEMA)
                write_table(table, part_path(stage, n))
        write_report(report, stage)
        return build_shards(stage, out, params)
