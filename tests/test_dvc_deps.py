"""dvc.yaml's deps cover every project module a stage's command runs; params per key.

A stage whose command is ``python -m MODULE`` runs MODULE and every project module it
imports, transitively (function-local imports included). Each of those files must be a
dep of the stage, itself or through a folder dep; otherwise editing it and running
``dvc repro`` would leave the stage's artifact stale.
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from tests.conftest import REPO
from tests.imports import closure, module_file

COMMAND = re.compile(r"^python -m ([\w.]+)")
#: params keys that say where files go, never what is in them
PATH_KEYS = ("out", "metrics", "live", "clock")


def _empty(path: Path) -> bool:
    return path.name == "__init__.py" and not path.read_text().strip()


def missing_deps(root: Path, dvc_yaml: dict) -> dict[str, list[str]]:
    """Stage -> project files its command runs that no dep covers."""
    out = {}
    for name, stage in dvc_yaml["stages"].items():
        match = COMMAND.match(stage["cmd"])
        if not match:
            continue
        deps = [d for d in stage.get("deps", []) if "${" not in d]
        needed = sorted(
            str(module_file(root, m).relative_to(root))
            for m in closure(root, match.group(1))
            if not _empty(module_file(root, m))
        )
        lost = [
            f
            for f in needed
            if not any(f == d or (d.endswith("/") and f.startswith(d)) for d in deps)
        ]
        if lost:
            out[name] = lost
    return out


def test_every_stage_depends_on_the_code_it_runs():
    assert missing_deps(REPO, yaml.safe_load((REPO / "dvc.yaml").read_text())) == {}


def test_a_missing_dep_is_found():
    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())
    dvc["stages"]["merge"]["deps"].remove("pipeline/dataset/records.py")
    dvc["stages"]["train"]["deps"].remove("model/")
    found = missing_deps(REPO, dvc)
    assert found["merge"] == ["pipeline/dataset/records.py"]
    assert "model/train.py" in found["train"] and "model/network.py" in found["train"]


def test_params_are_named_per_key_and_exist():
    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    for name, stage in dvc["stages"].items():
        for key in stage.get("params", []):
            section, _, leaf = key.partition(".")
            assert leaf, f"{name}: params name whole section {key!r}, not its keys"
            assert leaf in params[section], f"{name}: {key} is not in params.yaml"
            # where artifacts go and how work is spread never change an artifact
            assert section != "execution" and leaf not in PATH_KEYS, (name, key)


def test_every_stage_section_key_is_tracked():
    """A stage's own params section: every key that is not a path is one of its params."""
    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    for name, stage in dvc["stages"].items():
        if name not in params:
            continue
        want = {f"{name}.{k}" for k in params[name] if k not in PATH_KEYS}
        assert want <= set(stage.get("params", [])), (name, sorted(want - set(stage["params"])))


def test_bytecode_is_no_part_of_a_folder_dep():
    """Python writes __pycache__/*.pyc beside the sources it imports (make install
    compiles them; so does any import where PYTHONDONTWRITEBYTECODE is unset). Hashed
    into a folder dep, they would change that dep's hash on every machine and Python:
    a fresh clone would retrain the model on its first ``dvc repro``."""
    import importlib.util

    from dvc.repo import Repo

    dvc = yaml.safe_load((REPO / "dvc.yaml").read_text())
    folders = sorted(
        {d for s in dvc["stages"].values() for d in s.get("deps", []) if d.endswith("/")}
    )
    assert "model/" in folders
    repo = Repo(str(REPO))
    try:
        for folder in folders:
            for source in sorted((REPO / folder).rglob("*.py")):
                pyc = importlib.util.cache_from_source(str(source))
                assert repo.dvcignore.is_ignored(repo.fs, pyc), pyc
                assert not repo.dvcignore.is_ignored(repo.fs, str(source)), source
    finally:
        repo.close()
