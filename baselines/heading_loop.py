"""Leaderboard entry (``--all``): a gated proportional heading loop on the 3-D controller.

The hand-made reference a learned turn residual is measured against: a one-value turn
(``zoe_env.residual.TURN_PATTERN``) of ``u = clip(GAIN x heading error, -1, 1)`` at ``SCALE``,
joined to the base's action by ``zoe_env.residual.combine``, while a
:class:`zoe_env.residual.TerrainGate` is open. Its numbers were chosen on tuning seeds under
heading-v0 (``docs/experiments/residual-v0.md``) and are kept as they were.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from zoe_env import interface
from zoe_env.controllers import Kinematic3D
from zoe_env.interface import CONTROL_PERIOD
from zoe_env.residual import TURN_PATTERN, TerrainGate, combine

LEADERBOARD = "more"  # scored with zoe leaderboard --all ("default": always, and published)

TRACKS = ("path_following",)  # it steers by the heading error
GAIN = 20.0  # per rad of heading error
SCALE = 0.25  # each wheel's rate by at most ±25 %
GATE = 0.07  # rad/s: the TerrainGate's threshold
RELEASE = 0.035  # rad/s: the level below which the open gate shuts again
_HEADING = interface.field_slice("heading_error", "path_following").start
_TURN = np.array(TURN_PATTERN, dtype=np.float32)


class HeadingLoop:
    """Kinematic3D plus ``GAIN`` x heading error as a turn, while the terrain gate is open."""

    def __init__(self, dt: float = CONTROL_PERIOD) -> None:
        self.base = Kinematic3D(dt=dt)
        self.gate = TerrainGate(GATE, RELEASE, dt, "path_following")

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[Any, None]:
        """Return the base action, turned by the heading loop while the gate is open."""
        base, _ = self.base.predict(obs, episode_start=episode_start)
        row = np.asarray(obs, dtype=np.float64).reshape(-1)
        if episode_start is not None and np.any(episode_start):
            self.gate.reset()
        if not self.gate.update(row):
            return np.asarray(base, dtype=np.float32), None
        u = np.float32(np.clip(GAIN * row[_HEADING], -1.0, 1.0))
        return combine(base, np.float32(SCALE) * u * _TURN, "turn"), None


def make_policy(
    observation_space: Any, action_space: Any, control_period: float = CONTROL_PERIOD
) -> HeadingLoop:
    """Return the gated heading loop called every ``control_period`` s."""
    return HeadingLoop(dt=control_period)
