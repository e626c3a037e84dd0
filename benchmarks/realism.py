"""How much the embedded corpus looks like real VRoid hair, measured against real files.

    python -m benchmarks.realism [--real DIR] [--n 400] [--seed 11] [--points 2048]

Builds every real file under ``--real`` (default ../shared/real-vroid, subfolders
included) with every valid card kept (the recall and outlier gates off), and two
generated corpora of ``--n`` clean characters (seeds ``--seed`` and ``--seed + 1``; cached
under .bench/). Each hairstyle becomes a cloud of ``--points`` surface points of the mesh
rebuilt from its control points, in metres (the shard row's ``norm_scale`` undone), moved
so that the top centre of its bounding box is the origin.

For each real hairstyle it prints the Chamfer distance to its nearest generated
hairstyle divided by the hairstyle's own sampling floor (the Chamfer distance between two
disjoint samples of its own surface, as many points each): 1 means a generated
hairstyle as close as a second sample of itself. The in-distribution level is the same
ratio for the hairstyles of the second generated corpus against the first. Then per-card
statistics of the real and the generated hairstyles side by side (medians): points per
card, width, thickness, arc length, turning per metre (the angle between consecutive
segments summed over a card, over its arc length), root height below the hair's top,
tip direction (the y of the unit vector from root to tip), and cards per hairstyle.

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from animehair.build import build
from benchmarks.common import CACHE, REAL_VROID, corpus, in_process, parser, source_version
from pipeline.dataset.readers import iter_hairstyles
from pipeline.dataset.records import Hairstyle
from pipeline.geometry.arrays import card_offsets
from pipeline.geometry.cards import build_mesh
from pipeline.geometry.surface import sample_points
from pipeline.run.params import Params, default_params

#: the per-card statistics, in print order: (key, label, unit)
CARD_STATS = (
    ("points", "points per card", ""),
    ("width", "width", "m"),
    ("thickness", "thickness", "m"),
    ("arc_length", "arc length", "m"),
    ("turning", "turning per metre", "rad/m"),
    ("root_depth", "root below the hair's top", "m"),
    ("tip_dir_y", "tip direction (y)", ""),
)


def every_card(params: Params) -> Params:
    """Params that keep every valid card: no recall, outlier or point gate."""
    return params.replace(
        gates={"min_recall": 0.0, "max_width_thickness": 1e9, "max_points": 10**9},
        shards={"test_size": 0, "val_size": 0},
    )


def built_hairstyles(input_dir: Path, out: Path, params: Params) -> list[Hairstyle]:
    if not (out / "DONE").exists():
        shutil.rmtree(out, ignore_errors=True)
        build(input_dir, out, params, pointclouds=False)
        (out / "DONE").write_text("ok\n")
    return list(iter_hairstyles(out))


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


def clouds_of(hairstyles: list[Hairstyle], n: int) -> list[Cloud]:
    out = []
    for i, h in enumerate(hairstyles):
        pts = surface_cloud(h, n, seed=i)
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


def card_stats(hairstyles: list[Hairstyle]) -> dict[str, np.ndarray]:
    """Per-card values (metres), all hairstyles' cards together; plus cards per hairstyle."""
    acc: dict[str, list] = {k: [] for k, _, _ in CARD_STATS}
    acc["cards"] = []
    for h in hairstyles:
        s = 1.0 / h.ident.norm_scale
        pts = h.points * s
        top = pts[:, 1].max()
        starts = card_offsets(h.card_length)
        acc["cards"].append(len(h.card_length))
        for a, n in zip(starts.tolist(), h.card_length.tolist(), strict=True):
            p = pts[a : a + n]
            seg = np.diff(p, axis=0)
            length = np.linalg.norm(seg, axis=1)
            arc = float(length.sum())
            u = seg / np.maximum(length, 1e-12)[:, None]
            cosang = np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0)
            chord = p[-1] - p[0]
            acc["points"].append(n)
            acc["width"].append(float(np.median(h.width[a : a + n])) * s)
            acc["thickness"].append(float(np.median(h.thickness[a : a + n])) * s)
            acc["arc_length"].append(arc)
            acc["turning"].append(float(np.arccos(cosang).sum()) / max(arc, 1e-9))
            acc["root_depth"].append(float(top - p[0, 1]))
            acc["tip_dir_y"].append(float(chord[1] / max(np.linalg.norm(chord), 1e-12)))
    return {k: np.asarray(v, dtype=np.float64) for k, v in acc.items()}


