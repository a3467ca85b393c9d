"""The driving task: a commanded straight line or arc, its errors, reward terms and ends.

Pure numpy. Positions are in MuJoCo's world frame (x forward at the start, y left); the
path starts at the rover's start position, tangent to +x. Heading error is the paper's
measure: the body yaw against the path tangent's direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ArcPath", "PathErrors", "RewardWeights", "reward_terms", "wrap_angle"]


def wrap_angle(angle: float) -> float:
    """Return ``angle`` wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class PathErrors:
    """Where the rover stands against its path."""

    progress: float  # m travelled along the path
    cross_track: float  # m, > 0 = left of the path
    tangent_yaw: float  # rad, the path's direction here
    heading_error: float  # rad, yaw minus the tangent's direction, wrapped


class ArcPath:
    """A path of constant curvature 1/``turn_radius`` (±inf: a straight line) from (x0, y0) along +x.

    ``turn_radius`` > 0 turns left (the centre at y0 + R), as in the paper (R̃ > 0 CCW).
    Progress is unwrapped, so arcs longer than half a turn keep counting.
    """

    def __init__(self, x0: float, y0: float, turn_radius: float) -> None:
        if math.isnan(turn_radius) or turn_radius == 0.0:
            raise ValueError(f"turn_radius must be non-zero (±inf = straight), got {turn_radius!r}")
        self.x0, self.y0 = float(x0), float(y0)
        self.turn_radius = float(turn_radius)
        self.curvature = 0.0 if math.isinf(turn_radius) else 1.0 / turn_radius
        self._angle = -math.pi / 2 if turn_radius > 0 else math.pi / 2  # start angle seen from the centre
        self._unwrapped = 0.0

    def reset(self) -> None:
        """Forget the unwrapped progress (start of an episode)."""
        self._unwrapped = 0.0
        self._angle = -math.pi / 2 if self.turn_radius > 0 else math.pi / 2

    def errors(self, x: float, y: float, yaw: float) -> PathErrors:
        """Return progress, cross-track and heading error of a rover at (x, y) with ``yaw``."""
        if self.curvature == 0.0:
            return PathErrors(x - self.x0, y - self.y0, 0.0, wrap_angle(yaw))
        r = self.turn_radius
        cx, cy = self.x0, self.y0 + r
        angle = math.atan2(y - cy, x - cx)
        self._unwrapped += wrap_angle(angle - self._angle)
        self._angle = angle
        direction = 1.0 if r > 0 else -1.0
        distance = math.hypot(x - cx, y - cy)
        tangent = angle + direction * math.pi / 2
        progress = abs(r) * self._unwrapped * direction
        cross = direction * (abs(r) - distance)
        return PathErrors(progress, cross, wrap_angle(tangent), wrap_angle(yaw - tangent))


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (each term is reported in ``info``; they sum to the reward)."""

    progress: float = 10.0  # per m of progress along the path
    heading: float = 1.0  # per rad of |heading error|, per control step
    cross_track: float = 0.5  # per m of |cross-track error|, per control step
    action_rate: float = 0.05  # per unit² of the change of the scaled action, per control step
    fall: float = 10.0  # once, when the episode ends by rollover or leaving the map


def reward_terms(
    weights: RewardWeights,
    progress_delta: float,
    heading_error: float,
    cross_track: float,
    action_change_sq: float,
    fell: bool,
) -> dict[str, float]:
    """Return the reward terms of one control step; the reward is their sum."""
    return {
        "reward_progress": weights.progress * progress_delta,
        "reward_heading": -weights.heading * abs(heading_error),
        "reward_cross_track": -weights.cross_track * abs(cross_track),
        "reward_action_rate": -weights.action_rate * action_change_sq,
        "reward_fall": -weights.fall if fell else 0.0,
    }
