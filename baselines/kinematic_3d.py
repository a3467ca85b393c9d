"""Leaderboard entry: the paper's 3-D controller, eq. (3), in the form any submission takes."""

from __future__ import annotations

from zoe_env.controllers import Kinematic3D
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "default"  # zoe leaderboard scores and publishes it ("more": with --all only)

FEEDFORWARD_FIELDS_ONLY = True  # it reads no heading or cross-track error


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return the 3-D controller (θ̃comp and s_comp on) called every ``control_period`` s."""
    return Kinematic3D(dt=control_period)
