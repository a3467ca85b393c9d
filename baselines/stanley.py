"""Leaderboard entry: the Stanley law, its steer angle commanded as a curvature to the 3-D controller.

Its gain was chosen on tuning seeds by ``baselines/tune.py``: the table is in
``baselines/README.md``.
"""

from __future__ import annotations

from zoe_env.controllers import Stanley
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "default"  # zoe leaderboard scores and publishes it ("more": with --all only)

TRACKS = ("path_following",)  # it steers by the heading and cross-track errors
GAIN = 0.05  # 1/s, the best of its tuning table


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return the Stanley law at the tuned gain on the 3-D controller, every ``control_period`` s."""
    return Stanley(dt=control_period, gain=GAIN)
