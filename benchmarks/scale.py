"""How each data stage's cost grows with the corpus: ``dvc repro`` at several sizes.

    python -m benchmarks.scale [--n 1000,4000,16000] [--real-share 0.1] [--workers 2]

For each n, a copy of the project under .bench/scale/ reads a cached input folder of n
distinct hairstyles (generated characters, and a ``--real-share`` of jittered copies of
the real files, as ``benchmarks.build``; hard links into the caches, so the disk holds
each file once). Each data stage then runs on its own (``dvc repro -s STAGE``, in order),
and the benchmark prints, per stage and n:

- seconds per hairstyle, and its ratio to the smallest n (1.00: linear);
- the peak resident memory of the stage's driver process and of its largest Dask worker
  (the process tree sampled every 0.2 s);
- the bytes the stage's outputs hold per hairstyle.

Then the time of a no-op ``dvc status`` and ``dvc repro``, and the training data loader's
time to its first batch and its resident memory. ``df`` is checked before each n. The
last line is JSON.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import yaml

from benchmarks.common import CACHE, copy_project, corpus, parser, real_copies

#: dvc.yaml's stages that train and score the model; every other stage is the data path's
MODEL_STAGES = ("train", "evaluate")


def data_stages(project: Path) -> list[str]:
    """The data stages, in dvc.yaml's order (synthesize only marks itself skipped here)."""
    spec = yaml.safe_load((project / "dvc.yaml").read_text())["stages"]
    return [stage for stage in spec if stage not in MODEL_STAGES]


#: bytes of free disk kept in reserve at every n (the outputs are about 1 MB a hairstyle)
RESERVE = 5 * 2**30


class TreeSampler:
    """Peak RSS of a process tree's driver (the ``-m stages.`` process) and of its
    largest other process (a Dask worker or nanny), sampled every 0.2 s."""

    def __init__(self, root: psutil.Process):
        self.root, self.driver, self.worker = root, 0, 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                procs = [self.root, *self.root.children(recursive=True)]
            except psutil.NoSuchProcess:
                return
            for p in procs:
                try:
                    rss, cmd = p.memory_info().rss, " ".join(p.cmdline())
                except psutil.Error:
                    continue
                if "-m stages." in cmd:
                    self.driver = max(self.driver, rss)
                elif "python" in cmd and "dvc" not in cmd:
                    self.worker = max(self.worker, rss)
            self.stop.wait(0.2)

    def close(self) -> tuple[float, float]:
        self.stop.set()
        self.thread.join()
        return self.driver / 2**20, self.worker / 2**20


def run(cmd: list[str], cwd: Path) -> tuple[float, float, float]:
    """(seconds, driver MiB, worker MiB) of one command."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    sampler = TreeSampler(psutil.Process(proc.pid))
    out = proc.communicate()[0].decode(errors="replace")
    seconds = time.perf_counter() - t0
    driver, worker = sampler.close()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {cwd}:\n{out[-3000:]}")
    return seconds, driver, worker


def inputs(n: int, real_share: float) -> Path:
    """n distinct input files, cached: hard links to a generated corpus and real copies."""
    n_real = int(round(n * real_share))
    folder = CACHE / "scale" / f"input-n{n}-r{n_real}"
    if (folder / "DONE").exists():
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    sources = [corpus(n - n_real, seed=31)] + ([real_copies(n_real)] if n_real else [])
    for src in sources:
        for f in sorted(src.iterdir()):
            if f.suffix in (".vrm", ".glb", ".gltf"):
                os.link(f, folder / f.name)
    (folder / "DONE").write_text("ok\n")
    return folder


def outputs_bytes(project: Path, stage: str) -> int:
    """Bytes under the outputs ``dvc.yaml`` names for ``stage``."""
    spec = yaml.safe_load((project / "dvc.yaml").read_text())["stages"][stage]
    params = yaml.safe_load((project / "params.yaml").read_text())
    total = 0
    for out in spec.get("outs", []):
        name = out if isinstance(out, str) else next(iter(out))
        for key, value in _flat(params).items():
            name = name.replace("${" + key + "}", str(value))
        path = project / name
        files = [path] if path.is_file() else path.rglob("*") if path.exists() else []
        total += sum(f.stat().st_size for f in files if f.is_file())
    return total


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def first_batch(project: Path) -> tuple[float, float]:
    """(seconds, MiB of resident memory grown) for the training loader's first batch."""
    code = (
        "import time, psutil; t0 = time.perf_counter(); r0 = psutil.Process().memory_info().rss\n"
        "from model.config import load_config\n"
        "from model.data import ShardDataset, bucketed\n"
        "cfg = load_config('cpu_tiny')\n"
        "ds = ShardDataset.of_model('data/shards', 'data/pointclouds', cfg.model, 'train')\n"
        "next(bucketed(iter(ds), batch_size=cfg.batch_size, bucket_size=cfg.bucket_size, seed=0))\n"
        "print(time.perf_counter() - t0, (psutil.Process().memory_info().rss - r0) / 2**20)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(project)}
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=project, env=env, capture_output=True, text=True
    )
    if res.returncode != 0:
        raise SystemExit(res.stderr[-3000:])
    seconds, mib = map(float, res.stdout.split())
    return seconds, mib


