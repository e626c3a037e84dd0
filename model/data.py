"""Streaming the curated shards into padded, length-bucketed batches.

Hairstyle shards and point-cloud shards are read row group by row group with pyarrow
(the point-cloud stage writes one file per shard row group, rows in the same order), so
memory holds one bucket of hairstyles, never the whole set.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from torch.utils.data import IterableDataset, get_worker_info

import schemas
from model.config import ModelConfig
from model.network import Batch
from model.tokenizer import MOS, PAD, TokenizerConfig, TokenSequence, build_sequence, encode_points
from pipeline import records as rec
from pipeline.layout import cloud_path, shard_files, shard_split


@dataclass(frozen=True)
class Sample:
    hairstyle_id: str
    seq: TokenSequence
    cloud: np.ndarray  # (n, 6) float32: points and normals
    #: a restart (:func:`restart_at`): tokens left out after SOS, and the card it starts at
    skipped: int = 0
    first_card: int = 0
    #: the first token scored (:func:`with_foreign_first_card`); 0: every token
    loss_from: int = 0


def restart_at(seq: TokenSequence, card: int) -> tuple[TokenSequence, int]:
    """SOS, then the sequence from card ``card`` (0-based, >= 1) to EOS, and the number of
    tokens left out between them."""
    ends = np.flatnonzero(seq.kind == MOS)  # the MOS closing every card but the last
    start = int(ends[card - 1]) + 1
    kind = np.concatenate([seq.kind[:1], seq.kind[start:]])
    levels = np.concatenate([seq.levels[:1], seq.levels[start:]])
    return TokenSequence(kind, levels), start - 1


def first_card_tokens(seq: TokenSequence) -> TokenSequence:
    """The tokens of a sequence's first card: its points and the MOS that closes it."""
    end = int(np.flatnonzero(seq.kind == MOS)[0]) + 1
    return TokenSequence(seq.kind[1:end], seq.levels[1:end])


def with_foreign_first_card(
    seq: TokenSequence, foreign: TokenSequence
) -> tuple[TokenSequence, int]:
    """SOS, another hairstyle's first card (``foreign``: points and MOS), then ``seq``
    from its second card to EOS; and the index of the first token to score, the root of
    ``seq``'s second card (the foreign card's tokens are history only)."""
    rest, _ = restart_at(seq, 1)  # SOS, then the second card on
    kind = np.concatenate([rest.kind[:1], foreign.kind, rest.kind[1:]])
    levels = np.concatenate([rest.levels[:1], foreign.levels, rest.levels[1:]])
    return TokenSequence(kind, levels), 1 + len(foreign.kind)


