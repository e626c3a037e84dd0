"""Statistics of a shards root (the paper's "Statistical analysis of AnimeHair data").

Per-point attributes x, y, z, width, thickness; per-hairstyle cards and points; per
card points; hair length classes. Hair length of a hairstyle is the arc length of its
longest card (normalized units): short < 0.25 <= medium <= 0.40 < long. Read one row
group at a time; used by the stats stage (with plots), the dataset card and the report.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import numpy as np

import schemas
from pipeline.dataset import arrow
from pipeline.dataset.render import save_figure
from pipeline.run.io import atomic_path
from pipeline.run.layout import shard_files

PERCENTILES = (1, 5, 25, 50, 75, 95, 99)
LENGTH_CLASSES = (("short", 0.0, 0.25), ("medium", 0.25, 0.40), ("long", 0.40, np.inf))
POINT_ATTRS = ("x", "y", "z", "width", "thickness")
HIST_BINS = 40
#: every statistic, in table order
KEYS = (*POINT_ATTRS, "cards", "points", "card_points", "length")


def collect(shard_dir: str | Path) -> dict[str, np.ndarray]:
    """Value arrays of every statistic, streaming one row group at a time."""
    files = shard_files(shard_dir)
    acc: dict[str, list] = {
        k: [] for k in (*POINT_ATTRS, "cards", "points", "card_points", "length")
    }
    splits: Counter = Counter()
    for path in files:
        pf = schemas.open_parquet(path, schemas.HAIRSTYLE_SCHEMA)
        for g in range(pf.num_row_groups):
            t = schemas.read_row_group(
                pf,
                g,
                schemas.HAIRSTYLE_SCHEMA,
                where=str(path),
                columns=["split", "card_length", *POINT_ATTRS],
            )
            splits.update(t.column("split").to_pylist())
            lengths = t.column("card_length").combine_chunks()
            cl = arrow.to_numpy(lengths.values)
            per_row = np.diff(arrow.list_offsets(lengths))
            acc["cards"].append(per_row)
            acc["card_points"].append(cl)
            vals = {a: arrow.to_numpy(t.column(a).combine_chunks().values) for a in POINT_ATTRS}
            for a in POINT_ATTRS:
                acc[a].append(vals[a])
            pts_off = arrow.list_offsets(t.column("x").combine_chunks())
            acc["points"].append(np.diff(pts_off))
            # arc length of each card, then the longest card of each hairstyle
            xyz = np.stack([vals["x"], vals["y"], vals["z"]], 1).astype(np.float64)
            seg = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
            card_start = np.concatenate([[0], np.cumsum(cl)[:-1]])
            same = np.ones(len(seg), dtype=bool)
            same[card_start[1:] - 1] = False  # no segment across cards
            card_id = np.repeat(np.arange(len(cl)), cl)[:-1] if len(cl) else np.zeros(0, int)
            arc = np.bincount(card_id[same], weights=seg[same], minlength=len(cl))
            row_of_card = np.repeat(np.arange(len(per_row)), per_row)
            longest = np.zeros(len(per_row))
            np.maximum.at(longest, row_of_card, arc)
            acc["length"].append(longest)
    out = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in acc.items()}
    out["_splits"] = splits
    return out


def summarize(values: dict, report_rows: list[dict] | None = None) -> dict:
    """Counts, percentiles and length classes as a JSON-ready dict (DVC metrics)."""
    n = len(values["cards"])
    summary: dict = {"hairstyles": int(n), "splits": dict(sorted(values["_splits"].items()))}
    for key in (*POINT_ATTRS, "cards", "points", "card_points", "length"):
        v = values[key]
        # all percentiles from one partition of the values (each alone would sort again)
        pct = np.percentile(v, PERCENTILES).tolist() if len(v) else [None] * len(PERCENTILES)
        summary[key] = {
            "mean": float(v.mean()) if len(v) else None,
            **{f"p{q}": x for q, x in zip(PERCENTILES, pct, strict=True)},
        }
    lengths = values["length"]
    summary["length_classes"] = {
        name: float(((lengths >= lo) & (lengths < hi)).mean()) if n else 0.0
        for name, lo, hi in LENGTH_CLASSES
    }
    if report_rows is not None:
        status = Counter(r["status"] for r in report_rows)
        reasons = Counter(r["reason"] for r in report_rows if r["reason"])
        summary["report"] = {
            "inputs": len(report_rows),
            **{s.value: status.get(s.value, 0) for s in schemas.Status},
            "reasons": {r.value: reasons.get(r.value, 0) for r in schemas.Reason},
        }
    return summary


def format_table(summary: dict) -> str:
    """A plain-text table of the summary."""
    lines = [f"hairstyles: {summary['hairstyles']}  splits: {summary['splits']}"]
    if "report" in summary:
        rep = summary["report"]
        reasons = ", ".join(f"{k} {v}" for k, v in rep["reasons"].items() if v)
        lines.append(
            f"inputs: {rep['inputs']}  accepted: {rep['accepted']}  rejected: {rep['rejected']}"
            + (f" ({reasons})" if reasons else "")
        )
    head = f"{'statistic':<14}{'mean':>10}" + "".join(f"{'p' + str(q):>10}" for q in PERCENTILES)
    lines += [head, "-" * len(head)]
    names = {"cards": "cards/style", "points": "points/style", "card_points": "points/card"}
    for key in (*POINT_ATTRS, "cards", "points", "card_points", "length"):
        s = summary[key]
        if s["mean"] is None:
            continue
        fmt = "{:>10.4f}" if key in (*POINT_ATTRS, "length") else "{:>10.1f}"
        row = f"{names.get(key, key):<14}" + fmt.format(s["mean"])
        row += "".join(fmt.format(s[f"p{q}"]) for q in PERCENTILES)
        lines.append(row)
    lc = summary["length_classes"]
    lines.append(
        "hair length: "
        + ", ".join(f"{name} {100 * lc[name]:.1f}%" for name, *_ in LENGTH_CLASSES)
        + "  (short < 0.25 <= medium <= 0.40 < long)"
    )
    return "\n".join(lines)


def write_plots(values: dict, plot_dir: str | Path) -> list[Path]:
    """A PNG of histograms like the paper's figure, plus one CSV per histogram for DVC."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir = Path(plot_dir)
    plot_dir.mkdir(parents=True, exist_ok=True)
    panels = [
        ("x", "x"),
        ("y", "y"),
        ("z", "z"),
        ("width", "width"),
        ("thickness", "thickness"),
        ("cards", "cards per hairstyle"),
        ("card_points", "points per card"),
        ("points", "points per hairstyle"),
        ("length", "hair length (longest card)"),
    ]
    fig, axes = plt.subplots(3, 3, figsize=(12, 9))
    written = []
    for ax, (key, title) in zip(axes.ravel(), panels, strict=True):
        v = values[key]
        counts, edges = np.histogram(v, bins=HIST_BINS) if len(v) else (np.zeros(0), np.zeros(1))
        ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="#4c72b0")
        ax.set_title(title)
        if key == "length":
            for _, lo, _hi in LENGTH_CLASSES[1:]:
                ax.axvline(lo, color="k", linestyle="--", linewidth=0.8)
        path = plot_dir / f"hist_{key}.csv"
        tmp = atomic_path(path)
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["bin", "count"])
            for center, c in zip((edges[:-1] + edges[1:]) / 2, counts, strict=True):
                w.writerow([f"{center:.6g}", int(c)])
        tmp.replace(path)
        written.append(path)
    fig.suptitle(f"AnimeHair shard statistics ({len(values['cards'])} hairstyles)")
    return [save_figure(fig, plot_dir / "histograms.png", 90), *written]


def compute_stats(
    shard_dir: str | Path, *, report: str | Path | None = None, plot_dir: str | Path | None = None
) -> dict:
    values = collect(shard_dir)
    rows = None
    if report is not None and Path(report).exists():
        rows = schemas.read_table(report, schemas.REPORT_SCHEMA).to_pylist()
    summary = summarize(values, rows)
    if plot_dir is not None:
        write_plots(values, plot_dir)
    return summary