def medians(stats: dict[str, np.ndarray]) -> dict[str, float]:
    return {k: round(float(np.median(v)), 4) if len(v) else None for k, v in stats.items()}


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--real", default=str(REAL_VROID), help="folder of real hair files")
    ap.add_argument("--n", type=int, default=400, help="generated characters per corpus")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--points", type=int, default=2048, help="surface points per cloud")
    args = ap.parse_args()
    params = in_process(every_card(default_params()))
    version = source_version("stages", "pipeline", "schemas")
    real_dir = Path(args.real).resolve()
    with tempfile.TemporaryDirectory(prefix="realism-") as tmp:
        real = built_hairstyles(real_dir, Path(tmp) / "real", params)
    gen_params = in_process(default_params().replace(shards={"test_size": 0, "val_size": 0}))
    generated = []
    for seed in (args.seed, args.seed + 1):
        root = corpus(args.n, seed=seed, clean=True)
        out = CACHE / f"realism-n{args.n}-s{seed}-{version}"
        generated.append(built_hairstyles(root, out, gen_params))
    real_clouds = clouds_of(real, args.points)
    pool = clouds_of(generated[0], args.points)
    second = clouds_of(generated[1], args.points)
    real_ratios = nearest_ratios(real_clouds, pool)
    gen_ratios = nearest_ratios(second, pool)

    print(f"{len(real)} real hairstyles from {real_dir}, against {len(pool)} generated ones")
    print(f"  {'real hairstyle':<36}{'cards':>6}{'floor (mm)':>12}{'ratio':>8}  nearest")
    for c, h, (r, near) in zip(real_clouds, real, real_ratios, strict=True):
        cards = len(h.card_length)
        print(f"  {c.source:<36}{cards:>6}{1000 * c.floor:>12.2f}{r:>8.2f}  {near}")
    rr = np.array([r for r, _ in real_ratios])
    gr = np.array([r for r, _ in gen_ratios])
    print(
        f"\nnearest generated / floor: real median {np.median(rr):.2f}, worst {rr.max():.2f}; "
        f"second generated corpus median {np.median(gr):.2f}, worst {gr.max():.2f} "
        f"({len(second)} hairstyles)"
    )
    real_stats, gen_stats = card_stats(real), card_stats(generated[0])
    mr, mg = medians(real_stats), medians(gen_stats)
    print(
        f"\nper card, medians (real {len(real_stats['points'])} cards, generated "
        f"{len(gen_stats['points'])}):"
    )
    print(f"  {'':<30}{'real':>10}{'generated':>12}{'ratio':>8}")
    for key, label, unit in (*CARD_STATS, ("cards", "cards per hairstyle", "")):
        name = f"{label} ({unit})" if unit else label
        ratio = mg[key] / mr[key] if mr[key] else float("nan")
        print(f"  {name:<30}{mr[key]:>10.4f}{mg[key]:>12.4f}{ratio:>8.2f}")
    print(
        json.dumps(
            {
                "real": {
                    "n": len(rr),
                    "median_ratio": round(float(np.median(rr)), 3),
                    "worst_ratio": round(float(rr.max()), 3),
                    "per_file": {
                        c.source: round(r, 3)
                        for c, (r, _) in zip(real_clouds, real_ratios, strict=True)
                    },
                },
                "generated": {
                    "n": len(gr),
                    "median_ratio": round(float(np.median(gr)), 3),
                    "worst_ratio": round(float(gr.max()), 3),
                },
                "cards": {"real": mr, "generated": mg},
            }
        )
    )


if __name__ == "__main__":
    main()
