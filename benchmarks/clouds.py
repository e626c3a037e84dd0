"""Real and generated hairstyles as clouds of surface points, and the nearest search.

A cloud is ``n`` surface points of the mesh rebuilt from a hairstyle's control points, in
metres, moved so that the top centre of its bounding box is the origin; its floor is the
Chamfer distance between two disjoint samples of its own surface.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from pipeline.dataset.records import Hairstyle
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import sample_points


def surface_cloud(h: Hairstyle, n: int, seed: int) -> np.ndarray:
    """``n`` surface points of the rebuilt mesh, metres, bounding-box top centre at 0."""
    mesh = build_mesh(h.points, h.width, h.thickness, h.card_length)
    pts = sample_points(mesh.vertices, mesh.faces, n, seed) / h.ident.norm_scale
    return pts - top_centre(pts)


def top_centre(pts: np.ndarray) -> np.ndarray:
    lo, hi = pts.min(0), pts.max(0)
    return np.array([(lo[0] + hi[0]) / 2, hi[1], (lo[2] + hi[2]) / 2])


def chamfer_to(tree_a: cKDTree, a: np.ndarray, tree_b: cKDTree, b: np.ndarray) -> float:
    """The sum of the two directed mean nearest-neighbour distances."""
    return float(tree_b.query(a)[0].mean() + tree_a.query(b)[0].mean())


#: the coarse pass ranks the pool on every ``COARSE``-th point of each cloud; the
#: ``SHORTLIST`` nearest are then measured in full. The ratio printed can only be larger
#: than the exhaustive search's (when the true nearest misses the shortlist), never smaller
COARSE = 8
SHORTLIST = 16


@dataclasses.dataclass
class Cloud:
    source: str
    points: np.ndarray
    tree: cKDTree
    floor: float
    coarse: np.ndarray = dataclasses.field(init=False)
    coarse_tree: cKDTree = dataclasses.field(init=False)

    def __post_init__(self):
        self.coarse = self.points[::COARSE]
        self.coarse_tree = cKDTree(self.coarse)


def clouds_of(hairstyles: list[Hairstyle], n: int, *, floors: bool = True) -> list[Cloud]:
    """Each hairstyle's cloud and, with ``floors``, its sampling floor (a pool's clouds
    need none)."""
    out = []
    for i, h in enumerate(hairstyles):
        pts = surface_cloud(h, n, seed=i)
        floor = float("nan")
        if floors:
            half = surface_cloud(h, 2 * n, seed=10_000 + i)
            a, b = half[:n], half[n:]  # two disjoint samples of the same surface
            floor = chamfer_to(cKDTree(a), a, cKDTree(b), b)
        out.append(Cloud(h.ident.source, pts, cKDTree(pts), floor))
    return out


def nearest_ratios(queries: list[Cloud], pool: list[Cloud]) -> list[tuple[float, str]]:
    """For each query: its nearest pool cloud's Chamfer over the query's floor, and which."""
    out = []
    for q in queries:
        rough = [chamfer_to(q.coarse_tree, q.coarse, c.coarse_tree, c.coarse) for c in pool]
        near = np.argsort(rough, kind="stable")[:SHORTLIST]
        d = [chamfer_to(q.tree, q.points, pool[j].tree, pool[j].points) for j in near]
        k = int(np.argmin(d))
        out.append((d[k] / q.floor, pool[near[k]].source))
    return out