def measure(n: int, args) -> dict:
    free = shutil.disk_usage(CACHE.parent).free
    if free < RESERVE + n * 2**20:
        raise SystemExit(f"n={n}: {free / 2**30:.0f} GiB free is too little")
    folder = inputs(n, args.real_share)
    project = CACHE / "scale" / f"project-n{n}"
    shutil.rmtree(project, ignore_errors=True)
    project.mkdir(parents=True)
    copy_project(project)
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["input"]["dir"] = str(folder)
    params["execution"]["workers"] = args.workers
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"]):
        subprocess.run(cmd, cwd=project, check=True)
    subprocess.run(
        ["git", "-c", "user.email=b@b", "-c", "user.name=b", "commit", "-qm", "scale"],
        cwd=project,
        check=True,
    )
    stages = {}
    for stage in data_stages(project):
        seconds, driver, worker = run(["dvc", "repro", "-s", stage], project)
        stages[stage] = {
            "s_per_hairstyle": seconds / n,
            "driver_mib": round(driver),
            "worker_mib": round(worker),
            "bytes_per_hairstyle": outputs_bytes(project, stage) / n,
        }
        print(f"n={n} {stage}: {seconds:.1f} s, driver {driver:.0f} MiB, worker {worker:.0f} MiB")
    noop_status = run(["dvc", "status"], project)[0]
    noop_repro = run(["dvc", "repro", *stages], project)[0]
    loader_s, loader_mib = first_batch(project)
    return {
        "n": n,
        "stages": stages,
        "noop_status_s": noop_status,
        "noop_repro_s": noop_repro,
        "loader_first_batch_s": loader_s,
        "loader_mib": loader_mib,
    }


def table(results: list[dict]) -> str:
    base = results[0]
    head = (
        "| stage | "
        + " | ".join(
            f"n={r['n']}: s/hairstyle (x), driver / worker MiB, KB/hairstyle" for r in results
        )
        + " |"
    )
    lines = [head, "|---" * (len(results) + 1) + "|"]
    for stage in base["stages"]:
        cells = []
        for r in results:
            s = r["stages"][stage]
            ratio = s["s_per_hairstyle"] / max(base["stages"][stage]["s_per_hairstyle"], 1e-12)
            cells.append(
                f"{s['s_per_hairstyle'] * 1e3:.2f} ms ({ratio:.2f}), "
                f"{s['driver_mib']} / {s['worker_mib']}, {s['bytes_per_hairstyle'] / 1e3:.0f}"
            )
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", default="1000,4000,16000", help="corpus sizes, comma-separated")
    ap.add_argument("--real-share", type=float, default=0.1)
    ap.add_argument("--workers", type=int, default=0, help="Dask workers (0: one per core)")
    args = ap.parse_args()
    results = [measure(int(n), args) for n in args.n.split(",")]
    print(table(results))
    for r in results:
        print(
            f"n={r['n']}: no-op dvc status {r['noop_status_s']:.1f} s, no-op dvc repro "
            f"{r['noop_repro_s']:.1f} s; loader first batch {r['loader_first_batch_s']:.1f} s, "
            f"{r['loader_mib']:.0f} MiB"
        )
    print(json.dumps({"results": results}))


if __name__ == "__main__":
    main()
