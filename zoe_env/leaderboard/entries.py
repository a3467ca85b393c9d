"""The leaderboard's shipped entries: the baselines, and the trained agents once they ship.

The baselines' sources are the repository's ``baselines/`` folder, which the wheel carries as
``zoe_env/baselines``; :func:`baselines_dir` finds either. Other packages add entries through the
``zoe_env.entries`` entry-point group: each entry point names a submission spec (a module path, a
file, or an ``sb3:`` spec).
"""

from __future__ import annotations

import importlib.util
from importlib import metadata
from pathlib import Path
from types import ModuleType

__all__ = ["ALL", "DEFAULT", "baselines_dir", "default_specs", "is_baseline", "load_baseline"]

# What `zoe leaderboard` scores with no arguments, and what --all adds.
DEFAULT = ("kinematic_2d", "kinematic_3d", "heading_pi", "pure_pursuit", "stanley")
ALL = (*DEFAULT, "kinematic_3d_theta_only", "kinematic_3d_s_only", "heading_loop")
ENTRY_POINT_GROUP = "zoe_env.entries"


def baselines_dir() -> Path:
    """Return the folder of the baselines' sources: inside the installed package, or the checkout's."""
    here = Path(__file__).resolve().parents[1]
    for candidate in (here / "baselines", here.parent / "baselines"):
        if (candidate / "kinematic_3d.py").is_file():
            return candidate
    raise FileNotFoundError(f"the leaderboard baselines were not found next to {here}; reinstall zoe-env")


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
