"""Where every artifact lives inside its folder: the one place that knows file names.

Stage folders (``params.yaml``: ``<stage>.out``)::

    STAGE/parts/part-00000.parquet     one part per input partition
    STAGE/report.parquet               every rejection so far
    STAGE/.claims/                     while a run reads input files (pipeline/run/claims.py)

A shards folder (the ``shards`` stage's out, or ``animehair build``'s OUT)::

    ROOT/shards/shard-train-00000.parquet  accepted hairstyles, one file series per split
    ROOT/DATASET.md                    the dataset card
    ROOT/report.parquet                one row per input file
    ROOT/metrics.json                  counts by status and reason
    ROOT/pointclouds/                  (build only; DVC keeps them in pointclouds.out)

A point-cloud folder holds ``cloud-SSSSS-GGGGG.parquet``: the clouds of row group G of
shard S, rows in the shard's order.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.run.errors import UserError, existing_dir

PARTS_DIR = "parts"
REPORT_FILE = "report.parquet"
METRICS_FILE = "metrics.json"
SHARDS_DIR = "shards"
POINTCLOUDS_DIR = "pointclouds"
MODEL_FILE = "model.safetensors"
CLAIMS_DIR = ".claims"


def part_path(stage_dir: str | Path, index: int) -> Path:
    return Path(stage_dir) / PARTS_DIR / f"part-{index:05d}.parquet"


def sub_part_path(part: str | Path, index: int) -> Path:
    """Part ``index`` of a part split up (one file per task after a worker died); it
    sorts between its part's neighbours."""
    part = Path(part)
    return part.with_name(f"{part.stem}-{index:05d}{part.suffix}")


def stage_parts(stage_dir: str | Path) -> list[Path]:
    """The part files of a stage artifact, in order (sub-parts in their part's place).

    A part that was split up is read from its sub-parts only: should the task of a worker
    given up for dead still write the whole part late, its rows are not read twice."""
    files = sorted((Path(stage_dir) / PARTS_DIR).glob("part-*.parquet"))
    split = {f.stem.rsplit("-", 1)[0] for f in files if f.stem.count("-") == 2}
    return [f for f in files if f.stem not in split]


def claims_dir(stage_dir: str | Path) -> Path:
    """The exact-duplicate claims of a run that reads input files; gone when it ends."""
    return Path(stage_dir) / CLAIMS_DIR


def report_path(folder: str | Path) -> Path:
    return Path(folder) / REPORT_FILE


def metrics_path(folder: str | Path) -> Path:
    return Path(folder) / METRICS_FILE


def shards_dir(root: str | Path) -> Path:
    """The folder of shard files of a shards root."""
    return Path(root) / SHARDS_DIR


def shard_path(root: str | Path, split: str, index: int) -> Path:
    """Shard ``index`` of one split: each split has files of its own, so readers (and the
    dataset card's ``configs``) can name a split by a file pattern."""
    return shards_dir(root) / f"shard-{split}-{index:05d}.parquet"


def split_pattern(split: str) -> str:
    """The shard files of one split, relative to the shards root."""
    return f"{SHARDS_DIR}/shard-{split}-*.parquet"


def shard_split(shard: str | Path) -> str | None:
    """The split a shard file holds, read off its name (None for a name without one)."""
    parts = Path(shard).stem.split("-")
    return parts[1] if len(parts) == 3 and parts[0] == "shard" else None


def shard_files(root: str | Path) -> list[Path]:
    """Shard files of a shards root, in order.

    ``root`` is the folder holding ``shards/`` (a build's OUT or ``data/shards``); the
    folder of shard files itself is accepted too, so users may name either.
    """
    root = Path(root)
    nested = sorted(shards_dir(root).glob("shard-*.parquet"))
    return nested or sorted(root.glob("shard-*.parquet"))


def require_shards(path: str | Path) -> Path:
    """``path`` as a shards root that holds shards, or a :class:`UserError` that says what
    it holds instead."""
    root = shards_root(existing_dir(path, "shards folder"))
    if not shard_files(root):
        raise UserError(f"{path} holds no shards (no {SHARDS_DIR}/*.parquet): build some first")
    return root


def shards_root(path: str | Path) -> Path:
    """The shards root of a path that names it or its ``shards/`` folder."""
    path = Path(path)
    if path.name == SHARDS_DIR and not shards_dir(path).is_dir():
        return path.parent
    return path


def cloud_path(cloud_dir: str | Path, shard_index: int, row_group: int) -> Path:
    """File of the point clouds of one shard row group (readers pair them by this name)."""
    return Path(cloud_dir) / f"cloud-{shard_index:05d}-{row_group:05d}.parquet"


def cloud_files(cloud_dir: str | Path) -> list[Path]:
    return sorted(Path(cloud_dir).glob("cloud-*.parquet"))


def default_clouds(shards: str | Path) -> Path:
    """The point clouds beside a shards root: ROOT/pointclouds (a build) or a sibling
    ``pointclouds`` folder (``data/shards`` -> ``data/pointclouds``)."""
    root = shards_root(shards)
    for cand in (root / POINTCLOUDS_DIR, root.parent / POINTCLOUDS_DIR):
        if cand.is_dir():
            return cand
    raise FileNotFoundError(f"no point clouds found beside {shards}; pass --pointclouds")


def model_path(model_dir: str | Path) -> Path:
    return Path(model_dir) / MODEL_FILE
