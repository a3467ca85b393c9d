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
    """Return the top-level modules of ``modules`` that are not installed here.

    A folder of that name without an ``__init__.py`` (a namespace package: say, a ``matplotlib/``
    in the current folder) is not an installed package.
    """
    out = []
    for m in modules:
        spec = importlib.util.find_spec(m)
        if spec is None or spec.origin is None:
            out.append(m)
    return out


def require(extra: str, what: str, *modules: str) -> None:
    """Exit with one line naming ``what`` and the extra when any of ``modules`` is not installed."""
    gone = missing(*modules)
    if gone:
        raise SystemExit(f"zoe: {what} needs {', '.join(gone)}, of the {extra} extra: {INSTALL[extra]}")
