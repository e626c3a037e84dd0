"""Does the model learn the distribution? Train on a generated corpus, judge on test hairstyles.

    python -m benchmarks.learn [--minutes 30] [--n 1000] [--tests 100] [--seeds 3] [--docs]
                               [--first-seed 0]
    python -m benchmarks.learn --reuse-model [--seeds K] [--prefix-cards K]   # the last models

Synthesizes ``--n`` characters (not timed, cached under .bench/), builds them on the
stages' Dask cluster, and for each of ``--seeds`` training seeds (counting from
``--first-seed``) trains the preset for ``--minutes`` of wall clock on this machine.
Then, per seed, a protocol that cannot flatter the model:

- the sampling settings (:data:`CANDIDATES`, greedy decoding and its variants) are
  chosen on ``--val`` validation hairstyles by their median Chamfer distance to the
  original meshes; the test split is scored once, with the chosen settings;
- every one of the ``--tests`` test hairstyles counts: a failed sample (no card, or the
  token limit hit) is scored worst (``model.metrics.WORST``) and counted;
- Chamfer, Hausdorff and Voxel-IoU are scored (not the EMD and the card-level variants
  of the evaluate stage, whose exact assignments would take most of the run's time);
- each median comes with its 95% bootstrap interval, beside the baselines measured on the
  same hairstyles: a random training hairstyle, the training hairstyle nearest to the
  input cloud by Chamfer distance (retrieval), and the representation's own round trip
  (floor); chance is the unigram cross-entropy of the training split's level frequencies;
- ``val_ce_shuffled - val_ce``: the rise of the validation cross-entropy when every
  hairstyle is given another one's cloud, what the model takes from its condition.

Then the same model and settings on the real hair files of ``--real`` (default
../shared/real-vroid, subfolders included; every valid card kept, each file with one a
test hairstyle, the baselines drawn from the generated training split): whether what it
learned from the generator carries over to real hair (the JSON's ``real``).

Writes the first seed's contact sheets, roots and training curve under .bench/learn/
(into docs/ with ``--docs``, the pictures docs/benchmarks.md shows) and prints, as its
last line, one JSON object: each seed's figures and their spread over the seeds.
``--prefix-cards K`` gives every test hairstyle's first K true cards and lets the model
generate the rest: how much of the error lies in how a hairstyle starts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from animehair.build import build, reference_surface
from benchmarks.common import CACHE, REAL_VROID, REPO, corpus, in_process, parser, source_version
from model import checkpoint
from model.charm_config import PIECEWISE, CharmConfig
from model.charm_data import charm_levels
from model.config import load_config
from model.data import ShardDataset, bucketed, collate_for
from model.evaluate import EvalConfig, evaluate
from model.history import read_history
from model.sample import SampleConfig
from model.tokenizer import encode_points
from model.train import evaluate_loss, train
from pipeline.dataset.readers import iter_hairstyles
from pipeline.run.io import input_files
from pipeline.run.layout import POINTCLOUDS_DIR, metrics_path, model_path
from pipeline.run.params import default_params


def unigram_ce(root: Path, model) -> float:
    """Cross-entropy of the validation points under the training split's per-attribute
    level frequencies (add-one smoothed), summed over the five attributes; the levels
    are those of the model config's family (its tokenizer, or the official bins)."""
    levels_of, sizes = _levels(model)
    counts = [np.ones(n) for n in sizes]
    for h in iter_hairstyles(root, split="train"):
        lv = levels_of(h)
        for a in range(5):
            counts[a] += np.bincount(lv[:, a], minlength=len(counts[a]))
    logp = [np.log(c / c.sum()) for c in counts]
    total, n = 0.0, 0
    for h in iter_hairstyles(root, split="val"):
        lv = levels_of(h)
        total += sum(float(logp[a][lv[:, a]].sum()) for a in range(5))
        n += len(lv)
    return -total / max(n, 1)


