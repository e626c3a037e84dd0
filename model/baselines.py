"""The two baselines a model is judged against, on the same test hairstyles.

- ``random_train``: a random training hairstyle (seeded per test hairstyle; the
  evaluation averages the metrics of several such draws);
- ``retrieval``: the training hairstyle whose point cloud is nearest to the test
  hairstyle's input cloud by Chamfer distance.

Both answer with a training hairstyle's stored surface cloud (its rebuilt mesh, as the
model's predictions are rebuilt meshes). The search runs on seeded subsamples of every
training cloud, one KD-tree each, built once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import schemas
from model.metrics import subsample
from pipeline.dataset import records as rec
from pipeline.run.layout import cloud_files

#: points of each training cloud kept for the retrieval search
SEARCH_POINTS = 1024


@dataclass
class TrainPool:
    """Subsampled clouds of the training split, for the baselines."""

    ids: list[str]
    points: list[np.ndarray]  # each (m, 3)
    trees: list[cKDTree]

    def __len__(self) -> int:
        return len(self.ids)

    def randoms(self, seed: int, k: int) -> list[str]:
        """``k`` distinct training hairstyles drawn at random (all of them when there are
        fewer); the first is the single draw the evaluation made before it took several."""
        rng = np.random.default_rng(seed)
        first = int(rng.integers(len(self.ids)))
        rest = rng.permutation(len(self.ids))
        rest = rest[rest != first][: k - 1]
        return [self.ids[first], *(self.ids[i] for i in rest.tolist())]

    def nearest(self, query: np.ndarray, seed: int = 0) -> str:
        """Id of the training hairstyle of least Chamfer distance to ``query`` (n, 3)."""
        q = subsample(query, SEARCH_POINTS, np.random.default_rng(seed))
        tree = cKDTree(q)
        best, best_d = None, np.inf
        for hid, pts, t in zip(self.ids, self.points, self.trees, strict=True):
            d = t.query(q)[0].mean() + tree.query(pts)[0].mean()
            if d < best_d:
                best, best_d = hid, d
        return best


def train_pool(cloud_dir: str | Path, *, split: str = "train", seed: int = 0) -> TrainPool:
    """Every ``split`` cloud of a point-cloud folder, subsampled, one file at a time."""
    ids, points = [], []
    for path in cloud_files(cloud_dir):
        table = schemas.read_table(path, schemas.POINTCLOUD_SCHEMA)
        splits = table.column("split").to_pylist()
        hids = table.column("hairstyle_id").to_pylist()
        for hid, sp, p in zip(hids, splits, rec.list_values(table.column("points")), strict=True):
            if sp == split:
                ids.append(hid)
                pts = p.reshape(-1, 3).astype(np.float64)
                points.append(subsample(pts, SEARCH_POINTS, np.random.default_rng(seed)))
    return TrainPool(ids, points, [cKDTree(p) for p in points])
