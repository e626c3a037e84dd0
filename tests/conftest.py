"""Shared fixtures: a small synthesized corpus, its build, and the real VRoid files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pipeline.run.params import Params, default_params
from stages.synthesize import KINDS, synthesize

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REAL_VROID = SHARED / "real-vroid"
REAL_FILES = (
    "hair_Vita.vrm",
    "hair_Sendagaya_Shino.vrm",
    "hair_HairSample_Male.vrm",
    "hair_AvatarSample_C.vrm",
)
#: characters in the test corpus: one of every defect kind, the rest clean
N_TEST = 22


def in_process(params: Params) -> Params:
    return dataclasses.replace(params, execution=dataclasses.replace(params.execution, workers=-1))


def small_params(n: int = N_TEST, seed: int = 7) -> Params:
    p = default_params()
    shares = {f"share_{k}": 1.0 / n for k in KINDS}
    p = p.replace(
        synthesize={"n": n, "seed": seed, **shares},
        extract={"partition_size": 8},
        shards={"test_size": 2, "val_size": 2},
    )
    return in_process(p)


@pytest.fixture(scope="session")
def params() -> Params:
    return small_params()


@pytest.fixture(scope="session")
def corpus(tmp_path_factory, params) -> Path:
    out = tmp_path_factory.mktemp("corpus")
    synthesize(out, params.synthesize)
    return out


@pytest.fixture(scope="session")
def built(tmp_path_factory, corpus, params) -> Path:
    from animehair.build import build

    out = tmp_path_factory.mktemp("build")
    build(corpus, out, params)
    return out


@pytest.fixture(scope="session")
def real_vroid() -> Path:
    if not SHARED.exists():
        pytest.skip("../shared is absent (a user's clone); CI has it")
    assert REAL_VROID.is_dir(), f"{REAL_VROID} is missing although ../shared exists"
    return REAL_VROID
