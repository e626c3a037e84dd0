"""Shared helpers of the benchmarks: a cached generated corpus, timers, tables."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from pipeline.params import Params, default_params
from stages.synthesize import synthesize

REPO = Path(__file__).resolve().parents[1]
REAL_VROID = REPO.parent / "shared" / "real-vroid"
CACHE = REPO / ".bench"


def source_version(*folders: str) -> str:
    """A short hash of the Python sources under ``folders``: the key of a cached artifact
    those sources made, so an edit never reuses a stale one."""
    import hashlib

    code = sorted(f for d in folders for f in (REPO / d).rglob("*.py"))
    return hashlib.sha256(b"".join(f.read_bytes() for f in code)).hexdigest()[:8]


def corpus(n: int, seed: int = 11, *, clean: bool = False) -> Path:
    """A generated corpus of ``n`` characters, cached under .bench/ (ignored by git)."""
    version = source_version("stages/synthesize")
    tag = f"corpus-n{n}-s{seed}{'-clean' if clean else ''}-{version}"
    out = CACHE / tag
    if (out / "DONE").exists():
        return out
    p = dataclasses.replace(default_params().synthesize, n=n, seed=seed)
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


def parser(doc: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(description=doc)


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
