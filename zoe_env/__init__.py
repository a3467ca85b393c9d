"""zoe_env: a Gymnasium benchmark for Zoë, a passively steered rover.

Importing the package (or :mod:`zoe_env.kinematics`) does not import MuJoCo;
the simulated environments load it when they are made.
"""

from __future__ import annotations

import logging
from importlib.metadata import PackageNotFoundError, version

# a library logs and never configures: the ``zoe`` command line (or the application) adds handlers
logging.getLogger("zoe_env").addHandler(logging.NullHandler())

try:
    __version__ = version("zoe-env")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["ENV_IDS", "__version__"]

# Registered ids and their kwargs (a preset of zoe_env.config.PRESETS each); the env's docstring
# documents every kwarg. v1: the rover's own sensing, two tracks (CHANGELOG.md).
ENV_IDS: dict[str, dict[str, object]] = {
    # the paper's random rough terrain: σ = 0.15 m, ℓ = 0.75 m, 0.5 m/s, straight
    "ZoeRough-v1": {"preset": "rough"},
    # the paper's ramp (1.71 m x 0.41 m, 36°) under the left wheels at 0.15 m/s, straight;
    # terrain="ramp_right" puts it under the right wheels
    "ZoeRamp-v1": {"preset": "ramp"},
    "ZoeFlat-v1": {"preset": "flat"},
    "ZoeStep-v1": {"preset": "step"},
    "ZoeCrossSlope-v1": {"preset": "cross_slope"},
}


def _register() -> None:
    import gymnasium

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            # no max_episode_steps: the env ends its episodes itself (distance, stuck, time)
            gymnasium.register(env_id, entry_point="zoe_env.env:ZoeEnv", kwargs=kwargs)
    if "ZoeSuite-v1" not in gymnasium.registry:
        # training on the default suite's strata: every episode one of them (zoe_env.residual.SuiteMix)
        gymnasium.register("ZoeSuite-v1", entry_point="zoe_env.residual:SuiteMix")


_register()
