"""The package's import graph, read from its source (no module is imported): who imports whom.

:func:`import_graph` counts every import, inside functions too; ``tests/test_layers.py`` checks
that it has no cycle, and :func:`zoe_env.leaderboard.submission.package_hash` hashes what the
episode runner reaches in it.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

__all__ = ["PACKAGE", "import_graph", "imported_modules", "module_files", "reachable"]

PACKAGE = Path(__file__).resolve().parent


def _modules(root: Path) -> dict[str, Path]:
    """Return each module's dotted name and its file."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def module_files(root: Path = PACKAGE) -> dict[str, Path]:
    """Return each of the package's modules by dotted name (``zoe_env.sim``) with its file."""
    return _modules(root)


def _from_target(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def import_graph(root: Path = PACKAGE) -> tuple[dict[str, set[str]], list[str]]:
    """Return each module's imports of the package's modules, and every use of another module's
    private name (``from m import _x`` or ``m._x``, dunders aside), as "where: what"."""
    modules = _modules(root)
    package = root.name
    edges: dict[str, set[str]] = {m: set() for m in modules}
    private: list[str] = []
    for module, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        aliases: dict[str, str] = {}  # a local name bound to one of the package's modules
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == package:
                        target = alias.name if alias.name in modules else alias.name.rsplit(".", 1)[0]
                        edges[module].add(target)
                        aliases[alias.asname or alias.name] = alias.name
            elif isinstance(node, ast.ImportFrom):
                source = _from_target(module, path, node)
                if source.split(".")[0] != package:
                    continue
                for alias in node.names:
                    full = f"{source}.{alias.name}"
                    if full in modules:
                        edges[module].add(full)
                        aliases[alias.asname or alias.name] = full
                        continue
                    edges[module].add(source)
                    if alias.name.startswith("_") and not alias.name.startswith("__") and source != module:
                        private.append(f"{module}:{node.lineno}: from {source} import {alias.name}")
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and f"{aliases[node.value.id]}.{node.attr}" not in modules
                and aliases[node.value.id] != module
            ):
                private.append(f"{module}:{node.lineno}: {aliases[node.value.id]}.{node.attr}")
        edges[module].discard(module)
    return edges, private


def imported_modules(path: Path, root: Path = PACKAGE) -> set[str]:
    """Return the package's modules that the file ``path`` (outside the package too) imports."""
    modules = _modules(root)
    package = root.name
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        else:
            continue
        for name in names:
            if name.split(".")[0] != package:
                continue
            while name not in modules and "." in name:
                name = name.rsplit(".", 1)[0]
            if name in modules:
                out.add(name)
    return out


def reachable(edges: dict[str, set[str]], roots: Iterable[str]) -> set[str]:
    """Return the modules that ``roots`` import, transitively, the roots included."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        if module not in edges:
            raise ValueError(f"{module!r} is not a module of the package")
        seen.add(module)
        todo += edges[module]
    return seen
