"""The optional extras: what each one installs, and a check that names it before any work starts."""

from __future__ import annotations

import importlib.util

# the pip line of each extra of pyproject.toml; torch first on a CPU machine, or pip pulls CUDA
INSTALL = {
    "viz": "pip install 'zoe-env[viz]'",
    "rl": "pip install torch==2.13.0 'zoe-env[rl]' (the CPU build of torch first)",
    "cluster": "pip install 'zoe-env[cluster]'",
}


def missing(*modules: str) -> list[str]:
    """Return the top-level modules of ``modules`` that cannot be imported here."""
    return [m for m in modules if importlib.util.find_spec(m) is None]


def require(extra: str, what: str, *modules: str) -> None:
    """Exit with one line naming ``what`` and the extra when any of ``modules`` is not installed."""
    gone = missing(*modules)
    if gone:
        raise SystemExit(f"zoe: {what} needs {', '.join(gone)}, of the {extra} extra: {INSTALL[extra]}")
