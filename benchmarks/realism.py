"""How much the embedded corpus looks like real VRoid hair, measured against real files.

    python -m benchmarks.realism [--real DIR] [--n 400] [--seed 11] [--points 2048]
    python -m benchmarks.realism --folds K [--candidates 24] [--fit-seed 0]

Builds every real file under ``--real`` (default ../shared/real-vroid, subfolders
included) with every valid card kept (the recall and outlier gates off), and two
generated corpora of ``--n`` clean characters of params.yaml's ``synthesize`` (seeds
``--seed`` and ``--seed + 1``; cached under .bench/). Each hairstyle becomes a cloud of
``--points`` surface points of the mesh rebuilt from its control points, in metres (the
shard row's ``norm_scale`` undone), moved so that the top centre of its bounding box is
the origin.

For each real hairstyle it prints the Chamfer distance to its nearest generated
hairstyle divided by the hairstyle's own sampling floor (the Chamfer distance between two
disjoint samples of its own surface, as many points each): 1 means a generated
hairstyle as close as a second sample of itself. The in-distribution level is the same
ratio for the hairstyles of the second generated corpus against the first. Then the
distributions of the real and the generated hairstyles side by side (medians): points per
card, width, thickness, arc length, turning per metre (the angle between consecutive
segments summed over a card, over its arc length), root height below the hair's top,
tip direction (the y of the unit vector from root to tip), cards per hairstyle, and the
short / medium / long shares (:data:`LENGTH_BOUNDS`).

With ``--folds K``, the grammar's params are fitted (:mod:`benchmarks.realism_fit`: a
seeded search of ``--candidates`` around the grammar's own params, never params.yaml's,
then the style mix and moment matching) and the fit cross-validated: the
real files are dealt into K folds; each fold is measured with the fit made on the other
folds alone. It prints the cross-validated median and worst beside the fit on all files
and params.yaml's own, the fit's distribution table and its params.

The last line is one JSON object with the figures.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from animehair.build import build
from benchmarks import realism_fit as fit
from benchmarks.clouds import clouds_of, nearest_ratios
from benchmarks.common import (
    CACHE,
    REAL_VROID,
    corpus,
    corpus_tag,
    in_process,
    parser,
    source_version,
)
from pipeline.dataset.readers import iter_hairstyles
from pipeline.dataset.records import Hairstyle
from pipeline.geometry.arrays import card_offsets
from pipeline.run.params import Params, SynthesizeParams, default_params
from stages.synthesize import Kind, design_character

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


#: a hairstyle's length class by its drop (metres from its top to its lowest control
#: point): short above 0.30 (the shoulders of a 1.6 m character), long from 0.45 (the chest)
LENGTH_BOUNDS = (0.30, 0.45)
LENGTH_NAMES = ("short", "medium", "long")


def length_classes(hairstyles: list[Hairstyle]) -> np.ndarray:
    drop = [float(np.ptp(h.points[:, 1])) / h.ident.norm_scale for h in hairstyles]
    return np.searchsorted(LENGTH_BOUNDS, drop, side="right")


def shares(classes: np.ndarray) -> np.ndarray:
    return np.bincount(classes, minlength=len(LENGTH_NAMES)) / max(len(classes), 1)


def print_distribution(
    real: dict[str, float], real_shares: np.ndarray, gen: dict[str, float], gen_shares
) -> None:
    """Real and generated side by side: per-card medians, cards per hairstyle, shares."""
    print(f"  {'':<30}{'real':>10}{'generated':>12}{'ratio':>8}")
    for key, label, unit in (*CARD_STATS, ("cards", "cards per hairstyle", "")):
        name = f"{label} ({unit})" if unit else label
        ratio = gen[key] / real[key] if real[key] else float("nan")
        print(f"  {name:<30}{real[key]:>10.4f}{gen[key]:>12.4f}{ratio:>8.2f}")
    for name, r, g in zip(LENGTH_NAMES, real_shares, gen_shares, strict=True):
        label = f"{name} share (points: gen - real)"
        print(f"  {label:<30}{r:>10.2f}{g:>12.2f}{100 * (g - r):>+8.0f}")


def built_tag(args, seed: int, name: str, version: str) -> str:
    """The cache name of a built generated corpus and of its scores: the generated
    corpus's own (params.yaml's ``synthesize`` included) and the data path's sources."""
    tag = corpus_tag(args.n, seed, clean=True, name=name)
    return f"realism-{tag.removeprefix('corpus-')}-{version}"


