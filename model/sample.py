"""Constrained autoregressive sampling (paper section 3.4.2 and supplementary A).

Batched, KV-cached, one token per step for every sequence of the batch. The rules,
each switchable:
- a card ends when the MOS head fires;
- from a card's 6th point, a point farther than 0.03 from the cubic-spline
  extrapolation of the card so far becomes an MOS instead;
- EOS is honoured only once more than 10 cards exist;
- root verification: a card's first point farther than 0.03 from the input cloud is
  replaced by the first of the 10 most probable xyz combinations within 0.03 (else the
  nearest of them);
- length normalization: a card stops at 100 points; a card of more than 80 points is
  resampled to 80 by a cubic spline (in the output; the model's context keeps the
  points it generated, so that all sequences of a batch stay in step).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from model.network import HairTransformer
from model.tokenizer import EOS, MOS, POINT, decode_points

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SampleConfig:
    temperature: float = 1.0
    top_k: int = 0
    seed: int = 0
    use_cache: bool = True
    max_tokens: int = 8192
    mos: bool = True
    spline_stop: bool = True
    spline_threshold: float = 0.03
    spline_from_point: int = 6
    #: points of the card fitted by the extrapolating spline
    spline_window: int = 8
    eos_after_cards: int = 10
    root_check: bool = True
    root_threshold: float = 0.03
    root_candidates: int = 10
    length_norm: bool = True
    resample_over: int = 80
    resample_to: int = 80
    hard_stop: int = 100


@dataclass
class Generated:
    """One generated hairstyle: decoded control points per card."""

    points: np.ndarray  # (p, 3)
    width: np.ndarray  # (p,)
    thickness: np.ndarray  # (p,)
    card_length: np.ndarray  # (c,)
    n_tokens: int
    events: dict


_EXTRAP_WEIGHTS: dict[int, np.ndarray] = {}


def extrapolation_weights(m: int) -> np.ndarray:
    """Weights w with ``w @ last_m_points`` = the natural cubic spline through them
    (parameter = index) evaluated one step past the end. The spline is linear in the data,
    so its extrapolation is this fixed vector for each m."""
    if m not in _EXTRAP_WEIGHTS:
        t = np.arange(m, dtype=np.float64)
        _EXTRAP_WEIGHTS[m] = CubicSpline(t, np.eye(m), bc_type="natural")(float(m))
    return _EXTRAP_WEIGHTS[m]


def resample_card(values: np.ndarray, n: int) -> np.ndarray:
    """(k, d) values along a card -> (n, d) by a cubic spline over arc-length-free index."""
    t = np.linspace(0.0, 1.0, len(values))
    return CubicSpline(t, values, bc_type="natural")(np.linspace(0.0, 1.0, n))


def _pick(logits: torch.Tensor, cfg: SampleConfig, gen: torch.Generator) -> torch.Tensor:
    """Sample (or argmax at temperature 0) one index per row of (B, V) logits."""
    if cfg.temperature <= 0:
        return logits.argmax(dim=-1)
    logits = logits / cfg.temperature
    if cfg.top_k:
        kth = logits.topk(min(cfg.top_k, logits.shape[-1]), dim=-1).values[:, -1:]
        logits = logits.masked_fill(logits < kth, float("-inf"))
    return torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=gen).squeeze(-1)


def _top_combinations(logp: list[torch.Tensor], k: int) -> np.ndarray:
    """The k most probable (x, y, z) level combinations of one row: (k, 3)."""
    tops = [lp.topk(k) for lp in logp]  # each: values (k,), indices (k,)
    vx, vy, vz = (t.values.cpu().numpy() for t in tops)
    score = vx[:, None, None] + vy[None, :, None] + vz[None, None, :]
    best = np.argsort(score.ravel(), kind="stable")[::-1][:k]
    ix, iy, iz = np.unravel_index(best, score.shape)
    idx = [t.indices.cpu().numpy() for t in tops]
    return np.stack([idx[0][ix], idx[1][iy], idx[2][iz]], axis=1)


@torch.inference_mode()
def generate(
    model: HairTransformer,
    clouds: torch.Tensor,
    cfg: SampleConfig = SampleConfig(),
    *,
    input_points: list[np.ndarray] | None = None,
) -> list[Generated]:
    """Generate one hairstyle per condition cloud.

    Parameters
    ----------
    clouds : (B, N, 6) float tensor, points and normals fed to the encoder
    input_points : per sample (n, 3) arrays for root verification (default: the clouds)
    """
    model.eval()
    tok = model.cfg.tokenizer
    device = clouds.device
    b = clouds.shape[0]
    gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
    pts_in = input_points or [c[:, :3].float().cpu().numpy() for c in clouds]
    trees = [cKDTree(p) for p in pts_in]
    f, state = model.start(clouds, use_cache=cfg.use_cache, capacity=cfg.max_tokens)
    cards: list[list[list[np.ndarray]]] = [[] for _ in range(b)]  # per sample, per card: levels
    current: list[list[np.ndarray]] = [[] for _ in range(b)]
    done = np.zeros(b, dtype=bool)
    events = [
        {"mos": 0, "spline_stop": 0, "root_fixed": 0, "hard_stop": 0, "eos_ignored": 0}
        for _ in range(b)
    ]
    n_tokens = np.ones(b, dtype=np.int64)  # SOS
    for _ in range(cfg.max_tokens - 1):
        if done.all():
            break
        mos_p = torch.sigmoid(model.mos_head(f).squeeze(-1).float()).cpu().numpy()
        eos_p = torch.sigmoid(model.eos_head(f).squeeze(-1).float()).cpu().numpy()
        px, py, pz = model.position_logits(f)
        xyz = torch.stack([_pick(lg.float(), cfg, gen) for lg in (px, py, pz)], dim=1)  # (B, 3)
        logp = [torch.log_softmax(lg.float(), dim=-1) for lg in (px, py, pz)]
        kind = np.full(b, POINT, dtype=np.int64)
        # rules that decide the token kind before the point is finished
        for i in range(b):
            if done[i]:
                kind[i] = EOS
                continue
            n_cards = len(cards[i]) + (1 if current[i] else 0)
            if eos_p[i] > 0.5 and current[i]:
                if n_cards > cfg.eos_after_cards:
                    kind[i] = EOS
                    continue
                events[i]["eos_ignored"] += 1
            if cfg.mos and mos_p[i] > 0.5 and current[i]:
                kind[i] = MOS
                events[i]["mos"] += 1
            elif cfg.length_norm and len(current[i]) >= cfg.hard_stop:
                kind[i] = MOS
                events[i]["hard_stop"] += 1
        xyz_np = xyz.cpu().numpy()
        for i in range(b):
            if kind[i] != POINT:
                continue
            if cfg.root_check and not current[i]:
                xyz_np[i] = _verify_root(
                    xyz_np[i], [lp[i] for lp in logp], trees[i], tok, cfg, events[i]
                )
        xyz = torch.from_numpy(xyz_np).to(device)
        levels = torch.zeros((b, 5), dtype=torch.long, device=device)
        levels[:, :3] = xyz
        wl = model.width_logits(f, levels)
        levels[:, 3] = _pick(wl.float(), cfg, gen)
        tl = model.thickness_logits(f, levels)
        levels[:, 4] = _pick(tl.float(), cfg, gen)
        lv = levels.cpu().numpy()
        for i in range(b):
            if kind[i] != POINT:
                continue
            if cfg.spline_stop and len(current[i]) + 1 >= cfg.spline_from_point:
                hist = decode_points(np.array(current[i][-cfg.spline_window :]), tok)[:, :3]
                pred = extrapolation_weights(len(hist)) @ hist
                here = decode_points(lv[i : i + 1], tok)[0, :3]
                if np.linalg.norm(here - pred) > cfg.spline_threshold:
                    kind[i] = MOS
                    events[i]["spline_stop"] += 1
                    continue
            current[i].append(lv[i])
        # bookkeeping of finished cards and sequences
        for i in range(b):
            if done[i]:
                continue
            n_tokens[i] += 1
            if kind[i] in (MOS, EOS) and current[i]:
                cards[i].append(current[i])
                current[i] = []
            if kind[i] == EOS:
                done[i] = True
        kinds = torch.from_numpy(kind).to(device)
        levels = levels * (kinds == POINT)[:, None]
        f = model.step(state, kinds, levels)
    out = []
    for i in range(b):
        if current[i]:
            cards[i].append(current[i])
        out.append(_decode(cards[i], tok, cfg, int(n_tokens[i]), events[i]))
    return out


def _verify_root(xyz, logp, tree, tok, cfg, events) -> np.ndarray:
    dec = decode_points(np.concatenate([xyz, [0, 0]])[None], tok)[0, :3]
    if tree.query(dec)[0] <= cfg.root_threshold:
        return xyz
    cands = _top_combinations(logp, cfg.root_candidates)
    full = np.concatenate([cands, np.zeros((len(cands), 2), dtype=np.int64)], axis=1)
    dist = tree.query(decode_points(full, tok)[:, :3])[0]
    ok = np.nonzero(dist <= cfg.root_threshold)[0]
    events["root_fixed"] += 1
    return cands[ok[0]] if len(ok) else cands[int(dist.argmin())]


def _decode(cards, tok, cfg: SampleConfig, n_tokens: int, events: dict) -> Generated:
    values, lengths = [], []
    for card in cards:
        v = decode_points(np.array(card), tok)
        if cfg.length_norm and len(v) > cfg.resample_over:
            v = resample_card(v, cfg.resample_to)
            v[:, 3:] = np.maximum(v[:, 3:], 0.0)
        values.append(v)
        lengths.append(len(v))
    v = np.concatenate(values) if values else np.zeros((0, 5))
    return Generated(
        v[:, :3], v[:, 3], v[:, 4], np.array(lengths, dtype=np.int64), n_tokens, events
    )


def quantize_int8(model: HairTransformer) -> HairTransformer:
    """Dynamic int8 weights for the linear layers: sampling on a CPU is bound by reading the
    weights once per token, so a quarter of the bytes is about twice the speed."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.ao.quantization.quantize_dynamic(model, {torch.nn.Linear}, dtype=torch.qint8)


