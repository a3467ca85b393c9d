"""zoe_env: a Gymnasium benchmark for Zoë, a passively steered rover.

Importing the package (or :mod:`zoe_env.kinematics`) does not import MuJoCo;
the simulated environments load it when they are made.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("zoe-env")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
