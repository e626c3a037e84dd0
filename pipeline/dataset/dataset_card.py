"""DATASET.md: the card of a shards root, in the Hugging Face dataset-card convention.

YAML front matter (``configs`` naming each split's files, ``license``,
``size_categories``, ``task_categories``), then what the dataset holds: counts per split
and per reject reason, the statistics table, every field with its unit and meaning, the
params hash and code version that made it, a license summary, and the attribution list
of every source whose terms require credit.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from importlib import metadata
from pathlib import Path

import yaml

import schemas
from pipeline.dataset.statistics import collect, format_table, summarize
from pipeline.formats.provenance import TERMS_HEADER, terms_summary
from pipeline.run.io import atomic_path
from pipeline.run.layout import split_pattern

CARD_FILE = "DATASET.md"
#: split names of the shards -> those of a Hugging Face dataset
HF_SPLITS = {"train": "train", "val": "validation", "test": "test"}
#: license names the VRM meta uses -> Hugging Face license identifiers
HF_LICENSES = {
    "CC0": "cc0-1.0",
    "CC_BY": "cc-by-4.0",
    "CC_BY_NC": "cc-by-nc-4.0",
    "CC_BY_SA": "cc-by-sa-4.0",
    "CC_BY_NC_SA": "cc-by-nc-sa-4.0",
    "CC_BY_ND": "cc-by-nd-4.0",
    "CC_BY_NC_ND": "cc-by-nc-nd-4.0",
}
#: the project's code whose hash names the code version
CODE_DIRS = ("schemas", "pipeline", "stages")


def size_category(n: int) -> str:
    for bound, label in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K")):
        if n < bound:
            return label
    return "100K<n<1M"


def code_version() -> str:
    """The package version and a hash of the data path's source files."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for folder in CODE_DIRS:
        for path in sorted((root / folder).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode() + path.read_bytes())
    try:
        version = metadata.version("animehair")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return f"animehair {version}, code {digest.hexdigest()[:12]}"


def _front_matter(accepted: list[dict], split_counts: Counter) -> str:
    licenses = {r["license"] for r in accepted}
    license_id = HF_LICENSES.get(next(iter(licenses))) if len(licenses) == 1 else None
    front = {
        "pretty_name": "AnimeHair hairstyles (CHARM control points)",
        "license": license_id or "other",
        "size_categories": [size_category(len(accepted))],
        "task_categories": ["other"],
        "tags": ["3d", "anime", "hair", "vroid", "point-cloud"],
        "configs": [
            {
                "config_name": "default",
                "data_files": [
                    {"split": HF_SPLITS[s], "path": split_pattern(s)}
                    for s in HF_SPLITS
                    if split_counts.get(s)
                ],
            }
        ],
    }
    if license_id is None:
        front["license_name"] = "per-hairstyle terms (see the license summary)"
    return "---\n" + yaml.safe_dump(front, sort_keys=False) + "---\n"


def _table(header: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join("" if v is None else str(v) for v in r) + " |" for r in rows]
    return out


def render_card(root: Path, report: list[dict], metrics: dict, params_hash: str) -> str:
    accepted = [r for r in report if r["status"] == schemas.Status.ACCEPTED]
    splits = Counter({k: v for k, v in metrics["shards"].items() if k in HF_SPLITS})
    lines = [_front_matter(accepted, splits), "# AnimeHair hairstyles", ""]
    lines += [
        "Anime hairstyles as sequences of control points (x, y, z, width, thickness), one row "
        "per hairstyle, rebuilt from VRoid-made characters by the AnimeHair pipeline (a "
        "CHARM-style dataset, TOG 2025).",
        "",
        "## Contents",
        "",
        f"{metrics['inputs']} input files: {metrics['accepted']} accepted, "
        f"{metrics['rejected']} rejected.",
        "",
        *_table(
            ["split", "hairstyles", "files"],
            [[s, splits.get(s, 0), f"`{split_pattern(s)}`"] for s in HF_SPLITS],
        ),
        "",
        *_table(
            ["reject reason", "files"],
            [[r, n] for r, n in metrics["reasons"].items() if n],
        ),
        "",
        "## Statistics",
        "",
        "```",
        format_table(summarize(collect(root), report)),
        "```",
        "",
        "## Fields",
        "",
        *_table(
            ["field", "type", "unit", "meaning"],
            [
                [f"`{f.name}`", f"`{f.type}`", *schemas.HAIRSTYLE_FIELD_DOCS[f.name]]
                for f in schemas.HAIRSTYLE_SCHEMA
            ],
        ),
        "",
        "## How it was made",
        "",
        f"- params hash `{params_hash}` (the data sections of `params.yaml`)",
        f"- code: {code_version()}; schema version {schemas.SCHEMA_VERSION}",
        "- `report.parquet` beside this card has one row per input file, with the reason and "
        "the stage of every rejection and the terms of every file.",
        "",
        "## Licenses",
        "",
        "The terms of each source, as its VRM meta states them (one row per combination, "
        "accepted hairstyles only); `unknown` where the file does not say.",
        "",
    ]
    lines += _table(TERMS_HEADER, terms_summary(accepted))
    credited = sorted((r for r in accepted if r["credit_required"]), key=lambda r: r["source"])
    lines += ["", "## Attribution", ""]
    if credited:
        lines += [
            f"- {r['title'] or r['source']} by {r['authors'] or 'unknown authors'}, "
            f"{r['license'] or 'unknown license'}"
            + (f" ({r['license_url']})" if r["license_url"] else "")
            + f"; `{r['source']}`"
            for r in credited
        ]
    else:
        lines.append("No source's terms require credit.")
    return "\n".join(lines) + "\n"


def write_card(root: str | Path, report: list[dict], metrics: dict, params_hash: str) -> Path:
    root = Path(root)
    path = root / CARD_FILE
    tmp = atomic_path(path)
    tmp.write_text(render_card(root, report, metrics, params_hash))
    tmp.replace(path)
    return path
