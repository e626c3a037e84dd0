"""The GPU run starts on a bare GPU machine: every third-party package its code can import
(function-local imports included) is in the machine's image or among the wheels that
``make gpu-wheels`` downloads for it. The machine is offline and a carried wheel may not
be large, so the GPU path must not reach open3d or DVCLive at all."""

from __future__ import annotations

import re
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

from tests.conftest import REPO
from tests.imports import closure, external_imports

#: the packages of the GPU machine's image (a copy of ../shared/gpu-image-packages.txt)
IMAGE_LIST = REPO / "tests" / "data" / "gpu-image-packages.txt"
SHARED_LIST = REPO.parent / "shared" / "gpu-image-packages.txt"
ENTRY = "benchmarks.gpu_run"


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def image_packages() -> set[str]:
    lines = IMAGE_LIST.read_text().splitlines()
    return {_norm(x.strip()) for x in lines if x.strip() and not x.startswith("#")}


def gpu_wheels() -> set[str]:
    """The distributions named by the Makefile's GPU_WHEELS."""
    text = (REPO / "Makefile").read_text()
    block = re.search(r"^GPU_WHEELS :=(.*?)(?<!\\)\n", text, re.S | re.M).group(1)
    return {_norm(w.split("==")[0]) for w in block.replace("\\", " ").split()}


def missing_on_gpu(root: Path, entry: str, available: set[str]) -> list[str]:
    """``module:line name (distribution)`` of each import in ``entry``'s closure whose
    distribution is not ``available``."""
    dists = packages_distributions()
    out = []
    for module in sorted(closure(root, entry)):
        for name, line in external_imports(root, module):
            dist = _norm(dists.get(name, [name])[0])
            if dist not in available:
                out.append(f"{module}:{line} {name} ({dist})")
    return out


def test_the_gpu_run_imports_only_what_the_gpu_machine_has():
    assert missing_on_gpu(REPO, ENTRY, image_packages() | gpu_wheels()) == []


def test_a_planted_import_of_a_package_the_image_lacks_is_found(tmp_path):
    for pkg in ("benchmarks", "model"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "benchmarks" / "gpu_run.py").write_text("import torch\nfrom model import io\n")
    (tmp_path / "model" / "io.py").write_text("def read(p):\n    import open3d\n")
    available = image_packages() | gpu_wheels()
    assert missing_on_gpu(tmp_path, ENTRY, available) == ["model.io:2 open3d (open3d)"]


def test_the_image_list_is_the_shared_one():
    if not SHARED_LIST.exists():
        pytest.skip("../shared is not beside this clone")
    assert IMAGE_LIST.read_text() == SHARED_LIST.read_text()