def generated_corpus(args, gen_params: Params, version: str, synth=None, name="", seed=None):
    """A clean generated corpus of ``args.n`` characters, built (cached under .bench/)."""
    seed = args.seed if seed is None else seed
    out = CACHE / built_tag(args, seed, name, version)
    if (out / "DONE").exists():
        return list(iter_hairstyles(out))
    root = corpus(args.n, seed=seed, clean=True, synth=synth, name=name)
    built = built_hairstyles(root, out, gen_params)
    if name:  # a search candidate: its built hairstyles are all that is kept
        shutil.rmtree(root)
    return built


def measure(real, real_clouds, generated, second, args) -> dict:
    """Today's params.yaml against the real files: ratios, in-distribution level, table."""
    pool = clouds_of(generated, args.points, floors=False)
    real_ratios = nearest_ratios(real_clouds, pool)
    gen_ratios = nearest_ratios(clouds_of(second, args.points), pool)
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
    real_stats, gen_stats = card_stats(real), card_stats(generated)
    mr, mg = medians(real_stats), medians(gen_stats)
    sr, sg = shares(length_classes(real)), shares(length_classes(generated))
    print(
        f"\nper card, medians (real {len(real_stats['points'])} cards, generated "
        f"{len(gen_stats['points'])}), and the length shares:"
    )
    print_distribution(mr, sr, mg, sg)
    return {
        "real": {
            "n": len(rr),
            "median_ratio": round(float(np.median(rr)), 3),
            "worst_ratio": round(float(rr.max()), 3),
            "per_file": {
                c.source: round(r, 3) for c, (r, _) in zip(real_clouds, real_ratios, strict=True)
            },
        },
        "generated": {
            "n": len(gr),
            "median_ratio": round(float(np.median(gr)), 3),
            "worst_ratio": round(float(gr.max()), 3),
        },
        "cards": {"real": mr, "generated": mg},
        "length_shares": {"real": sr.round(3).tolist(), "generated": sg.round(3).tolist()},
    }


def style_of(p: SynthesizeParams, source: str) -> str:
    """The style of a clean generated character (``vroid_<index>.vrm``), drawn again."""
    index = int(Path(source).stem.rsplit("_", 1)[1])
    rng = np.random.default_rng([p.seed, index])
    return design_character(rng, index, Kind.CLEAN, p).style


def scores(real_clouds, hs: list[Hairstyle], p: SynthesizeParams, args) -> dict:
    """A generated corpus against the real files: every file's nearest ratio and its
    nearest's style, the per-card medians and the length shares."""
    near = nearest_ratios(real_clouds, clouds_of(hs, args.points, floors=False))
    return {
        "ratios": [r for r, _ in near],
        "medians": {k: float(v) for k, v in medians(card_stats(hs)).items()},
        "shares": shares(length_classes(hs)).tolist(),
        "nearest": [style_of(p, source) for _, source in near],
    }


def scorer(real_clouds, args, gen_params: Params, version: str):
    """``evaluate(overrides) -> Scored``: a candidate's corpus built and scored against
    every real file; the scores are cached under .bench/ beside the built corpus."""
    key = hashlib.sha256(repr([(c.source, c.points.shape) for c in real_clouds]).encode())
    real_key = key.hexdigest()[:8]

    def evaluate(overrides: dict[str, float]) -> fit.Scored:
        name = fit.tag(overrides) if overrides else ""
        cached = CACHE / f"{built_tag(args, args.seed, name, version)}-score-{real_key}.json"
        if cached.exists():
            d = json.loads(cached.read_text())
        else:
            hs = generated_corpus(args, gen_params, version, overrides, name)
            p = dataclasses.replace(default_params().synthesize, **overrides, seed=args.seed)
            d = scores(real_clouds, hs, p, args)
            cached.write_text(json.dumps(d))
            print(
                f"  built {name or 'base':>8}: median {np.median(d['ratios']):.2f}, worst "
                f"{max(d['ratios']):.2f}",
                flush=True,
            )
        ratios, shares_ = np.array(d["ratios"]), np.array(d["shares"])
        return fit.Scored(overrides, ratios, d["medians"], shares_, d["nearest"])

    return evaluate