def _levels(model):
    """(hairstyle -> (P, 5) levels, the five attributes' level counts) of a model config."""
    if isinstance(model, CharmConfig):
        sizes = [getattr(model, name).n_levels for name in PIECEWISE]
        return (lambda h: charm_levels(h, model)), sizes
    tok = model.tokenizer
    return (lambda h: encode_points(h.points, h.width, h.thickness, tok)), list(tok.n_levels)


def val_ce(ckpt: Path, root: Path, *, shuffled: bool = False) -> float:
    """The model's one-hot cross-entropy over every validation hairstyle. ``shuffled``:
    each hairstyle scored under the next one's cloud instead of its own; how much higher
    that is says how much the model reads its condition."""
    model, cfg, _ = checkpoint.load(ckpt)
    # the validation set the training run scores (model.train), here in full
    ds = ShardDataset.of_model(
        root, root / POINTCLOUDS_DIR, cfg.model, "val", seed=cfg.seed + 1, shuffle=False
    )
    samples = list(ds)
    if shuffled:
        clouds = [s.cloud for s in samples[1:] + samples[:1]]
        samples = [dataclasses.replace(s, cloud=c) for s, c in zip(samples, clouds, strict=True)]
    batches = list(
        bucketed(
            iter(samples),
            batch_size=cfg.batch_size,
            bucket_size=10**6,
            seed=0,
            collate=collate_for(cfg.model),
        )
    )
    return evaluate_loss(model, batches, cfg, torch.device("cpu"))["ce"]


