"""This project's shards as the official CHARM network's batches, and its loss and floor.

A hairstyle becomes what the official ``HairDataset`` and ``custom_collate2`` make of a
``hair.json``: its control points card after card (the shards already hold them root
first, cards in the official atan2 order, in the official [-0.5, 0.5] frame), a row of
``SPLIT_ID`` between two cards, ``PAD_ID`` rows to the batch's longest; the cloud's
points times 2 beside their normals.

Unlike the official code, values are clamped into the bins' ranges: a width of exactly
the top edge (0.1, which the width gate lets through) is an index past the last bin
there, an ``IndexError`` in the middle of a training run.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from model.charm_config import PAD_ID, PIECEWISE, SPLIT_ID, CharmConfig
from pipeline.dataset import records as rec


@dataclass(frozen=True)
class CharmSample:
    hairstyle_id: str
    #: (L, 5) x, y, z, width, thickness; ``SPLIT_ID`` rows between cards
    rows: np.ndarray
    #: (n, 6) float32: points times 2, then normals (the official dataset's ``pc``)
    cloud: np.ndarray

    def __len__(self) -> int:
        return len(self.rows)


@dataclass(frozen=True)
class CharmBatch:
    translation: torch.Tensor  # (B, L, 3)
    width: torch.Tensor  # (B, L)
    thickness: torch.Tensor  # (B, L)
    pc: torch.Tensor  # (B, N, 6)

    def to(self, device) -> CharmBatch:
        return CharmBatch(*(t.to(device) for t in self.tensors()))

    def tensors(self) -> tuple[torch.Tensor, ...]:
        return self.translation, self.width, self.thickness, self.pc

    @property
    def n_points(self) -> int:
        """Control points in the batch (neither split nor pad rows)."""
        return int((self.width >= 0).sum())


def clamped(h: rec.Hairstyle, cfg: CharmConfig) -> np.ndarray:
    """(P, 5) control points clamped into the bins' ranges: from the first edge to the
    centre of the last bin (a value just under the top edge is a border tie there)."""
    rows = np.column_stack([h.points, h.width, h.thickness]).astype(np.float32)
    for i, name in enumerate(PIECEWISE):
        p = getattr(cfg, name)
        top = p.edges[-1] - 0.5 * (p.edges[-1] - p.edges[-2]) / p.levels[-1]
        rows[:, i] = np.clip(rows[:, i], p.edges[0], top)
    return rows


def charm_rows(h: rec.Hairstyle, cfg: CharmConfig) -> np.ndarray:
    """A hairstyle's official sequence: its cards' points, ``SPLIT_ID`` rows between."""
    points = clamped(h, cfg)
    ends = np.cumsum(h.card_length)[:-1]
    # every card but the first gets a split row before it: the points' new positions
    # are their old ones shifted by the cards before
    at = np.arange(len(points)) + np.searchsorted(ends, np.arange(len(points)), side="right")
    out = np.full((len(points) + len(ends), 5), SPLIT_ID, dtype=np.float32)
    out[at] = points
    return out


def official_cloud(cloud: np.ndarray) -> np.ndarray:
    """(n, 6) points in [-0.5, 0.5] and normals -> the official condition: the points
    times 2 (as its dataset reads ``hair_reform.ply``), float32."""
    return np.concatenate([2.0 * cloud[:, :3], cloud[:, 3:]], axis=1).astype(np.float32)


def charm_encoder(cfg: CharmConfig):
    """The :class:`model.data.ShardDataset` encoder of the CHARM family."""

    def encode(h: rec.Hairstyle, cloud: np.ndarray) -> CharmSample:
        return CharmSample(h.ident.hairstyle_id, charm_rows(h, cfg), official_cloud(cloud))

    return encode


def charm_collate(samples: list[CharmSample]) -> CharmBatch:
    """Right-pad with ``PAD_ID`` rows to the longest sequence (``custom_collate2``)."""
    n = max(len(s) for s in samples)
    rows = np.full((len(samples), n, 5), PAD_ID, dtype=np.float32)
    for i, s in enumerate(samples):
        rows[i, : len(s)] = s.rows
    t = torch.from_numpy(rows)
    pc = torch.from_numpy(np.stack([s.cloud for s in samples]))
    return CharmBatch(t[..., :3].contiguous(), t[..., 3].contiguous(), t[..., 4].contiguous(), pc)


def charm_loss(net, batch: CharmBatch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The official loss, and its parts with ``ce``: the cross-entropy per control point
    summed over the five attributes (the official translation loss is the three axes'
    mean), as this project's family reports it."""
    total, parts, _ = net(*batch.tensors())
    ce = 3.0 * parts["translation"] + parts["width"] + parts["thickness"]
    return total, {"ce": ce.detach(), **{k: v.detach() for k, v in parts.items()}}


def charm_levels(h: rec.Hairstyle, cfg: CharmConfig) -> np.ndarray:
    """(P, 5) the official bins of each control point."""
    from model.charm import discretize

    v = torch.from_numpy(clamped(h, cfg))
    return torch.stack(
        [discretize(v[:, i], getattr(cfg, n)) for i, n in enumerate(PIECEWISE)], dim=1
    ).numpy()


def charm_floor(h: rec.Hairstyle, cfg: CharmConfig) -> rec.Hairstyle:
    """A hairstyle through the official bins and back (their centres): what the
    representation alone loses."""
    from model.charm import undiscretize

    levels = torch.from_numpy(charm_levels(h, cfg))
    back = torch.stack(
        [undiscretize(levels[:, i], getattr(cfg, n)) for i, n in enumerate(PIECEWISE)], dim=1
    ).numpy()
    return replace(h, points=back[:, :3], width=back[:, 3], thickness=back[:, 4])
