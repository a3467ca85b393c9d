"""Leaderboard entry: a heading PI loop over the 3-D kinematics (a turn rate as a curvature command).

Its gains were chosen on tuning seeds by ``baselines/tune.py``: the table is in
``baselines/README.md``.
"""

from __future__ import annotations

from zoe_env.controllers import HeadingPI
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "default"  # zoe leaderboard scores and publishes it ("more": with --all only)

TRACKS = ("path_following",)  # it steers by the heading error
KP = 1.0  # 1/s, the best of its tuning table
KI = 0.0  # 1/s²


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return the heading PI loop at the tuned gains on the 3-D controller, every ``control_period`` s."""
    return HeadingPI(dt=control_period, kp_heading=KP, ki_heading=KI)
