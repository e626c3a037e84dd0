"""The embedded corpus: seeded VRoid-style characters with ground truth (docs/architecture.md).

Each character is a ``.vrm`` (GLB with VRM 1.0 ``VRMC_vrm`` or VRM 0.x ``VRM``) holding a
body mesh, a ``HairBack`` scalp cap and a ``Hair001`` node whose primitives are the
hair cards, plus ``<name>.truth.json`` with what a correct pipeline must find.

- :mod:`.design`: the skeleton and the cards as control points;
- :mod:`.defects`: the character kinds and how each breaks its cards;
- :mod:`.tubes`: control points -> tube meshes with UV seams;
- :mod:`.vrm`: the VRM/GLB file;
- :mod:`.truth`: the expected outcome.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.run.errors import stage_entry
from pipeline.run.executor import map_tasks
from pipeline.run.params import ExecutionParams, GatesParams, Params, SynthesizeParams, load_params
from schemas import Reason, Status
from stages.synthesize.defects import KINDS, Kind, apply_defects, break_topology
from stages.synthesize.design import (
    BODY_HEIGHT,
    HEAD_CENTER,
    HEAD_RADIUS,
    SKELETON,
    CardDesign,
    Character,
)
from stages.synthesize.strands import Look
from stages.synthesize.styles import BANGS, STYLES, design_style
from stages.synthesize.terms import draw_terms
from stages.synthesize.truth import PAPER_GATES, expected, guard_triangles
from stages.synthesize.tubes import build_hair, uv_seam
from stages.synthesize.vrm import (
    GENERATOR,
    HAIR_MATERIALS,
    body_mesh,
    retexture,
    rot_y180,
    scalp_cap,
    write_vrm,
)

__all__ = ["KINDS", "Kind", "corpus_plan", "synthesize", "synthesize_character"]

log = logging.getLogger(__name__)

#: characters per synthesis task
SYNTH_CHUNK = 16

#: kinds rejected for what the file is, not for its cards: their expected reason
FILE_LEVEL = {
    Kind.TRUNCATED: Reason.UNREADABLE,
    Kind.RANDOM_BYTES: Reason.UNREADABLE,
    Kind.NO_HAIR: Reason.NO_HAIR,
    Kind.NAN: Reason.INVALID_GEOMETRY,
}


def draw_style(rng, p: SynthesizeParams) -> tuple[str, str]:
    """A style by the params' mix and a bang variant by their shares."""
    weights = np.array([getattr(p, f"style_{s}") for s in STYLES], dtype=np.float64)
    if weights.sum() <= 0:
        raise ValueError("synthesize: every style_* weight is 0")
    style = STYLES[int(rng.choice(len(STYLES), p=weights / weights.sum()))]
    u, bangs = rng.random(), "straight"
    for variant in BANGS:
        share = getattr(p, f"bangs_{variant}")
        if u < share:
            bangs = variant
            break
        u -= share
    return style, bangs


def design_hairstyle(
    rng, scale: float, p: SynthesizeParams, *, style: str, bangs: str
) -> list[CardDesign]:
    """The cards of a hairstyle of ``style`` (:mod:`.styles`) with the grammar's scales of
    ``p``, some bundled at a shared tip."""
    look = Look(
        spacing=rng.uniform(0.008, 0.012) * scale * p.spacing_scale,
        width=rng.uniform(0.02, 0.034) * scale * p.width_scale,
        thickness=rng.uniform(0.01, 0.018) * scale,
        tri_share=float(rng.uniform(0.0, 0.5)),
        volume=rng.uniform(0.004, 0.02) * scale,
        head=p.head_scale,
        length=p.length_scale,
        curl=p.curl_scale,
        cards=p.cards_scale,
        crown=p.crown_scale,
    )
    designs = design_style(rng, style, bangs, scale, look)
    # bundles: 2-4 cards converging on one shared apex tip
    for b in range(int(rng.integers(1, 5))):
        base = designs[int(rng.integers(len(designs)))]
        if base.bundle >= 0 or len(base.points) < 12:
            continue
        base.width[-1] = base.thickness[-1] = 0.0
        base.bundle = b
        n = len(base.points)
        tau = base.points[-1] - base.points[0]
        side = np.cross(tau, [0.0, 1.0, 0.0])
        side /= max(np.linalg.norm(side), 1e-9)
        fade = (1.0 - np.linspace(0.0, 1.0, n))[:, None]
        for m in range(int(rng.integers(1, 4))):
            delta = (m + 1) * rng.uniform(0.012, 0.02) * scale * (1 if m % 2 else -1)
            pts = base.points + fade * side * delta
            designs.append(
                CardDesign(pts, base.width.copy(), base.thickness.copy(), k=base.k, bundle=b)
            )
    return designs


