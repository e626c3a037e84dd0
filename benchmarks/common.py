"""Shared helpers of the benchmarks: a cached generated corpus, timers, tables."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import shutil
import struct
import subprocess
import time
from pathlib import Path

import numpy as np

from pipeline.run.params import Params, default_params
from stages.synthesize import synthesize

REPO = Path(__file__).resolve().parents[1]
REAL_VROID = REPO.parent / "shared" / "real-vroid"
CACHE = REPO / ".bench"


def source_version(*folders: str) -> str:
    """A short hash of the Python sources under ``folders``: the key of a cached artifact
    those sources made, so an edit never reuses a stale one."""
    code = sorted(f for d in folders for f in (REPO / d).rglob("*.py"))
    return hashlib.sha256(b"".join(f.read_bytes() for f in code)).hexdigest()[:8]


def copy_project(dst: Path) -> Path:
    """A copy of the repository's tracked files without the outputs ``dvc repro`` makes
    (metrics, plots, the lock), for tests that run DVC on a project of their own; the
    installed ``node_modules`` (the report's three.js) is linked, not copied."""
    files = subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    for rel in files:
        if rel.startswith(("metrics/", "plots/")) or rel == "dvc.lock":
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dst / rel)
    if (REPO / "node_modules").is_dir():  # installed, like the venv: the report's three.js
        (dst / "node_modules").symlink_to(REPO / "node_modules")
    return dst


def corpus_tag(n: int, seed: int, *, clean: bool = False, name: str = "") -> str:
    """The cache name of :func:`corpus`'s corpus. It hashes the generator and the shared
    modules it builds with (its cards come from ``pipeline.geometry.cards``, their
    normals from ``pipeline.geometry.frames``) and params.yaml's ``synthesize``
    section, so a change there makes a new corpus too."""
    version = source_version("stages/synthesize", "pipeline", "schemas")
    version += "-" + hashlib.sha256(repr(default_params().synthesize).encode()).hexdigest()[:6]
    return f"corpus-n{n}-s{seed}{'-clean' if clean else ''}{'-' + name if name else ''}-{version}"


def corpus(
    n: int, seed: int = 11, *, clean: bool = False, synth: dict | None = None, name: str = ""
) -> Path:
    """A generated corpus of ``n`` characters, cached under .bench/ (ignored by git);
    ``synth`` overrides params.yaml's ``synthesize`` params, ``name`` tells such a corpus
    apart in the cache (:func:`corpus_tag`)."""
    if synth and not name:
        raise ValueError("a corpus with synthesize overrides needs a name for its cache")
    out = CACHE / corpus_tag(n, seed, clean=clean, name=name)
    if (out / "DONE").exists():
        return out
    base = default_params().synthesize
    p = dataclasses.replace(base, **(synth or {}), n=n, seed=seed)
    if clean:
        zero = {
            f.name: 0.0
            for f in dataclasses.fields(p)
            if f.name.startswith("share_") and f.name not in ("share_vrm0", "share_skinned")
        }
        p = dataclasses.replace(p, **zero)
    execution = default_params().execution  # a LocalCluster of one worker per core
    synthesize(out, p, execution=execution)
    (out / "DONE").write_text("ok\n")
    return out


def split_glb(data: bytes) -> tuple[dict, bytes]:
    """The JSON and the binary chunk of a GLB (a well-formed one: benchmark inputs)."""
    (json_len,) = struct.unpack_from("<I", data, 12)
    doc = json.loads(data[20 : 20 + json_len].decode("utf-8").rstrip(" \x00"))
    (bin_len,) = struct.unpack_from("<I", data, 20 + json_len)
    return doc, data[28 + json_len : 28 + json_len + bin_len]