def to_hairstyle(g: Generated, *, hairstyle_id: str = "generated", source: str = ""):
    """A :class:`pipeline.records.Hairstyle` of a generated sample (diamond cards)."""
    from pipeline.records import Hairstyle, Identity

    ident = Identity(hairstyle_id, source, "", np.zeros(3), 1.0, "generated")
    c = len(g.card_length)
    return Hairstyle(
        ident,
        g.card_length,
        ["diamond"] * c,
        np.zeros(c, np.int8),
        g.points,
        g.width,
        g.thickness,
        split="generated",
    )


def main(argv: list[str] | None = None) -> int:
    """animehair sample --checkpoint CKPT (--pointcloud F | --shards DIR --id ID) --out OUT.glb"""
    from model import checkpoint
    from pipeline.export import export_mesh, hairstyle_mesh

    ap = argparse.ArgumentParser(prog="animehair sample", description=main.__doc__)
    ap.add_argument("--checkpoint", required=True)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--pointcloud", help=".npy/.npz/.ply of points (+ normals) in normalized units"
    )
    src.add_argument(
        "--shards", help="shards folder; with --id, condition on that hairstyle's cloud"
    )
    ap.add_argument("--id", help="hairstyle id (with --shards)")
    ap.add_argument("--pointclouds", help="point-cloud folder (default: beside the shards)")
    ap.add_argument(
        "--out", required=True, help="mesh file (.glb/.obj/.ply); control points go beside it"
    )
    ap.add_argument("--temperature", type=float, default=SampleConfig.temperature)
    ap.add_argument("--top-k", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-cache", action="store_true")
    ap.add_argument("--int8", action="store_true", help="int8 linear weights (faster on a CPU)")
    ap.add_argument("--max-tokens", type=int, default=SampleConfig.max_tokens)
    args = ap.parse_args(argv)
    model, tcfg, _ = checkpoint.load(args.checkpoint)
    if args.int8:
        model = quantize_int8(model)
    cloud = _load_cloud(args, tcfg.model.condition.n_points)
    scfg = dataclasses.replace(
        SampleConfig(),
        temperature=args.temperature,
        top_k=args.top_k,
        seed=args.seed,
        use_cache=not args.no_cache,
        max_tokens=args.max_tokens,
    )
    g = generate(model, torch.from_numpy(cloud)[None], scfg)[0]
    h = to_hairstyle(g)
    out = Path(args.out)
    export_mesh(hairstyle_mesh(h), out)
    write_control_points(h, out.with_suffix(".parquet"))
    print(  # noqa: T201
        json.dumps(
            {
                "cards": len(g.card_length),
                "points": len(g.points),
                "tokens": g.n_tokens,  # noqa: T201
                "events": g.events,
                "mesh": str(out),
            }
        )
    )
    return 0


def write_control_points(h, path: Path) -> Path:
    """The sample as one HAIRSTYLE_SCHEMA row (same schema as the shards)."""
    from pipeline.io import write_table
    from pipeline.records import hairstyles_to_table

    return write_table(hairstyles_to_table([h]), path)


def _load_cloud(args, n_points: int) -> np.ndarray:
    rng = np.random.default_rng(args.seed)
    if args.pointcloud:
        path = Path(args.pointcloud)
        if path.suffix == ".ply":
            import open3d as o3d

            pcd = o3d.io.read_point_cloud(str(path))
            pts, nrm = np.asarray(pcd.points), np.asarray(pcd.normals)
            if len(nrm) != len(pts):
                pcd.estimate_normals()
                nrm = np.asarray(pcd.normals)
            arr = np.concatenate([pts, nrm], axis=1)
        else:
            data = np.load(path)
            arr = data[data.files[0]] if hasattr(data, "files") else data
            if arr.shape[1] == 3:
                arr = np.concatenate([arr, np.zeros_like(arr)], axis=1)
    else:
        from pipeline.layout import default_clouds
        from pipeline.readers import find_cloud

        clouds = Path(args.pointclouds) if args.pointclouds else default_clouds(Path(args.shards))
        arr = find_cloud(clouds, args.id)
    pick = rng.choice(len(arr), size=min(n_points, len(arr)), replace=False)
    return arr[pick].astype(np.float32)


if __name__ == "__main__":
    raise SystemExit(main())