def squeeze_stretch(
    h: rec.Hairstyle, cloud: np.ndarray, horizontal: float, vertical: float
) -> tuple[rec.Hairstyle, np.ndarray]:
    """A hairstyle and its cloud ``(n, 6)`` squeezed or stretched: x and z scaled by
    ``horizontal`` about the vertical axis through the origin, y by ``vertical`` about the
    top of the cloud.

    One factor for x and z keeps every card's atan2(x, z), so the card order of the
    sequence stays the canonical one. Hair hangs from its crown, and the crown of a
    normalized character is near the top of the range (y 0.5): about it, a stretch makes
    longer hair instead of pushing the crown out of range. Widths and thicknesses scale
    with x and z (cards hang, so their cross-sections lie mostly across them); normals
    transform with the inverse scale and are renormalized.
    """
    scale = np.array([horizontal, vertical, horizontal])
    centre = np.array([0.0, cloud[:, 1].max(), 0.0])
    normals = cloud[:, 3:] / scale
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    out = np.concatenate([centre + (cloud[:, :3] - centre) * scale, normals], axis=1)
    shaped = replace(
        h,
        points=centre + (h.points - centre) * scale,
        width=h.width * horizontal,
        thickness=h.thickness * horizontal,
    )
    return shaped, out.astype(np.float32)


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
    """Samples of one split; row groups spread over DDP ranks and DataLoader workers."""

    def __init__(
        self,
        shard_dir,
        cloud_dir,
        *,
        split: str | None,
        tokenizer: TokenizerConfig,
        n_points: int,
        seed: int = 0,
        rank: int = 0,
        world: int = 1,
        shuffle: bool = True,
        restart_prob: float = 0.0,
        augment_scale: float = 0.0,
        foreign_first_card: float = 0.0,
    ):
        # Only this split's files: ranks must share out the row groups they will read.
        self.units = [
            u
            for u in shard_units(shard_dir, cloud_dir)
            if split is None or shard_split(u[0]) in (None, split)
        ]
        self.split, self.tok, self.n_points = split, tokenizer, n_points
        self.seed, self.rank, self.world, self.shuffle = seed, rank, world, shuffle
        #: the share of samples that restart at a random later card (:func:`restart_at`)
        self.restart_prob = restart_prob
        #: each sample squeezed or stretched by factors in 1 +- this (:func:`squeeze_stretch`)
        self.augment_scale = augment_scale
        #: the share of samples whose first card is the previous sample's
        #: (:func:`with_foreign_first_card`)
        self.foreign_first_card = foreign_first_card
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _slots(self) -> tuple[int, int]:
        """(this reader's slot, readers in all): DDP ranks times DataLoader workers."""
        info = get_worker_info()
        n_workers, wid = (info.num_workers, info.id) if info else (1, 0)
        return self.rank * n_workers + wid, self.world * n_workers

    def _my_units(self) -> tuple[list, bool]:
        """Row groups this reader reads, and whether it must still take every n-th row:
        whole row groups per reader when there are enough of them to go round, else every
        reader reads all and keeps its share of the rows."""
        units = list(self.units)
        if self.shuffle:
            np.random.default_rng([self.seed, self.epoch]).shuffle(units)
        slot, n = self._slots()
        if len(units) >= n:
            return units[slot::n], False
        return units, True

    def __iter__(self) -> Iterator[Sample]:
        units, by_row = self._my_units()
        slot, n = self._slots()
        seen = 0
        previous = None  # the first card of the last hairstyle yielded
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
                seen += 1
                if by_row and (seen - 1) % n != slot:
                    continue
                yield self.sample(h, p.reshape(-1, 3), nrm_.reshape(-1, 3), foreign=previous)
                if self.foreign_first_card and len(h.card_length) > 1:
                    previous = first_card_tokens(hairstyle_sequence(h, self.tok))

    @classmethod
    def of_model(cls, shard_dir, cloud_dir, model: ModelConfig, split: str | None, **kw):
        """The dataset a model of this config reads: its tokenizer and cloud size."""
        return cls(
            shard_dir,
            cloud_dir,
            split=split,
            tokenizer=model.tokenizer,
            n_points=model.condition.n_points,
            **kw,
        )

    def sample(
        self,
        h: rec.Hairstyle,
        points: np.ndarray,
        normals: np.ndarray,
        foreign: TokenSequence | None = None,
    ) -> Sample:
        rng = np.random.default_rng(subsample_seed(h.ident.hairstyle_id, self.seed, self.epoch))
        pick = rng.choice(len(points), size=min(self.n_points, len(points)), replace=False)
        cloud = np.concatenate([points[pick], normals[pick]], axis=1).astype(np.float32)
        n_cards = len(h.card_length)
        card = 0
        if self.restart_prob and n_cards > 1 and rng.random() < self.restart_prob:
            card = int(rng.integers(1, n_cards))
        if self.augment_scale:
            a = self.augment_scale
            h, cloud = squeeze_stretch(h, cloud, *rng.uniform(1 - a, 1 + a, size=2))
        swap = (
            self.foreign_first_card
            and not card
            and n_cards > 1
            and foreign is not None
            and rng.random() < self.foreign_first_card
        )
        seq = hairstyle_sequence(h, self.tok)
        if card:
            seq, skipped = restart_at(seq, card)
            return Sample(h.ident.hairstyle_id, seq, cloud, skipped, card)
        if swap:
            seq, loss_from = with_foreign_first_card(seq, foreign)
            return Sample(h.ident.hairstyle_id, seq, cloud, loss_from=loss_from)
        return Sample(h.ident.hairstyle_id, seq, cloud)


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
    loss_from = None
    if any(s.loss_from for s in samples):
        loss_from = torch.tensor([s.loss_from for s in samples], dtype=torch.long)
    if not any(s.skipped for s in samples):
        return Batch(cloud, kind, levels, loss_from=loss_from)
    skipped = torch.tensor([s.skipped for s in samples], dtype=torch.long)
    first_card = torch.tensor([s.first_card for s in samples], dtype=torch.long)
    return Batch(cloud, kind, levels, skipped, first_card, loss_from)


def bucketed(
    samples: Iterator[Sample], *, batch_size: int, bucket_size: int, seed: int
) -> Iterator[Batch]:
    """Hold ``bucket_size`` samples, sort them by length, cut batches, shuffle the batches."""
    rng = np.random.default_rng(seed)
    bucket: list[Sample] = []

    def flush():
        bucket.sort(key=lambda s: len(s.seq))
        batches = [bucket[i : i + batch_size] for i in range(0, len(bucket), batch_size)]
        for j in rng.permutation(len(batches)):
            yield collate(batches[j])
        bucket.clear()

    for s in samples:
        bucket.append(s)
        if len(bucket) >= bucket_size:
            yield from flush()
    if bucket:
        yield from flush()
