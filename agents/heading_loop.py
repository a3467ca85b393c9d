"""A hand-tuned reference for the residual agents: a gated proportional heading loop on Kinematic3D.

Not a leaderboard entry and not learned: it is what a one-value ``turn`` correction
(``zoe_env.wrappers.TURN_PATTERN``) behind a ``TerrainGate`` can do, for the learned residual
to be measured against. The correction is ``u = clip(GAIN x heading error, -1, 1)``, joined to
the base's action by ``zoe_env.wrappers.residual_action`` in ``turn`` mode at ``SCALE``. Score it
on tuning seeds as any submission:

    zoe evaluate --policy agents/heading_loop.py --scenario rough --seeds 100000-100009 --db /tmp/h.db
"""

from __future__ import annotations

from typing import Any

import numpy as np

from zoe_env import interface
from zoe_env.controllers import Kinematic3D
from zoe_env.wrappers import TerrainGate, residual_action

# per rad of heading error: 1 deg asks a turn of 0.35, each wheel's rate x (1 +- 0.087).
# Chosen here on the nominal rough scenario, ungated (tuning seeds 100000-100019, mean |final
# heading error|): 0.151 deg at a gain of 5, 0.086 at 20, the base's 0.252
GAIN = 20.0
SCALE = 0.25  # as the shipped residual's: each wheel's rate by at most +-25 %
GATE = 0.07  # rad/s, TerrainGate's threshold: the paper's ramps peak at 0.052, rough ground >= 0.079
# rad/s, the level below which the open gate shuts again (as the shipped residual's): on the
# nominal rough scenario 0.142 deg without it, 0.087 with it, as ungated (seeds 100000-100019)
RELEASE = 0.035
_HEADING = interface.field_slice("heading_error").start


class HeadingLoop:
    """Kinematic3D plus ``GAIN`` x heading error as a turn, while the terrain gate is open."""

    def __init__(self, dt: float = 0.05) -> None:
        self.base = Kinematic3D(dt=dt)
        self.gate = TerrainGate(GATE, dt, release=RELEASE)

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[Any, None]:
        """Return the base action, turned by the heading loop while the gate is open."""
        base, _ = self.base.predict(obs, episode_start=episode_start)
        if not self.gate.observe(obs, episode_start):
            return np.asarray(base, dtype=np.float32), None
        heading = float(np.asarray(obs, dtype=np.float64).reshape(-1)[_HEADING])
        u = np.array([np.clip(GAIN * heading, -1.0, 1.0)], dtype=np.float32)
        return residual_action(base, u, SCALE, "turn"), None


def make_policy(observation_space: Any, action_space: Any) -> HeadingLoop:
    """Return the gated heading loop at the envs' 20 Hz control rate."""
    return HeadingLoop(dt=0.05)
