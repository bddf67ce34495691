"""A module's import closure within the ``pipeline`` package, read from the source (nothing is
imported): the files a job's result depends on, so that editing any of them reruns the job.

Every ``import`` and ``from ... import`` statement counts, at any depth (a stage imports what it
computes with inside its ``run``), as does each package ``__init__.py`` on the way to a module
(Python runs it on import). ``from pipeline.x import y`` counts ``pipeline/x/y.py`` when ``y``
is a submodule.

Statements are found line by line (:func:`import_statements`), which reads the package's ~100
files in about 15 ms where parsing them with :mod:`ast` takes about 0.3 s of every Snakemake
start. It reads one statement per line and names in parentheses across lines (comments
included); a file with a form it does not read (a statement after ``;`` or after ``:`` on one
line, a backslash continuation) is parsed with :mod:`ast` instead. The tests check that it
finds exactly the statements :mod:`ast` finds in every module of the package.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

__all__ = ["external_imports", "import_closure", "import_statements", "module_file"]

PACKAGE = "pipeline"

_STATEMENT = re.compile(
    r"^[ \t]*(?:from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\((?:[^)#]|#[^\n]*)*\)|.*)|import[ \t]+(.*))", re.M
)
#: forms the line scan does not read: a file with any of them (or with something that looks
#: like one, in a string or a comment) is parsed with ast. A statement after ``;`` or ``:`` is
#: ``import name`` or ``from module import``, so prose such as "(a, b): from 0.2 to 25" or
#: "; from here on" in a comment does not send the file to ast
_UNUSUAL = re.compile(r"[;:][ \t]*(?:import[ \t]+\w|from[ \t]+\.*[\w.]+[ \t]+import\b)|\\[ \t]*\n")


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


def _names(text: str) -> list[str]:
    """The names of an import list (``a.b as c, d`` or a parenthesised one), comments dropped."""
    text = re.sub(r"#[^\n]*", "", text).replace("(", " ").replace(")", " ")
    return [n.split()[0] for n in text.split(",") if n.strip()]


def import_statements(source: str) -> list[tuple[str | None, str]]:
    """``(from_module, name)`` per imported name in ``source``: ``(None, "a.b")`` for ``import
    a.b``, ``("..x", "y")`` for ``from ..x import y`` (relative modules keep their dots)."""
    if _UNUSUAL.search(source):
        return _parsed(source)
    found: list[tuple[str | None, str]] = []
    for m in _STATEMENT.finditer(source):
        origin, names, plain = m.groups()
        if plain is not None:
            found += [(None, n) for n in _names(plain)]
        else:
            found += [(origin, n) for n in _names(names)]
    return found


def _parsed(source: str) -> list[tuple[str | None, str]]:
    found: list[tuple[str | None, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(None, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            found += [("." * node.level + (node.module or ""), a.name) for a in node.names]
    return found


@cache
def _direct_imports(path: Path, module: str) -> frozenset[str]:
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for origin, name in import_statements(path.read_text(encoding="utf-8")):
        if origin is None:
            found.add(name)
            continue
        level = len(origin) - len(origin.lstrip("."))
        if level:  # relative import
            base = module.split(".") if is_pkg else module.split(".")[:-1]
            base = base[: len(base) - (level - 1)]
            target = ".".join(base + ([origin[level:]] if origin[level:] else []))
        else:
            target = origin
        found.add(target)
        found.add(f"{target}.{name}")  # a submodule, where it is one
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
        found = _module_imports(name, root)
        if found is None:
            continue
        files.add(found[0])
        todo.extend(_parents(name))
        todo.extend(found[1])
    return sorted(files)


@cache
def _module_imports(module: str, root: Path) -> tuple[str, frozenset[str]] | None:
    """``module``'s file (relative to ``root``, POSIX) and the names it imports, read once per
    process (every stage's closure holds the runner's modules)."""
    path = module_file(module, root)
    if path is None:
        return None
    return path.relative_to(root).as_posix(), _direct_imports(path.resolve(), module)


def external_imports(files: list[str], root: Path) -> set[str]:
    """The top-level names of what the package files ``files`` (relative to ``root``, POSIX, as
    :func:`import_closure` gives them) import from outside the package: third-party packages
    and the standard library."""
    names: set[str] = set()
    for rel in files:
        parts = list(Path(rel).with_suffix("").parts)
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        names |= {n.split(".")[0] for n in _direct_imports(Path(root, rel).resolve(), name)}
    return {n for n in names if n and n != PACKAGE}
