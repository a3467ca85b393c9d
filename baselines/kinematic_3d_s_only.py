"""Leaderboard entry (``--all``): the 3-D controller with Algorithm 2's s_comp alone (θ̃comp = ±θ̃)."""

from __future__ import annotations

from zoe_env.controllers import Kinematic3D
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "more"  # scored with zoe leaderboard --all ("default": always, and published)

FEEDFORWARD_FIELDS_ONLY = True


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return the 3-D controller without Algorithm 1's compensated steer angles."""
    return Kinematic3D(dt=control_period, use_theta_comp=False)
