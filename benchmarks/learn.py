"""Does the model learn the distribution? Train on a generated corpus, judge on test hairstyles.

    python -m benchmarks.learn [--minutes 30] [--n 1000] [--tests 20] [--preset cpu_tiny] [--docs]
    python -m benchmarks.learn --reuse-model [--sample JSON] [--prefix-cards K]   # the last model

Synthesizes ``--n`` characters (not timed, cached under .bench/), builds them on the
stages' Dask cluster, trains the preset for ``--minutes`` of wall clock on this machine,
then generates greedily for ``--tests`` test hairstyles and scores them against the
original meshes (the evaluate stage's metrics), beside the baselines measured on the same
hairstyles: a random training hairstyle, the training hairstyle nearest to the input
cloud by Chamfer distance, and the representation's own round trip (``floor``). Chance
is the unigram cross-entropy: per-attribute level frequencies of the training split,
scored on the validation split like the model's ``val_ce``.

Writes the contact sheet, the roots seen from above and the training curve under
.bench/learn/ (into docs/ with ``--docs``, the pictures docs/benchmarks.md shows) and
prints, as its last line, one JSON object with the figures docs/benchmarks.md quotes. ``val_ce_shuffled`` is the validation CE with every hairstyle given another one's
cloud: the gap to ``val_ce`` is what the model takes from its condition.

``--reuse-model`` skips training and scores the model the last run left in .bench/, or the
one in ``--model`` (with ``--sample``, under other sampling rules): the same figures for the
same weights.
``--prefix-cards K`` gives every test hairstyle's first K true cards and lets the model
generate the rest: how much of the error lies in how a hairstyle starts.
``--sample '{"root_temperature": 0.7}'`` overrides sampling rules; the default is greedy.

Then the same model and sampling on the real hair files of ``--real`` (default
../shared/real-vroid, subfolders included; every valid card kept, each file with one a
test hairstyle, the baselines drawn from the generated training split): whether what it
learned from the generator carries over to real hair. Its sheet is
``learn_real_contact_sheet.png`` and its figures the JSON's ``real``, with the number of
hairstyles and each median's 95% bootstrap interval (absent without the folder).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from animehair.build import build, reference_surface
from benchmarks.common import CACHE, REAL_VROID, REPO, corpus, in_process, parser, source_version
from model import checkpoint
from model.config import load_config
from model.data import ShardDataset, bucketed
from model.evaluate import EvalConfig, evaluate
from model.sample import SampleConfig
from model.tokenizer import encode_points
from model.train import evaluate_loss, train
from pipeline.dataset.readers import iter_hairstyles
from pipeline.run.io import input_files
from pipeline.run.layout import POINTCLOUDS_DIR, metrics_path, model_path
from pipeline.run.params import default_params


def unigram_ce(root: Path, tok) -> float:
    """Cross-entropy of the validation points under the training split's per-attribute
    level frequencies (add-one smoothed), summed over the five attributes."""
    counts = [np.ones(n) for n in tok.n_levels]
    for h in iter_hairstyles(root, split="train"):
        lv = encode_points(h.points, h.width, h.thickness, tok)
        for a in range(5):
            counts[a] += np.bincount(lv[:, a], minlength=len(counts[a]))
    logp = [np.log(c / c.sum()) for c in counts]
    total, n = 0.0, 0
    for h in iter_hairstyles(root, split="val"):
        lv = encode_points(h.points, h.width, h.thickness, tok)
        total += sum(float(logp[a][lv[:, a]].sum()) for a in range(5))
        n += len(lv)
    return -total / max(n, 1)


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
    batches = list(bucketed(iter(samples), batch_size=cfg.batch_size, bucket_size=10**6, seed=0))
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


def score_real(ckpt: Path, data: Path, sample: SampleConfig, real_dir: Path) -> dict | None:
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
    ev = evaluate(
        ckpt,
        real,
        real / POINTCLOUDS_DIR,
        CACHE / "learn-real-eval",
        cfg=EvalConfig(n, "test", 0, sample, batch=n),
        reference=reference_surface(real_dir, params),
        train_from=(data, data / POINTCLOUDS_DIR),
    )
    rows = pq.read_table(CACHE / "learn-real-eval" / "per_hairstyle.parquet").to_pylist()
    ev["intervals"] = {
        m: bootstrap_median([r.get(f"{m}_chamfer") for r in rows])
        for m in ("model", "random_train", "retrieval", "floor")
    }
    return ev


def bootstrap_median(values, *, draws: int = 10_000, seed: int = 0) -> dict:
    """The median of ``values`` with its 95% bootstrap interval (percentiles of the
    medians of ``draws`` resamples); a hairstyle with no value (no card sampled) is
    scored as the worst of the others."""
    x = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
    if not len(x) or np.isnan(x).all():
        return {"n": len(x), "median": None, "ci95": None}
    x = np.where(np.isnan(x), np.nanmax(x), x)
    rng = np.random.default_rng(seed)
    meds = np.median(x[rng.integers(len(x), size=(draws, len(x)))], axis=1)
    lo, hi = np.percentile(meds, [2.5, 97.5])
    return {
        "n": len(x),
        "median": round(float(np.median(x)), 5),
        "ci95": [round(lo, 5), round(hi, 5)],
    }


def figures(ev: dict) -> dict:
    """The JSON's figures of one evaluation: median Chamfers, EOS rate, cards ratio."""
    med = {m: ev[m]["chamfer"]["median"] for m in ("model", "random_train", "retrieval", "floor")}
    return {
        "chamfer": {k: round(v, 5) for k, v in med.items()},
        "eos_rate": ev["eos_rate"],
        "cards_ratio": round(ev["cards_ratio"], 3),
    }


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--tests", type=int, default=20)
    # cpu_tiny, not cpu_small: in 30 minutes of these 2 cores it makes more steps and
    # scored better on every figure (docs/experiments.md)
    ap.add_argument("--preset", default="cpu_tiny")
    ap.add_argument(
        "--docs", action="store_true", help="write the pictures into docs/ (else .bench/learn/)"
    )
    ap.add_argument("--override", default="{}", help="JSON of config keys to override")
    ap.add_argument(
        "--reuse-model", action="store_true", help="score the last run's model, no training"
    )
    ap.add_argument(
        "--model",
        default=str(CACHE / "learn-model"),
        help="the folder the model is trained into (and scored from, with --reuse-model)",
    )
    ap.add_argument("--sample", default="{}", help="JSON of SampleConfig fields to override")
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
    params = default_params().replace(shards={"test_size": args.tests, "val_size": 20})
    data = CACHE / f"learn-n{args.n}-{source_version('schemas', 'pipeline', 'stages')}"
    t0 = time.perf_counter()
    if not (data / "DONE").exists():
        shutil.rmtree(data, ignore_errors=True)
        build(root, data, params)
        (data / "DONE").write_text("ok\n")
    built = time.perf_counter() - t0
    cfg = load_config(args.preset, json.loads(args.override))
    out = Path(args.model)
    if args.reuse_model:
        if not (metrics_path(out).exists() and model_path(out).exists()):
            raise SystemExit(f"--reuse-model: no trained model in {out}; run without it first")
        metrics = json.loads(metrics_path(out).read_text())
    else:
        shutil.rmtree(out, ignore_errors=True)
        metrics = train(
            cfg, data, data / POINTCLOUDS_DIR, out, minutes=args.minutes, progress=False
        )
    history = json.loads((out / "history.json").read_text())
    ckpt = model_path(out)
    unigram = unigram_ce(data, cfg.model.tokenizer)
    vce, vce_shuffled = val_ce(ckpt, data), val_ce(ckpt, data, shuffled=True)
    t1 = time.perf_counter()
    sample = dataclasses.replace(SampleConfig(temperature=0.0), **json.loads(args.sample))
    ev = evaluate(
        ckpt,
        data,
        data / POINTCLOUDS_DIR,
        CACHE / "learn-eval",
        cfg=EvalConfig(
            args.tests, "test", 0, sample, batch=args.tests, prefix_cards=args.prefix_cards
        ),
        reference=reference_surface(root, params),
    )
    sampled = time.perf_counter() - t1
    real = score_real(ckpt, data, sample, Path(args.real))
    docs = REPO / "docs" if args.docs else CACHE / "learn"
    docs.mkdir(parents=True, exist_ok=True)
    shutil.copy(CACHE / "learn-eval" / "contact_sheet.png", docs / "learn_contact_sheet.png")
    shutil.copy(CACHE / "learn-eval" / "roots.png", docs / "learn_roots.png")
    if real is not None:
        shutil.copy(
            CACHE / "learn-real-eval" / "contact_sheet.png", docs / "learn_real_contact_sheet.png"
        )
    plot_curve(history, unigram, docs / "learn_curve.png")
    print(
        f"build {built:.0f} s, train {metrics['seconds'] / 60:.1f} min "
        f"({metrics['steps']} steps), sampling + scoring {sampled:.0f} s; "
        f"failures {ev['failures']}; "
        f"copies cut per hairstyle {ev['copies']}"
    )
    print(
        json.dumps(
            {
                "val_ce": round(vce, 3),
                "val_ce_shuffled": round(vce_shuffled, 3),
                "unigram_ce": round(unigram, 3),
                **figures(ev),
                "minutes": round(metrics["seconds"] / 60, 2),
                "tokens_per_s": round(metrics["tokens_per_s"], 1),
                **({} if real is None else {"real": {**figures(real), **real["intervals"]}}),
            }
        )
    )


if __name__ == "__main__":
    main()
