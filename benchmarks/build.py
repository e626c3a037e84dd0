"""The whole data path at scale: hairstyles/s on 1 and 2 workers, peak RSS, bytes.

    python -m benchmarks.build [--n 1000] [--real 400] [--workers 2] [--repeat 3]
                               [--no-pointclouds]

Two corpora, each built end to end (extract -> shards, point clouds included) on a Dask
LocalCluster of single-threaded worker processes (the stages' own cluster), first with
one worker, then with ``--workers``:

- ``--n`` generated characters (not timed: cached under .bench/);
- ``--real`` distinct copies of the real hair-only files of ../shared/real-vroid, each
  warped by a different small offset so that none is a duplicate, with the recall gate
  off so that every valid card goes through the whole chain (as benchmarks.geometry).

The rates are steady-state ones: the cluster is started and its workers warmed (their
imports done, as ``animehair build`` does at its cluster's start) before the clock
starts, and that start-up is printed on its own. Each rate is the median of
``--repeat`` builds on that cluster, printed with the slowest and fastest: this kind of
machine's speed has been seen to swing by 1.5x from one minute to the next; the machine
check (``benchmarks.common.machine_check``) before and after says how fast it ran. The official preprocessing's 0.85 s
per hairstyle (measured on this machine kind) is the anchor the rates are set
against.
"""

from __future__ import annotations

import dataclasses
import resource
import shutil
import statistics
import time
from pathlib import Path

from animehair.build import build, warm_worker
from benchmarks.common import CACHE, REAL_VROID, corpus, parser, print_machine_check, real_copies
from pipeline.run.executor import shared_cluster
from pipeline.run.params import Params, default_params

#: seconds per hairstyle of the official CHARM preprocessing on the real files
OFFICIAL_S = 0.85


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _sizes(out: Path) -> dict[str, int]:
    parts = {"shards": out / "shards", "pointclouds": out / "pointclouds"}
    sizes = {k: sum(f.stat().st_size for f in v.glob("*.parquet")) for k, v in parts.items()}
    sizes["report"] = (out / "report.parquet").stat().st_size
    return sizes


def timed_builds(
    root: Path, params: Params, workers: int, pointclouds: bool, tag: str, repeat: int
):
    """(seconds of each build, metrics, peak RSS per worker, out, start-up seconds) of
    ``repeat`` builds on one fresh cluster, started (and its workers warmed, as ``build``
    does) before the clock."""
    from dask.distributed import Client

    out = CACHE / f"build-{tag}-w{workers}"
    t_start = time.perf_counter()
    with shared_cluster(
        dataclasses.replace(params.execution, workers=workers), warm=warm_worker
    ) as execution:
        startup = time.perf_counter() - t_start
        p = dataclasses.replace(params, execution=execution)
        walls = []
        for _ in range(repeat):
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            metrics = build(root, out, p, pointclouds=pointclouds)
            walls.append(time.perf_counter() - t0)
        with Client(execution.scheduler) as client:
            rss = client.run(_peak_rss_mib)
    return walls, metrics, rss, out, startup


def bench(name: str, root: Path, params: Params, args) -> None:
    rates = {}
    for w in sorted({1, args.workers}):
        walls, metrics, rss, out, startup = timed_builds(
            root, params, w, not args.no_pointclouds, name, args.repeat
        )
        n_in, n_ok = metrics["inputs"], metrics["accepted"]
        wall = statistics.median(walls)
        rates[w] = n_in / wall
        spread = f" (median of {len(walls)}: {n_in / max(walls):.1f}-{n_in / min(walls):.1f})"
        print(
            f"{name}, {w} worker(s): {n_in} files in {wall:.1f} s -> {rates[w]:.1f} "
            f"hairstyles/s{spread if len(walls) > 1 else ''} ({n_ok} accepted, "
            f"{n_ok / wall:.1f}/s); cluster start and "
            f"warm-up {startup:.1f} s, not in the rate; peak RSS per worker "
            + ", ".join(f"{v:.0f} MiB" for v in rss.values())
        )
    print(
        f"{name}: {args.workers} workers / 1 worker = {rates[args.workers] / rates[1]:.2f}x; "
        f"{1000 / rates[args.workers]:.1f} ms per hairstyle on {args.workers} cores "
        f"({OFFICIAL_S * rates[args.workers]:.0f}x the official preprocessing's "
        f"{OFFICIAL_S} s, one core)"
    )
    print(f"  reasons: {metrics['reasons']}")
    for k, v in _sizes(out).items():
        print(f"  {k:<12}{v / max(n_ok, 1) / 1024:9.1f} KiB per accepted hairstyle")


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=1000, help="generated characters (0: none)")
    ap.add_argument("--real", type=int, default=400, help="distinct real copies (0: none)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3, help="builds per rate (the median)")
    ap.add_argument("--no-pointclouds", action="store_true")
    args = ap.parse_args()
    # inputs are made in a child process: this process (and its workers) start small
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        generated = pool.submit(corpus, args.n).result() if args.n else None
        real = pool.submit(real_copies, args.real).result() if args.real else None
    params = default_params()
    print_machine_check("before")
    if real is not None and REAL_VROID.exists():
        every_card = params.replace(gates={"min_recall": 0.0})
        bench(f"real copies (n={args.real})", real, every_card, args)
    if generated is not None:
        bench(f"generated (n={args.n})", generated, params, args)
    print_machine_check("after")


if __name__ == "__main__":
    main()
