"""The package's layers: its import graph (imports inside functions included) has no cycle, and no
module reaches for another's private names."""

from __future__ import annotations

import ast
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

pytestmark = pytest.mark.core  # reads source files only

PACKAGE = Path(__file__).resolve().parents[1] / "zoe_env"


def _modules(root: Path) -> dict[str, Path]:
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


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


def test_the_package_imports_form_no_cycle():
    edges, _ = import_graph()
    assert "zoe_env.leaderboard.runner" in edges and "zoe_env.kinematics" in edges["zoe_env.controllers"]
    try:
        order = list(TopologicalSorter(edges).static_order())
    except CycleError as err:
        pytest.fail(f"an import cycle: {' -> '.join(err.args[1])}")
    assert set(order) >= set(edges)


def test_no_module_uses_another_modules_private_names():
    _, private = import_graph()
    assert private == []


def test_pure_math_sits_below_everything_and_the_rover_limits_below_their_readers():
    edges, _ = import_graph()
    assert edges["zoe_env.geometry"] == set()
    assert edges["zoe_env.kinematics"] == {"zoe_env.geometry"}
    assert "zoe_env.sensors" not in edges["zoe_env.controllers"]  # the paper's equations: kinematics
    assert "zoe_env.controllers" not in edges["zoe_env.hardware.safety"]  # the rover's limit: geometry


def test_the_checker_finds_a_cycle_and_a_private_import_when_there_is_one(tmp_path):
    fake = tmp_path / "zoe_env"
    (fake / "sub").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "a.py").write_text("def f():\n    from zoe_env.sub import b\n")
    (fake / "sub" / "__init__.py").write_text("")
    (fake / "sub" / "b.py").write_text("from ..a import f\nfrom zoe_env import a\nx = a._hidden\n")
    (fake / "c.py").write_text("from zoe_env.sub.b import _secret, __doc__\n")
    edges, private = import_graph(fake)
    assert edges["zoe_env.a"] == {"zoe_env.sub.b"} and edges["zoe_env.sub.b"] == {"zoe_env.a"}
    with pytest.raises(CycleError):
        list(TopologicalSorter(edges).static_order())
    assert sorted(private) == [
        "zoe_env.c:1: from zoe_env.sub.b import _secret",
        "zoe_env.sub.b:3: zoe_env.a._hidden",
    ]
