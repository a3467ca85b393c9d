"""Leaderboard entry: the paper's 2-D controller, eq. (1), in the form any submission takes."""

from __future__ import annotations

from zoe_env.controllers import Kinematic2D
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "default"  # zoe leaderboard scores and publishes it ("more": with --all only)

# It reads the command, steer, roll, pitch and wheel rates alone: its path-following episodes are
# its feedforward ones, run once and scored on both tracks.
FEEDFORWARD_FIELDS_ONLY = True


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return the 2-D controller called every ``control_period`` s (roll compensation off)."""
    return Kinematic2D(dt=control_period)