def search(real, real_clouds, args, gen_params: Params, version: str) -> dict:
    """The fit of the grammar's params (benchmarks.realism_fit), cross-validated."""
    real_set = fit.RealSet([card_stats([h]) for h in real], length_classes(real))
    evaluate = scorer(real_clouds, args, gen_params, version)
    own = evaluate({})  # params.yaml's own: measured, never a candidate
    pool = [evaluate(c) for c in fit.candidates(args.candidates, args.fit_seed)]
    fold_files = fit.folds(len(real), args.folds, args.fit_seed)
    cv = fit.cross_validate(pool, real_set, fold_files, evaluate)
    for f, (files, c) in enumerate(zip(fold_files, cv.fits, strict=True)):
        held = cv.held[files]
        print(
            f"fold {f}: {len(files)} files held, fit on the other {len(real) - len(files)} "
            f"({fit.tag(c.overrides)}, {c.step}); held median {np.median(held):.2f}, worst "
            f"{held.max():.2f}: " + ", ".join(Path(real[i].ident.source).stem for i in files)
        )
    best = cv.fit_all
    print(
        f"\nthe fit on all files: {fit.tag(best.overrides)}, {best.step}"
        f"\ncross-validated ({args.folds} folds): median {np.median(cv.held):.2f}, worst "
        f"{cv.held.max():.2f}; fitted on all {len(real)} files: median "
        f"{np.median(best.ratios):.2f}, worst {best.ratios.max():.2f}; params.yaml's own: "
        f"median {np.median(own.ratios):.2f}, worst {own.ratios.max():.2f}"
    )
    print("\nthe fit on all files, per card (medians), and the length shares:")
    everyone = np.arange(len(real))
    print_distribution(
        medians(card_stats(real)), real_set.shares(everyone), best.medians, best.shares
    )
    params = fit.full(best.overrides)
    print(f"\nsynthesize params of the fit on all files: {json.dumps(params)}")
    return {
        "folds": args.folds,
        "candidates": args.candidates,
        "cross_validated": {
            "median_ratio": round(float(np.median(cv.held)), 3),
            "worst_ratio": round(float(cv.held.max()), 3),
            "per_file": {
                c.source: round(float(r), 3) for c, r in zip(real_clouds, cv.held, strict=True)
            },
        },
        "fit_all": {
            "median_ratio": round(float(np.median(best.ratios)), 3),
            "worst_ratio": round(float(best.ratios.max()), 3),
            "synthesize": params,
        },
    }


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--real", default=str(REAL_VROID), help="folder of real hair files")
    ap.add_argument("--n", type=int, default=400, help="generated characters per corpus")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--points", type=int, default=2048, help="surface points per cloud")
    ap.add_argument("--folds", type=int, default=0, help="cross-validate a fit in K folds")
    ap.add_argument("--candidates", type=int, default=24, help="the search's candidates")
    ap.add_argument("--fit-seed", type=int, default=0, help="the search's and folds' seed")
    args = ap.parse_args()
    params = in_process(every_card(default_params()))
    version = source_version("stages", "pipeline", "schemas")
    real_dir = Path(args.real).resolve()
    with tempfile.TemporaryDirectory(prefix="realism-") as tmp:
        real = built_hairstyles(real_dir, Path(tmp) / "real", params)
    real_clouds = clouds_of(real, args.points)
    gen_params = in_process(default_params().replace(shards={"test_size": 0, "val_size": 0}))
    print(f"{len(real)} real hairstyles from {real_dir}, against {args.n} generated ones")
    if args.folds:
        figures = search(real, real_clouds, args, gen_params, version)
    else:
        generated = [
            generated_corpus(args, gen_params, version, seed=s) for s in (args.seed, args.seed + 1)
        ]
        figures = measure(real, real_clouds, *generated, args)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
