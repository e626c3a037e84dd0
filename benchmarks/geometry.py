"""Geometry speed: hairstyles per second per core for merge -> parameterize.

    python -m benchmarks.geometry [--n 60]

Runs in one process (one core) on generated clean characters, with the time split per
step, then on the real VRoid files. The in-run baseline is pymeshlab's
``meshing_merge_close_vertices`` on the same meshes (the merge the paper's tooling
uses), reported as a ratio against our sort-and-sweep merge.
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import REAL_VROID, Timer, corpus, parser
from pipeline.build import chain
from pipeline.io import input_files
from pipeline.params import Params, default_params
from pipeline.records import Rejected
from stages.extract import extract_file
from stages.merge import merge_vertices_pymeshlab


def run(meshes, p: Params) -> dict[str, float]:
    """Seconds spent in each stage after extract, over all meshes."""
    specs = chain()[1:]
    timers = {s.name: Timer() for s in specs}
    for record in meshes:
        for spec in specs:
            with timers[spec.name]:
                record = spec.fn(record, getattr(p, spec.name))
            if isinstance(record, Rejected):
                break
    return {k: t.total for k, t in timers.items()}


def report(label: str, meshes, p: Params) -> None:
    times = run(meshes, p)
    total = sum(times.values())
    n = len(meshes)
    tris = np.mean([len(m.faces) for m in meshes])
    print(f"\n{label}: {n} hairstyles, {tris:.0f} triangles each on average")
    for k, v in times.items():
        print(f"  {k:<13}{1000 * v / n:8.2f} ms  {100 * v / total:5.1f}%")
    print(
        f"  {'total':<13}{1000 * total / n:8.2f} ms  -> {n / total:.1f} hairstyles/s/core (target 30)"
    )
    base = Timer()
    with base:
        for m in meshes:
            merge_vertices_pymeshlab(m.vertices, m.faces, tolerance=p.merge.tolerance)
    print(
        f"  merge: ours {1000 * times['merge'] / n:.2f} ms vs pymeshlab {1000 * base.total / n:.2f} ms"
        f"  ({base.total / times['merge']:.1f}x)"
    )


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=60)
    args = ap.parse_args()
    p = default_params()
    root = corpus(args.n, clean=True)
    meshes = [
        m for f in input_files(root) if hasattr(m := extract_file(root / f, f, p.extract), "faces")
    ]
    report("generated", meshes, p)
    if REAL_VROID.exists():
        real = [extract_file(REAL_VROID / f, f, p.extract) for f in input_files(REAL_VROID)]
        report("real VRoid files (../shared/real-vroid)", real, p)
        print("  (paper's released preprocessing: 1 to 4.6 s per real hairstyle on this machine)")


if __name__ == "__main__":
    main()
