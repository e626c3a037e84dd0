"""Per-hairstyle cost of the data path, extract through parameterize, on one core.

    python -m benchmarks.geometry [--n 60] [--runs 5]

The real VRoid files (../shared/real-vroid, every valid card kept) and clean generated
characters (about 22K triangles each), in one process: milliseconds per hairstyle per
stage, the median of ``--runs`` runs. The in-run baselines are pymeshlab's and trimesh's
merge (close vertices) and split (connected components) on the same meshes, as ratios
against ours. The anchor is the official CHARM preprocessing (hair_utils/mesh2tmp.py),
measured on this kind of machine at 0.6-1.3 s per real hair-only file (0.85 s on
average over the four real files, side by side with this project): the ratio it gives
is printed too.

A machine check (a fixed numpy / scipy
workload, ``benchmarks.common.machine_check``) is timed before and after: this kind of
machine's speed swings between minutes, and the check says how fast it was.
"""

from __future__ import annotations

import resource
import statistics
import time

import numpy as np

from animehair.build import chain
from benchmarks.common import REAL_VROID, corpus, parser, print_machine_check
from pipeline.dataset.records import Rejected
from pipeline.run.io import input_files
from pipeline.run.params import Params, default_params
from pipeline.run.runner import SourceFile

#: the official preprocessing, seconds per real hair-only file (measured beside this project on this machine kind)
OFFICIAL_S = 0.85


def run_once(files, p: Params) -> dict[str, float]:
    """Seconds in each stage over all files (one pass)."""
    specs = chain()
    times = dict.fromkeys((s.name for s in specs), 0.0)
    for path in files:
        record = SourceFile(path, path.name)
        for spec in specs:
            t0 = time.perf_counter()
            record = spec.fn(record, spec.params_of(p))
            times[spec.name] += time.perf_counter() - t0
            if isinstance(record, Rejected):
                break
    return times


def _counted_pass(files, p: Params) -> tuple[dict[str, float], int, float]:
    """One :func:`run_once` pass, with the page faults and kernel seconds it cost."""
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    times = run_once(files, p)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return times, r1.ru_minflt - r0.ru_minflt, r1.ru_stime - r0.ru_stime


def table(label: str, files, p: Params, runs: int) -> float:
    passes = [_counted_pass(files, p) for _ in range(runs + 1)][1:]  # the first warms caches
    n = len(files)
    times = [t for t, _, _ in passes]
    med = {k: statistics.median(r[k] for r in times) for k in times[0]}
    total = statistics.median(sum(r.values()) for r in times)
    print(f"\n{label}: {n} files, median of {runs} runs, ms per hairstyle on one core")
    for k, v in med.items():
        print(f"  {k:<13}{1000 * v / n:8.2f} ms  {100 * v / total:5.1f}%")
    print(f"  {'total':<13}{1000 * total / n:8.2f} ms  -> {n / total:.0f} hairstyles/s/core")
    # counts that do not swing with the machine's speed from one minute to the next
    faults = statistics.median(f for _, f, _ in passes) / n
    kernel = statistics.median(k for _, _, k in passes) / n
    print(f"  page faults {faults:.0f} per hairstyle, kernel time {1000 * kernel:.2f} ms")
    return total / n


def baselines(files, p: Params) -> None:
    """pymeshlab's and trimesh's merge and split on the meshes of these files."""
    import trimesh

    specs = chain(upto="merge")
    raw = [specs[0].fn(SourceFile(f, f.name), specs[0].params_of(p)) for f in files]
    meshes = [m for m in raw if not isinstance(m, Rejected)]
    merged = [specs[1].fn(m, p.merge) for m in meshes]
    split = chain(upto="split")[-1]

    def timed(fn) -> float:
        t0 = time.perf_counter()
        for m in meshes:
            fn(m)
        return (time.perf_counter() - t0) / len(meshes)

    ours_merge = timed(lambda m: specs[1].fn(m, p.merge))
    pml_merge = timed(lambda m: merge_vertices_pymeshlab(m.vertices, m.faces, tolerance=1e-6))
    tri_merge = timed(
        lambda m: trimesh.Trimesh(m.vertices, m.faces, process=False).merge_vertices(
            digits_vertex=6
        )
    )
    t0 = time.perf_counter()
    for m in merged:
        split.fn(m, p.split)
    ours_split = (time.perf_counter() - t0) / len(merged)
    t0 = time.perf_counter()
    for m in merged:
        trimesh.Trimesh(m.vertices, m.faces, process=False).split(only_watertight=False)
    tri_split = (time.perf_counter() - t0) / len(merged)
    t0 = time.perf_counter()
    for m in merged:
        _pymeshlab_split(m.vertices, m.faces)
    pml_split = (time.perf_counter() - t0) / len(merged)
    print(
        f"  merge: ours {1000 * ours_merge:.2f} ms; pymeshlab {1000 * pml_merge:.2f} ms "
        f"({pml_merge / ours_merge:.1f}x ours); trimesh {1000 * tri_merge:.2f} ms "
        f"({tri_merge / ours_merge:.1f}x)"
    )
    print(
        f"  split: ours {1000 * ours_split:.2f} ms; pymeshlab {1000 * pml_split:.2f} ms "
        f"({pml_split / ours_split:.1f}x ours); trimesh {1000 * tri_split:.2f} ms "
        f"({tri_split / ours_split:.1f}x)"
    )


def merge_vertices_pymeshlab(
    vertices: np.ndarray, faces: np.ndarray, *, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """pymeshlab's weld of close vertices and face clean-up (a baseline and a cross-check)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    ms.meshing_merge_close_vertices(threshold=pymeshlab.PureValue(tolerance))
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def _pymeshlab_split(vertices: np.ndarray, faces: np.ndarray) -> int:
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces.astype(np.int32)))
    ms.generate_splitting_by_connected_components(delete_source_mesh=True)
    return ms.mesh_number()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    root = corpus(args.n, clean=True)  # made (or found cached) before the clock
    print_machine_check("before")
    p = default_params()
    real = [REAL_VROID / f for f in input_files(REAL_VROID)] if REAL_VROID.exists() else []
    every_card = p.replace(gates={"min_recall": 0.0})  # the recall gate would stop 3 of 4
    if real:
        per = table("real VRoid files (../shared/real-vroid)", real, every_card, args.runs)
        baselines(real, every_card)
        print(
            f"  the official preprocessing: {OFFICIAL_S:.2f} s per real file -> "
            f"{OFFICIAL_S / per:.0f}x faster here (target: <= 10 ms, about 85x)"
        )
    files = [root / f for f in input_files(root)]
    table("generated characters (about 22K triangles)", files, p, args.runs)
    baselines(files[:20], p)
    print_machine_check("after")


if __name__ == "__main__":
    main()
