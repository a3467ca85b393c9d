"""Headless matplotlib for the project's figures: one backend choice, one way to save."""

from __future__ import annotations

from typing import Any

VIZ_EXTRA = "pip install 'zoe-env[viz]'"


def require_matplotlib(what: str) -> None:
    """Raise SystemExit naming the extra when matplotlib is missing: checked before any work."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        raise SystemExit(f"zoe: {what} needs matplotlib, of the viz extra: {VIZ_EXTRA}")


def pyplot() -> Any:
    """Return ``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Any, path: str, dpi: int = 110) -> str:
    """Lay out, write and close ``fig``; return ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