def join_glb(doc: dict, binary: bytes, *, raw_json: bytes | None = None) -> bytes:
    """A GLB of a glTF JSON (or its ``raw_json`` bytes as they are) and a binary chunk."""
    js = raw_json if raw_json is not None else json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary = bytes(binary) + b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return b"".join(
        [
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(js), b"JSON"),
            js,
            struct.pack("<I4s", len(binary), b"BIN\0"),
            binary,
        ]
    )


def warped_copy(data: bytes, k: int, amplitude: float = 2e-3) -> bytes:
    """A copy of a GLB / VRM whose every mesh position moves by a different small offset:
    a smooth warp ``amplitude * sin(7 p + phase_k)`` (in the mesh's units, metres for
    VRoid), so vertices that coincide (UV seams) still coincide, cards stay cards, and no
    two copies are duplicates, not even under the shards stage's quantized hash."""
    doc, chunk = split_glb(data)
    binary = bytearray(chunk)
    phase = np.random.default_rng(k).uniform(0, 2 * np.pi, 3)
    accessors = {
        prim["attributes"]["POSITION"]
        for mesh in doc.get("meshes", [])
        for prim in mesh["primitives"]
        if "POSITION" in prim.get("attributes", {})
    }
    for a in sorted(accessors):
        acc = doc["accessors"][a]
        view = doc["bufferViews"][acc["bufferView"]]
        offset = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride") or 12
        pos = np.ndarray(
            (acc["count"], 3), dtype="<f4", buffer=binary, offset=offset, strides=(stride, 4)
        )
        pos += (amplitude * np.sin(7.0 * pos + phase)).astype(np.float32)
        acc["min"], acc["max"] = pos.min(0).tolist(), pos.max(0).tolist()
    return join_glb(doc, binary)


def real_copies(n: int) -> Path:
    """``n`` distinct warped copies of the real hair-only files, cached under .bench/."""
    files = sorted(REAL_VROID.glob("*.vrm"))
    if not files:
        raise SystemExit(f"no real files in {REAL_VROID}")
    out = CACHE / f"real-copies-{n}"
    if (out / "DONE").exists():
        return out
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    sources = [f.read_bytes() for f in files]
    for k in range(n):
        i = k % len(files)
        (out / f"{files[i].stem}-{k:05d}.vrm").write_bytes(warped_copy(sources[i], k))
    (out / "DONE").write_text("ok\n")
    return out


def parser(doc: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(description=doc)


def machine_check(repeats: int = 7) -> float:
    """Milliseconds of one fixed numpy / scipy workload like the data path's (a sort, a
    unique, gathers, a graph's components; the median of ``repeats``).

    This kind of machine's speed has swung by 1.5x between minutes with the same code, so
    the benchmarks print this before and after their runs: figures of two runs compare
    only as far as their checks agree.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(0)
    keys = rng.integers(0, 1 << 40, 200_000)
    dups = rng.integers(0, 50_000, 200_000)
    values = rng.random(1_000_000)
    where = rng.integers(0, len(values), 1_000_000)
    n = 50_000
    edges = rng.integers(0, n, (2, 150_000))
    graph = sp.csr_matrix((np.ones(edges.shape[1]), edges), shape=(n, n))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.sort(keys)
        np.unique(dups, return_inverse=True)
        values[where].sum()
        connected_components(graph, directed=False)
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def print_machine_check(when: str) -> None:
    """:func:`machine_check` in a child process: its large arrays would move glibc's
    dynamic mmap threshold in this one, and with it the timings that follow."""
    import subprocess
    import sys

    code = "from benchmarks.common import machine_check; print(machine_check())"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    ms = float(out.stdout.split()[-1]) if out.returncode == 0 else float("nan")
    print(f"machine check ({when}): {ms:.2f} ms (benchmarks.common.machine_check)")


class Timer:
    def __init__(self):
        self.total = 0.0

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.total += time.perf_counter() - self.t0


def in_process(params: Params) -> Params:
    return dataclasses.replace(params, execution=dataclasses.replace(params.execution, workers=-1))
