"""Streaming the curated shards into padded, length-bucketed batches.

Hairstyle shards and point-cloud shards are read row group by row group with pyarrow
(the point-cloud stage writes one file per shard row group, rows in the same order), so
memory holds one bucket of hairstyles, never the whole set.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from torch.utils.data import IterableDataset

import schemas
from model.charm_config import CLOUD_POINTS, CharmConfig
from model.charm_data import charm_collate, charm_encoder
from model.config import ModelConfig
from model.network import Batch
from model.tokenizer import PAD, TokenizerConfig, TokenSequence, build_sequence, encode_points
from pipeline.dataset import records as rec
from pipeline.run.layout import cloud_path, shard_files, shard_split


@dataclass(frozen=True)
class Sample:
    hairstyle_id: str
    seq: TokenSequence
    cloud: np.ndarray  # (n, 6) float32: points and normals

    def __len__(self) -> int:
        return len(self.seq)


def shard_units(shard_dir: str | Path, cloud_dir: str | Path) -> list[tuple[Path, int, Path]]:
    """(shard file, row group, point-cloud file) of every row group, in order."""
    return [
        (shard, g, cloud_path(cloud_dir, si, g))
        for si, shard in enumerate(shard_files(shard_dir))
        for g in range(pq.ParquetFile(shard).num_row_groups)
    ]


def subsample_seed(hairstyle_id: str, seed: int, epoch: int) -> int:
    return zlib.crc32(f"{hairstyle_id}:{seed}:{epoch}".encode())


class ShardDataset(IterableDataset):
    """Samples of one split, row group by row group (shuffled per epoch when ``shuffle``):
    ``encode(hairstyle, cloud)`` of each, the cloud a seeded subsample of ``n_points``.

    Every reader walks the whole split: DDP ranks take their micro-batches from the one
    stream (:func:`model.train.rank_batches`), so a run learns the same whatever the
    number of processes."""

    def __init__(
        self,
        shard_dir,
        cloud_dir,
        *,
        split: str | None,
        encode: Callable[[rec.Hairstyle, np.ndarray], object],
        n_points: int,
        seed: int = 0,
        shuffle: bool = True,
    ):
        self.units = [
            u
            for u in shard_units(shard_dir, cloud_dir)
            if split is None or shard_split(u[0]) in (None, split)
        ]
        self.split, self.encode, self.n_points = split, encode, n_points
        self.seed, self.shuffle = seed, shuffle
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self) -> Iterator[Sample]:
        units = list(self.units)
        if self.shuffle:
            np.random.default_rng([self.seed, self.epoch]).shuffle(units)
        for shard, group, clouds_file in units:
            pf = schemas.open_parquet(shard, schemas.HAIRSTYLE_SCHEMA)
            table = schemas.read_row_group(pf, group, schemas.HAIRSTYLE_SCHEMA, where=str(shard))
            clouds = schemas.read_table(clouds_file, schemas.POINTCLOUD_SCHEMA)
            ids = clouds.column("hairstyle_id").to_pylist()
            pts = rec.list_values(clouds.column("points"))
            nrm = rec.list_values(clouds.column("normals"))
            for h, cid, p, nrm_ in zip(
                rec.hairstyles_from_table(table.cast(schemas.HAIRSTYLE_SCHEMA)),
                ids,
                pts,
                nrm,
                strict=True,
            ):
                if cid != h.ident.hairstyle_id:
                    raise ValueError(
                        f"{clouds_file}: point clouds out of step with {shard} "
                        f"({cid} != {h.ident.hairstyle_id})"
                    )
                if self.split is not None and h.split != self.split:
                    continue
                yield self.sample(h, p.reshape(-1, 3), nrm_.reshape(-1, 3))

    @classmethod
    def of_model(
        cls, shard_dir, cloud_dir, model: ModelConfig | CharmConfig, split: str | None, **kw
    ):
        """The dataset a model of this config reads: its samples and cloud size."""
        if isinstance(model, CharmConfig):
            encode, n_points = charm_encoder(model), CLOUD_POINTS
        else:
            encode, n_points = token_encoder(model.tokenizer), model.condition.n_points
        return cls(shard_dir, cloud_dir, split=split, encode=encode, n_points=n_points, **kw)

    def sample(self, h: rec.Hairstyle, points: np.ndarray, normals: np.ndarray):
        """A hairstyle's sample with a seeded subsample of its cloud (per hairstyle and epoch)."""
        rng = np.random.default_rng(subsample_seed(h.ident.hairstyle_id, self.seed, self.epoch))
        pick = rng.choice(len(points), size=min(self.n_points, len(points)), replace=False)
        cloud = np.concatenate([points[pick], normals[pick]], axis=1).astype(np.float32)
        return self.encode(h, cloud)


def token_encoder(tok: TokenizerConfig):
    """The :class:`ShardDataset` encoder of this project's family: the token sequence."""

    def encode(h: rec.Hairstyle, cloud: np.ndarray) -> Sample:
        return Sample(h.ident.hairstyle_id, hairstyle_sequence(h, tok), cloud)

    return encode


def collate_for(model: ModelConfig | CharmConfig) -> Callable[[list], object]:
    """The batches a model of this config trains on."""
    return charm_collate if isinstance(model, CharmConfig) else collate


def hairstyle_sequence(h: rec.Hairstyle, tok: TokenizerConfig) -> TokenSequence:
    """A hairstyle's control points as the model's token sequence."""
    levels = encode_points(h.points, h.width, h.thickness, tok)
    return build_sequence(levels, h.card_length, tok)


def collate(samples: list[Sample]) -> Batch:
    """Right-pad to the longest sequence of the batch."""
    t = max(len(s.seq) for s in samples)
    kind = torch.full((len(samples), t), PAD, dtype=torch.long)
    levels = torch.zeros((len(samples), t, 5), dtype=torch.long)
    for i, s in enumerate(samples):
        n = len(s.seq)
        kind[i, :n] = torch.from_numpy(s.seq.kind)
        levels[i, :n] = torch.from_numpy(s.seq.levels)
    cloud = torch.from_numpy(np.stack([s.cloud for s in samples]))
    return Batch(cloud, kind, levels)


def bucket_groups(
    samples: Iterator[Sample], *, batch_size: int, bucket_size: int, seed: int
) -> Iterator[list[Sample]]:
    """Hold ``bucket_size`` samples, sort them by length, cut batches, shuffle the batches;
    the batches' samples, uncollated (a DDP rank collates only its own)."""
    rng = np.random.default_rng(seed)
    bucket: list[Sample] = []

    def flush():
        bucket.sort(key=len)
        batches = [bucket[i : i + batch_size] for i in range(0, len(bucket), batch_size)]
        for j in rng.permutation(len(batches)):
            yield batches[j]
        bucket.clear()

    for s in samples:
        bucket.append(s)
        if len(bucket) >= bucket_size:
            yield from flush()
    if bucket:
        yield from flush()


def bucketed(
    samples: Iterator, *, batch_size: int, bucket_size: int, seed: int, collate=collate
) -> Iterator:
    """:func:`bucket_groups`, collated (``collate``: :func:`collate_for` the model)."""
    groups = bucket_groups(samples, batch_size=batch_size, bucket_size=bucket_size, seed=seed)
    return map(collate, groups)
