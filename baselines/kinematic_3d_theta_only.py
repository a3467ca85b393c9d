"""Leaderboard entry (``--all``): the 3-D controller with Algorithm 1's θ̃comp alone (s_comp = 1)."""

from __future__ import annotations

from zoe_env.controllers import Kinematic3D
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "more"  # scored with zoe leaderboard --all ("default": always, and published)

FEEDFORWARD_FIELDS_ONLY = True


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return the 3-D controller without Algorithm 2's feedforward scale."""
    return Kinematic3D(dt=control_period, use_s_comp=False)
