"""The project's import graph, read from the source (every import, function-local ones too).

Used by the layering test and the DVC-deps test. A module ``a.b.c`` also runs the
``__init__`` of ``a`` and ``a.b``, so those count as imported.
"""

from __future__ import annotations

import ast
import sys
from functools import cache
from pathlib import Path

#: the project's packages (folders at the root with an __init__.py)
PACKAGES = ("schemas", "pipeline", "stages", "model", "animehair")
#: what an import may name besides them: the benchmarks are scripts that import the rest
IMPORTABLE = (*PACKAGES, "benchmarks")


def module_file(root: Path, module: str) -> Path | None:
    """The file of a project module, or None when ``module`` is not one."""
    if module.split(".")[0] not in IMPORTABLE:
        return None
    base = root.joinpath(*module.split("."))
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def project_modules(root: Path) -> list[str]:
    out = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            out.append(module_name(root, path))
    return out


def _with_parents(root: Path, module: str) -> list[str]:
    parts = module.split(".")
    names = [".".join(parts[:i]) for i in range(1, len(parts) + 1)]
    return [n for n in names if module_file(root, n) is not None]


def direct_imports(root: Path, module: str) -> list[tuple[str, int]]:
    """(imported project module, line) of every import statement in ``module``."""
    path = module_file(root, module)
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                prefix = ".".join([*base, node.module] if node.module else base)
            else:
                prefix = node.module or ""
            # `from a import b` imports the submodule a.b when it is one, else a name of a
            names = [
                f"{prefix}.{a.name}" if module_file(root, f"{prefix}.{a.name}") else prefix
                for a in node.names
            ]
        else:
            continue
        for name in names:
            for target in _with_parents(root, name):
                if target != module:
                    found.append((target, node.lineno))
    return found


def closure(root: Path, module: str) -> set[str]:
    """Every project module that running ``module`` may import, itself included."""

    @cache
    def deps(m: str) -> tuple[str, ...]:
        return tuple(sorted({t for t, _ in direct_imports(root, m)}))

    seen, todo = set(), [*(_with_parents(root, module))]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(deps(m))
    return seen


def external_imports(root: Path, module: str) -> list[tuple[str, int]]:
    """(top-level name, line) of every import in ``module`` of something that is neither
    the project's nor the standard library's."""
    path = module_file(root, module)
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module or ""]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            if top and top != "__future__" and top not in sys.stdlib_module_names:
                if top not in IMPORTABLE:
                    found.append((top, node.lineno))
    return found