def design_character(rng, index: int, kind: Kind, p: SynthesizeParams) -> Character:
    height = float(rng.uniform(1.45, 1.75))
    scale = height / BODY_HEIGHT
    char = Character(name=f"vroid_{index:05d}", kind=kind, height=height)
    char.vrm0 = bool(rng.random() < p.share_vrm0)
    char.skinned = bool(rng.random() < p.share_skinned)
    if kind == Kind.NO_HAIR:
        return char
    char.style, bangs = draw_style(rng, p)
    char.cards = design_hairstyle(rng, scale, p, style=char.style, bangs=bangs)
    if kind == Kind.TOO_MANY_POINTS:
        while len(char.cards) < 145:  # enough cards, long enough, for > 6000 points in all
            char.cards += design_hairstyle(rng, scale, p, style=char.style, bangs=bangs)
        for d in char.cards:
            if len(d.points) < 45:
                n = 45
                s = np.linspace(0, 1, n)
                src = np.linspace(0, 1, len(d.points))
                d.points = np.stack([np.interp(s, src, d.points[:, i]) for i in range(3)], 1)
                d.width = np.interp(s, src, d.width)
                d.thickness = np.interp(s, src, d.thickness)
    else:  # keep clean characters inside the point budget, as curated data is
        while sum(len(d.points) for d in char.cards) > 5500:
            char.cards.pop(int(np.argmax([len(d.points) for d in char.cards])))
    apply_defects(rng, char.cards, kind, scale)
    return char