def plot_curve(history: list[dict], unigram: float, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    minutes = [h["seconds"] / 60 for h in history]
    ax.plot(minutes, [h["train_ce"] for h in history], lw=0.6, alpha=0.6, label="train CE")
    val = [(h["seconds"] / 60, h["val_ce"]) for h in history if "val_ce" in h]
    if val:
        ax.plot(*zip(*val, strict=True), "o-", label="val CE (4 batches)")
    ax.axhline(unigram, color="k", ls="--", lw=1, label=f"unigram CE {unigram:.1f}")
    ax.axhline(0.75 * unigram, color="r", ls=":", lw=1, label="target: 0.75 x unigram")
    ax.set_xlabel("minutes of training (2 CPU cores)")
    ax.set_ylabel("cross-entropy per control point (nats, 5 attributes)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


#: the sampling settings chosen among on the validation split (greedy decoding, with
#: and without the copy rule, and with drawn roots)
CANDIDATES = {
    "greedy": {},
    "greedy, no copy rule": {"copy_points": 0},
    "greedy, roots drawn at 0.7": {"root_temperature": 0.7},
}
#: the official network's sampler has no such variants: greedy, as its infer.py
CHARM_CANDIDATES = {"greedy": {}}


#: the metrics scored here: EMD and the card-level variants (the evaluate stage's, and
#: ``animehair evaluate``'s) would take most of the run's time on a CPU
LEARN_METRICS = ("chamfer", "hausdorff", "voxel_iou")


def judge(ckpt: Path, data: Path, root: Path, params, args, scratch: Path) -> dict:
    """Choose the sampling settings on the validation split, then score the test split
    once with them; returns both evaluations and the choice."""
    reference = reference_surface(root, params)
    on_val = {}
    charm = checkpoint.read_metadata(ckpt).get("family") == "charm"
    candidates = CHARM_CANDIDATES if charm else CANDIDATES
    for name, over in candidates.items():
        sample = dataclasses.replace(SampleConfig(temperature=0.0), **over)
        ev = evaluate(
            ckpt,
            data,
            data / POINTCLOUDS_DIR,
            scratch / "val",
            cfg=EvalConfig(
                args.val, "val", 0, sample, batch=args.batch, metrics=("chamfer",), card_level=False
            ),
            reference=reference,
        )
        on_val[name] = ev["model"]["chamfer"]["median"]
    chosen = min(on_val, key=on_val.get)
    sample = dataclasses.replace(SampleConfig(temperature=0.0), **candidates[chosen])
    t0 = time.perf_counter()
    test = evaluate(
        ckpt,
        data,
        data / POINTCLOUDS_DIR,
        scratch / "test",
        cfg=EvalConfig(
            args.tests,
            "test",
            0,
            sample,
            batch=args.batch,
            prefix_cards=args.prefix_cards,
            metrics=LEARN_METRICS,
            card_level=False,
        ),
        reference=reference,
    )
    return {
        "val": on_val,
        "chosen": chosen,
        "sample": sample,
        "test": test,
        "seconds": time.perf_counter() - t0,
    }


def score_real(ckpt: Path, data: Path, sample: SampleConfig, real_dir: Path, out: Path):
    """The model on the real hair files of ``real_dir`` (subfolders included; each file
    with a valid card a test hairstyle, every valid card kept), the baselines from the
    generated build ``data``'s train split; None without such files."""
    if not real_dir.exists():
        return None
    n = len(input_files(real_dir))
    params = in_process(default_params()).replace(
        gates={"min_recall": 0.0}, shards={"test_size": n, "val_size": 0}
    )
    tag = source_version("schemas", "pipeline", "stages")
    key = hashlib.sha256(str(real_dir.resolve()).encode()).hexdigest()[:8]
    real = CACHE / f"learn-real-{key}-{tag}"
    if not (real / "DONE").exists():
        shutil.rmtree(real, ignore_errors=True)
        build(real_dir, real, params)
        (real / "DONE").write_text("ok\n")
    return evaluate(
        ckpt,
        real,
        real / POINTCLOUDS_DIR,
        out,
        cfg=EvalConfig(n, "test", 0, sample, batch=n, metrics=LEARN_METRICS, card_level=False),
        reference=reference_surface(real_dir, params),
        train_from=(data, data / POINTCLOUDS_DIR),
    )


def figures(ev: dict) -> dict:
    """The JSON's figures of one evaluation: median Chamfers with their intervals, the
    hairstyles and failures, EOS rate, cards ratio."""

    def med(m):
        c = ev[m]["chamfer"]
        return {"median": round(c["median"], 5), "ci95": [round(x, 5) for x in c["median_ci95"]]}

    return {
        "hairstyles": ev["hairstyles"],
        "failures": ev["failures"],
        "chamfer": {m: med(m) for m in ("model", "random_train", "retrieval", "floor")},
        "eos_rate": ev["eos_rate"],
        "cards_ratio": round(ev["cards_ratio"], 3),
    }


def spread(per_seed: list[dict], path: tuple[str, ...]) -> dict:
    """Mean, min and max over the seeds of the figure at ``path``."""
    v = []
    for r in per_seed:
        for k in path:
            r = r[k]
        v.append(r)
    return {"mean": round(float(np.mean(v)), 5), "min": min(v), "max": max(v)}


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--tests", type=int, default=100)
    ap.add_argument("--val", type=int, default=40, help="validation hairstyles for the choice")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds")
    ap.add_argument("--first-seed", type=int, default=0, help="the first training seed")
    ap.add_argument("--batch", type=int, default=20, help="hairstyles generated together")
    # cpu_tiny, not cpu_small: in 30 minutes of these 2 cores it makes more steps and
    # scored better on every figure (docs/experiments.md)
    ap.add_argument("--preset", default="cpu_tiny")
    ap.add_argument(
        "--docs", action="store_true", help="write the pictures into docs/ (else .bench/learn/)"
    )
    ap.add_argument("--override", default="{}", help="JSON of config keys to override")
    ap.add_argument(
        "--reuse-model",
        action="store_true",
        help="score the last run's model of each seed trained the same way (train the others)",
    )
    ap.add_argument(
        "--model",
        default=str(CACHE / "learn-model"),
        help="the folder the models are trained into, one per seed (and scored from, with "
        "--reuse-model)",
    )
    ap.add_argument(
        "--real", default=str(REAL_VROID), help="folder of real hair files to score on too"
    )
    ap.add_argument(
        "--prefix-cards",
        type=int,
        default=0,
        help="give each test hairstyle's first K true cards, generate the rest",
    )
    args = ap.parse_args()
    torch.manual_seed(0)
    root = corpus(args.n, seed=21)
    params = default_params().replace(shards={"test_size": args.tests, "val_size": args.val})
    data = CACHE / (
        f"learn-n{args.n}-t{args.tests}-v{args.val}-"
        f"{source_version('schemas', 'pipeline', 'stages')}"
    )
    t0 = time.perf_counter()
    if not (data / "DONE").exists():
        shutil.rmtree(data, ignore_errors=True)
        build(root, data, params)
        (data / "DONE").write_text("ok\n")
    built = time.perf_counter() - t0
    docs = REPO / "docs" if args.docs else CACHE / "learn"
    docs.mkdir(parents=True, exist_ok=True)
    per_seed = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        cfg = load_config(args.preset, {**json.loads(args.override), "seed": seed})
        out = Path(args.model) / f"seed{seed}"
        # what the model was trained on and how: a model is reused only for the same
        trained_as = {"data": data.name, "preset": args.preset, "minutes": args.minutes}
        trained_as["override"] = json.loads(args.override)
        marker = out / "learn.json"
        same = marker.exists() and json.loads(marker.read_text()) == trained_as
        if args.reuse_model and same and model_path(out).exists():
            metrics = json.loads(metrics_path(out).read_text())
        else:
            shutil.rmtree(out, ignore_errors=True)
            metrics = train(
                cfg, data, data / POINTCLOUDS_DIR, out, minutes=args.minutes, progress=False
            )
            marker.write_text(json.dumps(trained_as))
        ckpt = model_path(out)
        unigram = unigram_ce(data, cfg.model)
        vce, vce_shuffled = val_ce(ckpt, data), val_ce(ckpt, data, shuffled=True)
        scratch = CACHE / f"learn-eval-seed{seed}"
        judged = judge(ckpt, data, root, params, args, scratch)
        real = score_real(ckpt, data, judged["sample"], Path(args.real), scratch / "real")
        print(
            f"seed {seed}: train {metrics['seconds'] / 60:.1f} min ({metrics['steps']} steps), "
            f"test scoring {judged['seconds']:.0f} s; on val {judged['val']} -> "
            f"{judged['chosen']!r}; failures {judged['test']['failures']}"
        )
        per_seed.append(
            {
                "seed": seed,
                "steps": metrics["steps"],
                "tokens_per_s": round(metrics["tokens_per_s"], 1),
                "val_ce": round(vce, 3),
                "val_ce_shuffled_minus_val_ce": round(vce_shuffled - vce, 3),
                "unigram_ce": round(unigram, 3),
                "chosen": judged["chosen"],
                "test": figures(judged["test"]),
                **({} if real is None else {"real": figures(real)}),
            }
        )
        if seed == 0:
            shutil.copy(scratch / "test" / "contact_sheet.png", docs / "learn_contact_sheet.png")
            shutil.copy(scratch / "test" / "roots.png", docs / "learn_roots.png")
            if real is not None:
                shutil.copy(
                    scratch / "real" / "contact_sheet.png", docs / "learn_real_contact_sheet.png"
                )
            plot_curve(read_history(out), unigram, docs / "learn_curve.png")
    summary = {
        f"{split}_{m}": spread(per_seed, (split, "chamfer", m, "median"))
        for split in ("test", "real")
        if all(split in r for r in per_seed)
        for m in ("model", "random_train", "retrieval")
    }
    print(f"build {built:.0f} s")
    print(json.dumps({"seeds": per_seed, "over_seeds": summary}))


if __name__ == "__main__":
    main()
