"""Round trip mesh -> control points -> mesh: what the representation loses, and its size.

    python -m benchmarks.roundtrip [--n 30]

For every accepted hairstyle (generated corpus, and the real hair_Vita.vrm):
- ring-vertex error: each vertex of the original valid cards to the nearest vertex of
  the rebuilt cards (triangle cards rebuilt as triangles), median and 95th percentile
  per unit shape, in normalized units (the character spans 1);
- surface Chamfer distance: 20,000 surface samples of each, the mean of the two
  directed mean nearest-neighbour distances;
- compactness: control-point tokens (one per point, plus one MOS per card and EOS)
  against the mesh's tokens in a MeshGPT-style serialization (9 per triangle: three
  vertices of three coordinates), and the plain points-per-triangle ratio.
The baseline in the same run is the original mesh against itself resampled with another
seed (the Chamfer floor of the sampling).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from animehair.build import chain, reference_mesh
from benchmarks.common import REAL_VROID, corpus, parser
from pipeline.dataset.export import hairstyle_mesh
from pipeline.dataset.records import Hairstyle
from pipeline.run.io import input_files
from pipeline.run.params import Params, default_params
from pipeline.run.runner import SourceFile, apply_chain

N_SURFACE = 20_000


def chamfer(va, fa, vb, fb, seed: int) -> float:
    a = trimesh.Trimesh(va, fa, process=False)
    b = trimesh.Trimesh(vb, fb, process=False)
    pa, _ = trimesh.sample.sample_surface(a, N_SURFACE, seed=seed)
    pb, _ = trimesh.sample.sample_surface(b, N_SURFACE, seed=seed + 1)
    return 0.5 * (cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean())


def measure(path, p: Params, out: dict) -> None:
    h = apply_chain(SourceFile(path, path.name), chain(), p)
    if not isinstance(h, Hairstyle):
        return
    v0, f0, n_triangles = reference_mesh(path, path.name, p)
    rebuilt = hairstyle_mesh(h, triangles=True)
    used = np.unique(f0)
    dist, idx = cKDTree(rebuilt.vertices).query(v0[used])
    shape = np.array(h.card_shape)[rebuilt.vertex_card[idx]]
    for s in ("diamond", "triangle"):
        out.setdefault(s, []).append(dist[shape == s])
    out.setdefault("chamfer", []).append(chamfer(v0, f0, rebuilt.vertices, rebuilt.faces, seed=0))
    out.setdefault("floor", []).append(chamfer(v0, f0, v0, f0, seed=10))
    tokens = len(h.points) + len(h.card_length) + 1
    out.setdefault("compact", []).append(tokens / (9 * n_triangles))
    out.setdefault("per_tri", []).append(len(h.points) / n_triangles)


def summary(label: str, out: dict) -> None:
    print(f"\n{label}: {len(out.get('chamfer', []))} hairstyles")
    for s in ("diamond", "triangle"):
        d = np.concatenate(out.get(s, [np.zeros(0)]))
        if len(d):
            print(
                f"  ring-vertex error, {s:<8}: median {np.median(d):.2e}  p95 {np.percentile(d, 95):.2e}"
                f"  max {d.max():.2e}  ({len(d)} vertices)"
            )
    ch = np.array(out["chamfer"])
    fl = np.array(out["floor"])
    print(
        f"  surface Chamfer: median {np.median(ch):.2e}  p95 {np.percentile(ch, 95):.2e}"
        f"  (sampling floor {np.median(fl):.2e}; ratio {np.median(ch / fl):.2f})"
    )
    c = np.array(out["compact"])
    print(
        f"  tokens / mesh tokens (9 per triangle): median {100 * np.median(c):.2f}%"
        f"  max {100 * c.max():.2f}%  (paper: < 2%)"
    )
    print(f"  control points / triangles: median {100 * np.median(out['per_tri']):.1f}%")


def render_vita(p: Params, out: str) -> None:
    """Vita as exported (valid cards, merged) beside Vita rebuilt from its control points."""
    from pipeline.dataset.render import render_sheet
    from stages.split import face_components

    path = REAL_VROID / "hair_Vita.vrm"
    h = apply_chain(SourceFile(path, path.name), chain(), p)
    v0, f0, _ = reference_mesh(path, path.name, p)
    comp, _ = face_components(f0, len(v0))
    rebuilt = hairstyle_mesh(h)
    # colour each rebuilt card like the original card it came from (nearest centre)
    n = int(comp.max()) + 1
    centre0 = np.array([v0[np.unique(f0[comp == c])].mean(0) for c in range(n)])
    centre1 = np.array(
        [rebuilt.vertices[rebuilt.vertex_card == c].mean(0) for c in range(len(h.card_length))]
    )
    match = cKDTree(centre0).query(centre1)[1]
    rows = [
        ("hair_Vita.vrm as exported", v0, f0, comp),
        (
            f"rebuilt from {len(h.points)} control points",
            rebuilt.vertices,
            rebuilt.faces,
            match[rebuilt.face_card],
        ),
    ]
    render_sheet(rows, out, views=("front", "side", "back", "top"))
    print(f"wrote {out}")


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--render", help="also write a before/after PNG of hair_Vita.vrm here")
    args = ap.parse_args()
    p = default_params()
    root = corpus(args.n, clean=True)
    out: dict = {}
    for f in input_files(root):
        measure(root / f, p, out)
    summary("generated", out)
    if REAL_VROID.exists():
        real: dict = {}
        measure(REAL_VROID / "hair_Vita.vrm", p, real)
        summary("real hair_Vita.vrm", real)
        if args.render:
            render_vita(p, args.render)
    print("\ntarget: median ring-vertex error < 1e-3 on diamond cards")


if __name__ == "__main__":
    main()
