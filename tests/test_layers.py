"""Imports point one way (docs/architecture.md): schemas <- pipeline <- stages, model <- animehair.

- ``schemas`` imports no project module;
- the library (``pipeline.*``) imports only schemas and itself;
- a stage (``stages.<name>``, a package counting as one stage) imports schemas, the
  library and itself, never another stage and never ``model`` (except ``stages.train``
  and ``stages.evaluate``, which call into the model);
- ``model`` imports schemas, the library and itself, never a stage;
- the entry points (``animehair.*``) may import anything.

Every import counts, function-local ones too.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import REPO
from tests.imports import direct_imports, project_modules

#: stages that are the model's DVC stages
MODEL_STAGES = ("stages.train", "stages.evaluate")


def layer(module: str) -> str:
    top = module.split(".")[0]
    if top == "animehair":
        return "entry"
    if top == "pipeline":
        return "library"
    return top  # schemas, stages, model


def stage_of(module: str) -> str:
    """``stages.synthesize.design`` -> ``stages.synthesize``; ``stages`` itself -> ``stages``."""
    return ".".join(module.split(".")[:2])


def allowed(src: str, dst: str) -> bool:
    a, b = layer(src), layer(dst)
    if a == "entry":
        return True
    if b == "schemas":
        return True
    if a == "schemas":
        return False
    if a == "library":
        return b == "library"
    if a == "model":
        return b in ("library", "model")
    if a == "stages":
        if b == "library":
            return True
        if b == "model":
            return stage_of(src) in MODEL_STAGES
        # the stages package itself (an empty __init__) is shared; stages never import
        # each other
        return dst == "stages" or stage_of(src) == stage_of(dst)
    return False


def violations(root: Path) -> list[str]:
    out = []
    for module in project_modules(root):
        for target, line in direct_imports(root, module):
            if not allowed(module, target):
                path = root.joinpath(*module.split("."))
                out.append(f"{path}:{line}: {module} ({layer(module)}) imports {target}")
    return out


def test_imports_point_one_way():
    assert violations(REPO) == []


def test_package_inits_of_the_layers_hold_no_code():
    """Empty package inits run nothing, so no stage needs them as a DVC dep."""
    inits = [REPO / pkg / "__init__.py" for pkg in ("animehair", "pipeline", "stages", "model")]
    inits += sorted((REPO / "pipeline").glob("*/__init__.py"))
    assert len(inits) > 4
    for init in inits:
        assert init.read_text().strip() == "", init


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for pkg in ("schemas", "pipeline", "stages", "model", "animehair"):
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


@pytest.mark.parametrize(
    ("files", "culprit"),
    [
        # sideways between stages, hidden inside a function
        (
            {
                "stages/a.py": "def main():\n    from stages.b import f\n",
                "stages/b.py": "def f(): pass\n",
            },
            "stages.a (stages) imports stages.b",
        ),
        # the library reaching up into a stage
        (
            {"pipeline/lib.py": "import stages.b\n", "stages/b.py": ""},
            "pipeline.lib (library) imports stages.b",
        ),
        # the model reaching into a stage
        (
            {"model/m.py": "from stages import b\n", "stages/b.py": ""},
            "model.m (model) imports stages.b",
        ),
        # a stage that is not train/evaluate calling into the model
        (
            {"stages/a.py": "from model.m import x\n", "model/m.py": "x = 1\n"},
            "stages.a (stages) imports model.m",
        ),
        # schemas importing the library
        (
            {"schemas/__init__.py": "from pipeline import lib\n", "pipeline/lib.py": ""},
            "schemas (schemas) imports pipeline.lib",
        ),
    ],
)
def test_a_planted_violation_is_found(tmp_path, files, culprit):
    found = violations(_tree(tmp_path, files))
    assert any(culprit in v for v in found), found


def test_allowed_imports_are_not_flagged(tmp_path):
    root = _tree(
        tmp_path,
        {
            "animehair/cli.py": "import stages.a\nimport model.m\n",
            "stages/a.py": "import pipeline.lib\nimport schemas\n",
            "stages/train.py": "from model.m import x\n",
            "stages/pkg/__init__.py": "from stages.pkg import part\n",
            "stages/pkg/part.py": "",
            "model/m.py": "from pipeline import lib\nx = 1\n",
            "pipeline/lib.py": "import schemas\n",
        },
    )
    assert violations(root) == []


#: the longest a module of the project may be: past it, a module does more than one job
MAX_MODULE_LINES = 400


def test_no_module_is_longer_than_its_limit():
    long = {
        str(path.relative_to(REPO)): n
        for pkg in ("animehair", "pipeline", "stages", "model", "schemas", "benchmarks")
        for path in sorted((REPO / pkg).rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert long == {}


def module_cycles(root: Path) -> list[list[str]]:
    """Strongly connected groups of project modules that import each other, function-local
    imports and modules of one package included (a package importing its own submodule is
    no circle: its ``__init__`` is where the submodules meet)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    modules = project_modules(root)
    index = {m: i for i, m in enumerate(modules)}
    edges = [
        (index[m], index[t])
        for m in modules
        for t, _ in direct_imports(root, m)
        if t in index and t != m and not t.startswith(m + ".")
    ]
    if not edges:
        return []
    a, b = zip(*edges, strict=True)
    graph = sp.coo_matrix(([1] * len(a), (a, b)), shape=(len(modules),) * 2)
    _, label = connected_components(graph, directed=True, connection="strong")
    groups: dict[int, list[str]] = {}
    for m, lab in zip(modules, label, strict=True):
        groups.setdefault(int(lab), []).append(m)
    return [sorted(g) for g in groups.values() if len(g) > 1]


def test_no_module_circle_also_inside_a_package():
    assert module_cycles(REPO) == []


def test_a_circle_is_found(tmp_path):
    pkg = tmp_path / "stages" / "toy"
    pkg.mkdir(parents=True)
    (tmp_path / "stages" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from stages.toy import b\n")
    (pkg / "b.py").write_text("from stages.toy.a import f\n")
    assert module_cycles(tmp_path) == [["stages.toy.a", "stages.toy.b"]]
