"""The whole data path at scale: hairstyles/s, peak RSS per worker, bytes per hairstyle.

    python -m benchmarks.build [--n 1000] [--workers 2]

Generates the corpus first (not timed), then runs extract -> shards (+ point clouds)
on a Dask LocalCluster of single-threaded worker processes, and the same build in one
process on the first tenth of the corpus as the in-run baseline.
"""

from __future__ import annotations

import dataclasses
import resource
import shutil
import time

from benchmarks.common import CACHE, corpus, in_process, parser
from pipeline.build import build
from pipeline.executor import dask_client
from pipeline.params import default_params


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _sizes(out) -> dict[str, int]:
    parts = {"shards": out / "shards", "pointclouds": out / "pointclouds"}
    sizes = {k: sum(f.stat().st_size for f in v.glob("*.parquet")) for k, v in parts.items()}
    sizes["report"] = (out / "report.parquet").stat().st_size
    return sizes


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-pointclouds", action="store_true")
    args = ap.parse_args()
    # generated in a child process: this process (and its workers) start small
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        root = pool.submit(corpus, args.n).result()
    params = default_params()
    out = CACHE / f"build-n{args.n}"
    shutil.rmtree(out, ignore_errors=True)
    # the same LocalCluster the stages start (pipeline.executor), kept for the whole build
    with dask_client(dataclasses.replace(params.execution, workers=args.workers)) as client:
        p = dataclasses.replace(
            params,
            execution=dataclasses.replace(params.execution, scheduler=client.scheduler.address),
        )
        t0 = time.perf_counter()
        metrics = build(root, out, p, pointclouds=not args.no_pointclouds)
        wall = time.perf_counter() - t0
        rss = client.run(_peak_rss_mib)
    n_in, n_ok = metrics["inputs"], metrics["accepted"]
    print(f"corpus: {n_in} characters, {n_ok} accepted ({metrics['reasons']})")
    print(
        f"dask, {args.workers} workers: {wall:.1f} s  -> {n_in / wall:.1f} hairstyles/s "
        f"(target 40), {n_ok / wall:.1f} accepted/s"
    )
    print(
        "peak RSS per worker: "
        + ", ".join(f"{v:.0f} MiB" for v in rss.values())
        + " (target < 1024)"
    )
    for k, v in _sizes(out).items():
        print(
            f"  {k:<12}{v / max(n_ok, 1) / 1024:9.1f} KiB per accepted hairstyle ({v / 2**20:.1f} MiB)"
        )
    # baseline: one process on a tenth of the corpus
    from pipeline.io import input_files

    files = input_files(root)[: max(len(input_files(root)) // 10, 1)]
    sub = CACHE / "build-subset"
    shutil.rmtree(sub, ignore_errors=True)
    sub.mkdir(parents=True)
    for f in files:
        (sub / f).symlink_to(root / f)
    t0 = time.perf_counter()
    build(sub, CACHE / "build-baseline", in_process(params), pointclouds=not args.no_pointclouds)
    one = (time.perf_counter() - t0) / len(files)
    print(
        f"baseline, one process: {1 / one:.1f} hairstyles/s ({len(files)} files); "
        f"speed-up with {args.workers} workers: {one * n_in / wall:.2f}x"
    )
    per_h = wall / n_in
    print(
        f"at this rate 37K hairstyles take {37_000 * per_h / 60:.0f} min here; on a 32-core "
        f"Dask cluster about {37_000 * per_h * args.workers / 32 / 60:.0f} min (linear scaling)"
    )


if __name__ == "__main__":
    main()
