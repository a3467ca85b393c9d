"""The leaderboard's shipped entries: the baselines, and the trained agents once they ship.

The baselines' sources are the repository's ``baselines/`` folder, which the wheel carries as
``zoe_env/baselines``; :func:`baselines_dir` finds either. Other packages add entries through the
``zoe_env.entries`` entry-point group: each entry point names a submission spec (a module path, a
file, or an ``sb3:`` spec).
"""

from __future__ import annotations

import ast
import importlib.util
from importlib import metadata
from pathlib import Path
from types import ModuleType

__all__ = [
    "ALL",
    "DEFAULT",
    "LEADERBOARD_KINDS",
    "baselines_dir",
    "declared_entries",
    "default_specs",
    "is_baseline",
    "load_baseline",
]

ENTRY_POINT_GROUP = "zoe_env.entries"
# a baseline file's LEADERBOARD: "default", scored by `zoe leaderboard` and published; "more", with --all
LEADERBOARD_KINDS = ("default", "more")


def baselines_dir() -> Path:
    """Return the folder of the baselines' sources: inside the installed package, or the checkout's."""
    here = Path(__file__).resolve().parents[1]
    for candidate in (here / "baselines", here.parent / "baselines"):
        if (candidate / "kinematic_3d.py").is_file():
            return candidate
    raise FileNotFoundError(f"the leaderboard baselines were not found next to {here}; reinstall zoe-env")


def _module_values(tree: ast.Module, names: tuple[str, ...]) -> dict[str, list[ast.expr | None]]:
    """Return, per name, the values assigned to it at module level (plain or annotated, in order);
    None for an assignment that also binds other names (a tuple or chained target)."""
    out: dict[str, list[ast.expr | None]] = {name: [] for name in names}
    for node in tree.body:
        if isinstance(node, ast.Assign):
            bound = [n for t in node.targets for n in (t.elts if isinstance(t, ast.Tuple) else [t])]
            alone = len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
            for n in bound:
                if isinstance(n, ast.Name) and n.id in out:
                    out[n.id].append(node.value if alone else None)
        elif (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and node.target.id in out
            and node.value is not None
        ):
            out[node.target.id].append(node.value)
    return out


def declared_entries(folder: Path) -> dict[str, str]:
    """Return each ``folder/*.py``'s ``LEADERBOARD`` declaration by entry name, read without running it.

    The declaration is a module-level ``LEADERBOARD = "..."`` (annotated or not); a file without
    one is not an entry (``tune.py``). The order is the board's listing order, which orients its
    pairs: the kinds in :data:`LEADERBOARD_KINDS`' order, within each the laws that read the
    feedforward fields only (``FEEDFORWARD_FIELDS_ONLY = True``) first, then by name. A file that
    does not parse, declares it twice, or gives anything but a plain string of
    :data:`LEADERBOARD_KINDS` raises ValueError naming the file.
    """
    out: dict[str, tuple[str, bool]] = {}
    for path in sorted(folder.glob("*.py")):
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        except SyntaxError as err:
            raise ValueError(f"{path}: a baseline must parse as Python: {err}") from None
        values = _module_values(tree, ("LEADERBOARD", "FEEDFORWARD_FIELDS_ONLY"))
        found = values["LEADERBOARD"]
        if any(v is None for v in found):
            raise ValueError(f'{path}: LEADERBOARD must be assigned alone, as LEADERBOARD = "default"')
        if len(found) > 1:
            raise ValueError(f"{path}: LEADERBOARD is declared {len(found)} times; declare it once")
        if not found:
            continue
        declared = found[0]
        assert declared is not None
        value = declared.value if isinstance(declared, ast.Constant) else None
        if value not in LEADERBOARD_KINDS:
            raise ValueError(
                f"{path}: LEADERBOARD must be one of {LEADERBOARD_KINDS} as a plain string, "
                f"got {ast.unparse(declared)}"
            )
        feedforward = any(
            isinstance(v, ast.Constant) and v.value is True for v in values["FEEDFORWARD_FIELDS_ONLY"]
        )
        out[path.stem] = (str(value), feedforward)
    order = sorted(out, key=lambda n: (LEADERBOARD_KINDS.index(out[n][0]), not out[n][1], n))
    return {name: out[name][0] for name in order}


# What `zoe leaderboard` scores with no arguments, and what --all adds: the baselines' own files say.
_DECLARED = declared_entries(baselines_dir())
DEFAULT = tuple(name for name, kind in _DECLARED.items() if kind == "default")
ALL = (*DEFAULT, *(name for name, kind in _DECLARED.items() if kind == "more"))


def is_baseline(spec: str) -> bool:
    """Return whether ``spec`` is one of the shipped baselines' files (trusted code of this package)."""
    path = Path(spec)
    return path.suffix == ".py" and path.resolve().parent == baselines_dir().resolve() and path.stem in ALL


def entry_spec(spec: str) -> str:
    """Return the submission spec ``spec`` names: a shipped baseline's file for its entry name
    (``kinematic_3d``), anything else as it is (file.py, module, sb3:..., residual:...)."""
    if spec in ALL:
        return str(baselines_dir() / f"{spec}.py")
    return spec


def default_specs(everything: bool = False) -> list[str]:
    """Return the submission specs of the default entries (``everything``: the --all set too)."""
    folder = baselines_dir()
    specs = [str(folder / f"{name}.py") for name in (ALL if everything else DEFAULT)]
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        specs.append(ep.value)
    return specs


def load_baseline(name: str) -> ModuleType:
    """Import a shipped baseline's module by name (trusted code: the screening's and the studies')."""
    spec = importlib.util.spec_from_file_location(f"zoe_env_baseline_{name}", baselines_dir() / f"{name}.py")
    if spec is None or spec.loader is None:  # pragma: no cover - the file is checked by baselines_dir
        raise FileNotFoundError(name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
