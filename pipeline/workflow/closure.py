"""A module's import closure within the ``pipeline`` package, read from the source (nothing is
imported): the files a job's result depends on, so that editing any of them reruns the job.

Every ``import`` and ``from ... import`` statement counts, at any depth (a stage imports what it
computes with inside its ``run``), as does each package ``__init__.py`` on the way to a module
(Python runs it on import). ``from pipeline.x import y`` counts ``pipeline/x/y.py`` when ``y``
is a submodule.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

__all__ = ["import_closure", "module_file"]

PACKAGE = "pipeline"


def module_file(module: str, root: Path) -> Path | None:
    """The source file of ``module`` (dotted) under ``root``, or ``None`` outside the package."""
    if module != PACKAGE and not module.startswith(PACKAGE + "."):
        return None
    base = Path(root, *module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _parents(module: str) -> list[str]:
    parts = module.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


@cache
def _direct_imports(path: Path, module: str) -> frozenset[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names)  # submodules, where they are
    return frozenset(found)


def import_closure(module: str, root: Path) -> list[str]:
    """Files (relative to ``root``, POSIX) of ``module`` and everything it imports within the
    package, transitively, with the package ``__init__.py`` files on the way."""
    root = Path(root)
    seen: set[str] = set()
    files: set[str] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = module_file(name, root)
        if path is None:
            continue
        files.add(path.relative_to(root).as_posix())
        todo.extend(_parents(name))
        todo.extend(_direct_imports(path.resolve(), name))
    return sorted(files)