def synthesize_character(
    index: int, kind: Kind, p: SynthesizeParams, gates: GatesParams = PAPER_GATES
) -> tuple[bytes, dict]:
    """One character file and its truth."""
    rng = np.random.default_rng([p.seed, index])
    char = design_character(rng, index, kind, p)
    scale = char.height / BODY_HEIGHT
    body = body_mesh(scale)
    cap = scalp_cap(scale)
    texture = b"\x89PNG\r\n\x1a\n" + rng.bytes(256)
    hair_parts = []
    hair = None
    if char.cards:
        joints = np.array([pos for *_, pos in SKELETON]) * scale
        guard_triangles(char.cards, np.concatenate([body[0], cap[0], joints]))
        center0 = np.array([0.0, 0.8 * scale, 0.0])
        hair = break_topology(char.cards, build_hair(char.cards, center0))
        verts, faces, uv = uv_seam(hair)
        n_mat = int(rng.integers(1, 4))
        mat_of_card = rng.integers(0, n_mat, size=len(char.cards))
        face_mat = mat_of_card[hair.face_card]
        for m in range(n_mat):
            f = faces[face_mat == m]
            if len(f) == 0:
                continue
            used, inverse = np.unique(f, return_inverse=True)
            prim_v = verts[used].copy()
            if kind == Kind.NAN and m == 0:
                prim_v[len(prim_v) // 2] = np.nan
            hair_parts.append((HAIR_MATERIALS[m], (prim_v, inverse.reshape(-1, 3), uv[used])))
    meta, terms = draw_terms(p.seed, index, vrm0=char.vrm0, title=char.name)
    data, facts = write_vrm(char, hair_parts, body, cap, texture, meta)
    pts = facts["world_points"]
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(0), pts.max(0)
    center = (lo + hi) / 2
    nscale = 1.0 / float((hi - lo).max())
    canonical_center = rot_y180(center) if char.vrm0 else center  # the frame facing +z
    truth: dict = {
        "file": f"{char.name}.vrm",
        "kind": kind,
        "style": char.style,
        "vrm_version": "0.x" if char.vrm0 else "1.0",
        "terms": {**terms, "generator": GENERATOR},
        "skinned": char.skinned,
        "norm_center": canonical_center.tolist(),
        "norm_scale": nscale,
        "head_center": ((HEAD_CENTER * scale - canonical_center) * nscale).tolist(),
        "head_radius": HEAD_RADIUS * scale * nscale,
    }
    if kind == Kind.TRUNCATED:
        data = data[: len(data) * 3 // 5]
    elif kind == Kind.RANDOM_BYTES:
        data = rng.bytes(4096)
    if kind in FILE_LEVEL:
        truth.update(status=Status.REJECTED, reason=FILE_LEVEL[kind], cards=[])
    else:
        truth.update(expected(char, char.cards, hair, center, nscale, gates))
    truth["n_hair_triangles"] = int(len(hair.faces)) if hair is not None else 0
    return data, truth


def corpus_plan(p: SynthesizeParams) -> list[Kind]:
    """Kind of each character: ``round(share * n)`` of each defect kind, the rest clean,
    in an order shuffled by the seed."""
    counts = {k: int(np.floor(getattr(p, f"share_{k}") * p.n + 0.5)) for k in KINDS}
    while sum(counts.values()) > p.n:  # shares summing past 1: trim the largest
        counts[max(counts, key=counts.get)] -= 1
    kinds = [k for k in KINDS for _ in range(counts[k])]
    kinds += [Kind.CLEAN] * (p.n - len(kinds))
    order = np.random.default_rng([p.seed, 2**31 - 1]).permutation(p.n)
    return [kinds[i] for i in order]


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


@dataclass(frozen=True)
class _Chunk:
    out: str
    indices: tuple[int, ...]
    kinds: tuple[Kind, ...]
    params: SynthesizeParams
    gates: GatesParams


#: the fields of a truth that :func:`synthesize` returns; the whole truth stays on disk, as
#: a corpus's truths together outgrow memory (about 0.26 MB of JSON a character)
SUMMARY = ("file", "kind", "style", "status", "reason", "sha256")


def _write(out: Path, index: int, data: bytes, truth: dict) -> dict:
    """Write one character and its truth; returns the truth's :data:`SUMMARY`."""
    truth["sha256"] = hashlib.sha256(data).hexdigest()
    name = f"vroid_{index:05d}"
    _atomic_write(out / f"{name}.vrm", data)
    _atomic_write(out / f"{name}.truth.json", json.dumps(truth, sort_keys=True).encode())
    return {k: truth.get(k) for k in SUMMARY}


def _synthesize_chunk(task: _Chunk) -> list[dict]:
    """Write the characters of some indices (duplicates are left to :func:`synthesize`)."""
    out = Path(task.out)
    return [
        _write(out, i, *synthesize_character(i, kind, task.params, task.gates))
        for i, kind in zip(task.indices, task.kinds, strict=True)
    ]


def _duplicate(out: Path, index: int, src: str, seed: int) -> dict:
    """Copy the accepted character ``src``, re-textured, as the duplicate ``index``."""
    data = retexture((out / src).read_bytes(), seed=(seed, index))
    truth = json.loads((out / src).with_suffix(".truth.json").read_text())
    truth.pop("sha256")
    truth.update(
        file=f"vroid_{index:05d}.vrm",
        kind=Kind.DUPLICATE,
        status=Status.REJECTED,
        reason=Reason.DUPLICATE,
        duplicate_of=src,
    )
    return _write(out, index, data, truth)


def synthesize(
    out: str | Path,
    p: SynthesizeParams,
    gates: GatesParams = PAPER_GATES,
    *,
    execution: ExecutionParams | None = None,
) -> list[dict]:
    """Write the corpus to ``out``; returns each character's :data:`SUMMARY`, in order.

    The truth's expected status is the one under ``gates`` (the default thresholds, not
    whatever params.yaml says, so that the corpus does not change with the gates). The
    characters are independent and made in parallel under ``execution``; each duplicate
    then copies an accepted character made before it, in index order, so the bytes are
    those of a sequential run. Memory is a few hundred bytes a character: truths are read
    back from disk where a duplicate needs one.
    """
    out = Path(out).resolve()  # the chunks may run on other machines' workers
    out.mkdir(parents=True, exist_ok=True)
    plan = corpus_plan(p)
    execution = execution or ExecutionParams(scheduler=None, workers=-1, memory_limit="0")
    own = [i for i, k in enumerate(plan) if k != Kind.DUPLICATE]
    tasks = [
        _Chunk(str(out), tuple(c), tuple(plan[i] for i in c), p, gates)
        for c in (own[j : j + SYNTH_CHUNK] for j in range(0, len(own), SYNTH_CHUNK))
    ]
    made = {
        t["file"]: t
        for part in map_tasks(_synthesize_chunk, tasks, execution=execution, desc="synthesize")
        for t in part
    }
    rows, originals = [], []
    for i, kind in enumerate(plan):
        if kind != Kind.DUPLICATE:
            row = made.pop(f"vroid_{i:05d}.vrm")
        elif originals:
            # the same hair geometry as an earlier clean character, re-textured
            src = originals[int(np.random.default_rng([p.seed, i]).integers(len(originals)))]
            row = _duplicate(out, i, src, p.seed)
        else:  # no character to copy yet: a clean one of its own
            row = _write(out, i, *synthesize_character(i, Kind.CLEAN, p, gates))
        if (kind != Kind.DUPLICATE or not originals) and row["status"] == Status.ACCEPTED:
            originals.append(row["file"])
        rows.append(row)
    return rows


@stage_entry("synthesize")
def main(params: Params | None = None) -> None:
    params = params or load_params()
    out = Path(params.synthesize.out)
    if Path(params.input.dir).resolve() != out.resolve():
        # real data configured: nothing to synthesize
        out.mkdir(parents=True, exist_ok=True)
        (out / "SKIPPED").write_text(f"input.dir is {params.input.dir}; no corpus synthesized\n")
        return
    synthesize(out, params.synthesize, execution=params.execution)
