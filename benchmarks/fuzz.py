"""No single file may stop a build: mutated real and generated files, built at scale.

    python -m benchmarks.fuzz [--n 10000] [--batch 500] [--seed 0] [--only vita]

Takes the real VRoid files (../shared/real-vroid, when present) and clean generated
characters, and writes ``--n`` mutants of them, each with one mutation:
truncation, byte flips in the JSON chunk or the binary chunk, absurd accessor counts,
absurd offsets and strides, index overflow, NaN and Inf coordinates, coincident and piled
vertices, huge primitive counts, node graphs thousands of nodes deep or cyclic, and JSON
nesting bombs. It builds them in batches on one 2-worker Dask LocalCluster (the stages'
own, 1 GiB per worker) and checks that

- every build finishes (0 failed builds),
- every file has exactly one report row,
- nothing on stderr, the workers' included, is a Python traceback,

and prints the reasons, the peak RSS of the workers and the rate. ``--only vita`` mutates
hair_Vita.vrm alone (300 mutations of one real file).
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import struct
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

import schemas
from benchmarks.common import CACHE, REAL_VROID, corpus, join_glb, parser, split_glb

MUTATIONS = (
    "truncate",
    "flip_json",
    "flip_bin",
    "absurd_count",
    "absurd_offset",
    "index_overflow",
    "nan_inf",
    "piled_vertices",
    "huge_primitives",
    "deep_nodes",
    "cyclic_nodes",
    "json_bomb",
)


def _position_accessors(doc: dict) -> list[int]:
    return [
        p["attributes"]["POSITION"]
        for m in doc.get("meshes", [])
        for p in m.get("primitives", [])
        if "POSITION" in p.get("attributes", {})
    ]


def _accessor_bytes(doc: dict, i: int) -> tuple[int, int]:
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    return view.get("byteOffset", 0) + acc.get("byteOffset", 0), acc["count"]


def mutate(data: bytes, kind: str, rng: np.random.Generator) -> bytes:
    """One mutant of a GLB file."""
    if kind == "truncate":
        return data[: int(rng.integers(0, len(data)))]
    doc, binary = split_glb(data)
    if kind in ("flip_json", "flip_bin"):
        out = bytearray(data)
        (jlen,) = struct.unpack_from("<I", data, 12)
        lo, hi = (20, 20 + jlen) if kind == "flip_json" else (28 + jlen, len(data))
        for at in rng.integers(lo, hi, size=int(rng.integers(1, 20))):
            out[at] = int(rng.integers(256))
        return bytes(out)
    if kind == "absurd_count":
        acc = doc["accessors"][int(rng.integers(len(doc["accessors"])))]
        acc["count"] = int(rng.choice([10**12, 2**31 - 1, 2**32 + 5, -7]))
    elif kind == "absurd_offset":
        view = doc["bufferViews"][int(rng.integers(len(doc["bufferViews"])))]
        field = str(rng.choice(["byteOffset", "byteLength", "byteStride"]))
        view[field] = int(rng.choice([2**40, 2**31, 1, 3, -4, 255]))
    elif kind == "index_overflow":
        b = bytearray(binary)
        prims = [p for m in doc["meshes"] for p in m["primitives"] if "indices" in p]
        start, count = _accessor_bytes(doc, rng.choice(prims)["indices"])
        for j in rng.integers(0, count, size=5):
            struct.pack_into("<I", b, start + 4 * int(j), int(rng.choice([2**32 - 1, 10**9])))
        binary = bytes(b)
    elif kind in ("nan_inf", "piled_vertices"):
        b = np.frombuffer(binary, dtype=np.uint8).copy()
        start, count = _accessor_bytes(doc, rng.choice(_position_accessors(doc)))
        pos = b[start : start + 12 * count].view(np.float32).reshape(count, 3)
        if kind == "nan_inf":
            pos[rng.integers(0, count, size=3)] = rng.choice([np.nan, np.inf, -np.inf])
        else:  # most vertices onto one point, distinct in their last bits
            pile = rng.random(count) < 0.9
            jitter = rng.uniform(-1e-6, 1e-6, size=(int(pile.sum()), 3)).astype(np.float32)
            pos[pile] = pos[0] + jitter
        binary = b.tobytes()
    elif kind == "huge_primitives":
        mesh = doc["meshes"][int(rng.integers(len(doc["meshes"])))]
        mesh["primitives"] = mesh["primitives"] * int(rng.choice([5000, 50_000]))
    elif kind == "deep_nodes":
        n0 = len(doc["nodes"])
        depth = int(rng.choice([3000, 30_000]))
        doc["nodes"] += [{"name": f"d{i}", "children": [n0 + i + 1]} for i in range(depth)]
        doc["nodes"].append({"name": "leaf"})
        doc["scenes"][doc.get("scene", 0)]["nodes"].append(n0)
    elif kind == "cyclic_nodes":
        a = int(rng.integers(len(doc["nodes"])))
        doc["nodes"].append({"name": "loop", "children": [a]})
        doc["nodes"][a].setdefault("children", []).append(len(doc["nodes"]) - 1)
    elif kind == "json_bomb":
        depth = int(rng.choice([10_000, 200_000]))
        raw = json.dumps(doc, separators=(",", ":")).encode()
        bomb = b'"extras":' + b"[" * depth + b"]" * depth + b","
        return join_glb(doc, binary, raw_json=raw[:1] + bomb + raw[1:])
    return join_glb(doc, binary)


def _sources(only: str | None) -> list[Path]:
    real = sorted(REAL_VROID.glob("*.vrm")) if REAL_VROID.exists() else []
    if only:
        return [p for p in real if only.lower() in p.name.lower()]
    generated = sorted(corpus(24, seed=31, clean=True).glob("*.vrm"))
    return real + generated


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", help="mutate only the real file whose name contains this")
    args = ap.parse_args()
    from animehair.build import build
    from pipeline.run.executor import dask_client
    from pipeline.run.params import default_params

    sources = _sources(args.only)
    originals = [p.read_bytes() for p in sources]
    rng = np.random.default_rng(args.seed)
    params = default_params().replace(execution={"workers": args.workers})
    work = Path(tempfile.mkdtemp(prefix="fuzz-", dir=CACHE))
    # everything on stderr from here on, the workers' output too, lands in this file
    err_path = work / "stderr.log"
    saved = os.dup(2)
    err = open(err_path, "w")  # noqa: SIM115
    os.dup2(err.fileno(), 2)
    reasons, kinds, failed, missing, peaks = Counter(), Counter(), 0, 0, []
    t0 = time.perf_counter()
    try:
        with dask_client(params.execution) as client:
            p = params.replace(execution={"scheduler": client.scheduler.address})
            for b0 in range(0, args.n, args.batch):
                folder = work / f"in-{b0:06d}"
                folder.mkdir()
                names = []
                for i in range(b0, min(b0 + args.batch, args.n)):
                    src = int(rng.integers(len(sources)))
                    kind = MUTATIONS[int(rng.integers(len(MUTATIONS)))]
                    kinds[kind] += 1
                    name = f"m{i:06d}_{kind}_{sources[src].stem}.vrm"
                    (folder / name).write_bytes(mutate(originals[src], kind, rng))
                    names.append(name)
                out = work / f"out-{b0:06d}"
                try:
                    build(folder, out, p)
                except Exception as exc:  # a failed build is what this benchmark looks for
                    failed += 1
                    print(f"batch {b0}: build failed: {type(exc).__name__}: {exc}", flush=True)
                    continue

                rows = schemas.read_table(out / "report.parquet", schemas.REPORT_SCHEMA)
                sources_seen = Counter(rows.column("source").to_pylist())
                missing += sum(1 for n in names if sources_seen[n] != 1)
                missing += sum(c - 1 for c in sources_seen.values() if c > 1)
                reasons.update(r for r in rows.column("reason").to_pylist())
                peaks.append(max(client.run(_peak_rss_mib).values()))
                shutil.rmtree(folder)
                shutil.rmtree(out)
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        err.close()
    wall = time.perf_counter() - t0
    log = err_path.read_text(errors="replace")
    tracebacks = log.count("Traceback (most recent call last)")
    print(f"sources: {len(sources)} files ({', '.join(s.name for s in sources[:4])}, ...)")
    print(f"mutants: {args.n} ({dict(sorted(kinds.items()))})")
    print(f"failed builds: {failed}")
    print(f"files without exactly one report row: {missing}")
    print(f"tracebacks on stderr: {tracebacks} ({len(log.splitlines())} stderr lines)")
    print(f"reasons: {dict(sorted((str(k), v) for k, v in reasons.items()))}")
    print(
        f"peak worker RSS: {max(peaks, default=0):.0f} MiB (limit {params.execution.memory_limit})"
    )
    print(f"{args.n / wall:.1f} files/s over {wall:.0f} s on {args.workers} workers")
    ok = failed == 0 and missing == 0 and tracebacks == 0
    print("OK" if ok else f"FAILED (stderr kept in {err_path})")
    if ok:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
