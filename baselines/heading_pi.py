"""Leaderboard entry: a heading PI loop over the 3-D kinematics (a turn rate as a curvature command).

Its gains were chosen on tuning seeds by ``baselines/tune.py``: the table is in
``baselines/README.md``.
"""

from __future__ import annotations

from zoe_env.controllers import HeadingPI

TRACKS = ("path_following",)  # it steers by the heading error
KP = 1.0  # 1/s, the best of its tuning table
KI = 0.0  # 1/s²


def make_policy(observation_space, action_space):
    """Return the heading PI loop at the tuned gains, on the 3-D controller, at 20 Hz."""
    return HeadingPI(dt=0.05, kp_heading=KP, ki_heading=KI)
