"""Leaderboard entry: pure pursuit of a point on the path, commanding its curvature to the 3-D controller.

Its look-ahead was chosen on tuning seeds by ``baselines/tune.py``: the table is in
``baselines/README.md``.
"""

from __future__ import annotations

from zoe_env.controllers import PurePursuit
from zoe_env.interface import CONTROL_PERIOD

LEADERBOARD = "default"  # zoe leaderboard scores and publishes it ("more": with --all only)

TRACKS = ("path_following",)  # it steers by the heading and cross-track errors
LOOKAHEAD = 3.0  # m, the best of its tuning table


def make_policy(observation_space, action_space, control_period=CONTROL_PERIOD):
    """Return pure pursuit at the tuned look-ahead on the 3-D controller, every ``control_period`` s."""
    return PurePursuit(dt=control_period, lookahead=LOOKAHEAD)
