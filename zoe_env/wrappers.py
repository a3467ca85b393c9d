"""Gymnasium wrappers: ``ResidualAction`` learns corrections on top of a base controller."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = ["RESIDUAL_MODES", "ResidualAction", "dead_zone", "residual_action"]

# how a correction combines with the base action:
#   "add": base + scale x correction: a fixed authority, the same at every speed
#   "mul": base x (1 + scale x correction): each wheel's rate scaled by up to ±scale, so the
#          authority follows the base's speed (a turn needs a wheel-speed *ratio*: at 0.15 m/s on
#          the paper's ramp an additive 0.1 is as large as the whole command), and a rover the base
#          holds at rest stays at rest
RESIDUAL_MODES = ("add", "mul")


def _check_mode(mode: str) -> str:
    if mode not in RESIDUAL_MODES:
        raise ValueError(f"mode must be one of {RESIDUAL_MODES}, got {mode!r}")
    return mode


def _check_deadband(deadband: float) -> float:
    if not (np.isfinite(deadband) and 0.0 <= deadband < 1.0):
        raise ValueError(f"deadband must be a number in [0, 1), got {deadband!r}")
    return float(deadband)


def dead_zone(correction: Any, deadband: float) -> NDArray[np.float32]:
    """Return ``sign(c) x max(|c| - deadband, 0) / (1 - deadband)`` of each correction c in [-1, 1].

    Corrections within ``deadband`` of zero become exactly zero, so that "leave the base alone" is
    an action an agent can take: a squashed Gaussian's mean is never exactly 0, and left and
    right wheels 0.1 % apart turn Zoë, by differential-drive kinematics, at 2 x 0.001 x 0.15 m/s
    / B (1.64 m) = 1.8e-4 rad/s: 0.6° over the paper's ramp run (9 m at 0.15 m/s, 60 s). The
    rest is stretched back onto the full range. ``deadband=0`` returns the correction unchanged.
    """
    c: NDArray[np.float32] = np.asarray(correction, dtype=np.float32)
    if deadband == 0.0:
        return c
    d = np.float32(deadband)
    out: NDArray[np.float32] = (
        np.sign(c) * np.maximum(np.abs(c) - d, np.float32(0.0)) / (np.float32(1.0) - d)
    ).astype(np.float32)
    return out


def residual_action(
    base: Any, correction: Any, scale: float, mode: str = "add", deadband: float = 0.0
) -> NDArray[np.float32]:
    """Return the base action corrected by ``mode`` (see ``RESIDUAL_MODES``), clipped to [-1, 1], in float32.

    The correction passes :func:`dead_zone` first. The same function runs in training
    (:class:`ResidualAction`) and on the leaderboard. A zero correction (or one within the
    deadband) returns the base action itself, bit for bit (``-0.0`` included), so that a zero
    residual drives exactly as its base policy.
    """
    _check_mode(mode)
    b: NDArray[np.float32] = np.asarray(base, dtype=np.float32)
    c = dead_zone(correction, _check_deadband(deadband))
    if not np.any(c != 0.0):
        return b
    scaled = np.float32(scale) * c
    combined = b + scaled if mode == "add" else b * (np.float32(1.0) + scaled)
    out: NDArray[np.float32] = np.clip(combined, -1.0, 1.0).astype(np.float32)
    return out


class ResidualAction(
    gym.Wrapper[NDArray[np.float64], NDArray[np.float32], NDArray[np.float64], NDArray[np.float32]]
):
    """Apply ``action = clip(base(obs) + scale * agent_action, -1, 1)`` (``mode="add"``), or
    ``clip(base(obs) * (1 + scale * agent_action), -1, 1)`` (``mode="mul"``; see ``RESIDUAL_MODES``).

    ``base_policy`` is anything with SB3's ``predict`` (e.g. :class:`zoe_env.controllers.Kinematic3D`);
    it sees the env's own observation and keeps its state across steps (reset at episode start).
    With ``append_base_action`` the agent's observation is the env's plus the base action (4 more
    values in [-1, 1]). With a zero agent action the env behaves exactly as under the base policy.
    ``correction_cost`` > 0 subtracts ``correction_cost x |scale x agent action|²`` from each reward
    (reported as ``info["reward_correction"]``): the residual then pays for every departure from
    its base, which gives it a reason to stay near zero where the base is already right.
    ``deadband`` (in [0, 1)) passes each agent action through :func:`dead_zone` first; the cost is
    on what remains.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        base_policy: Any,
        scale: float = 0.1,
        append_base_action: bool = True,
        correction_cost: float = 0.0,
        mode: str = "add",
        deadband: float = 0.0,
    ) -> None:
        super().__init__(env)
        self.deadband = _check_deadband(deadband)
        self.mode = _check_mode(mode)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
        if not (np.isfinite(correction_cost) and correction_cost >= 0):
            raise ValueError(f"correction_cost must be a finite number >= 0, got {correction_cost!r}")
        self.correction_cost = float(correction_cost)
        if not hasattr(base_policy, "predict"):
            raise TypeError("base_policy needs a predict(obs, state, episode_start, deterministic) method")
        self.base_policy = base_policy
        self.scale = float(scale)
        self.append_base_action = bool(append_base_action)
        inner = env.observation_space
        assert isinstance(inner, gym.spaces.Box)
        if self.append_base_action:
            low = np.concatenate([inner.low, -np.ones(4)])
            high = np.concatenate([inner.high, np.ones(4)])
            self.observation_space = gym.spaces.Box(low, high, dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self._base = np.zeros(4, dtype=np.float32)

    def _base_action(self, obs: NDArray[np.float64], start: bool) -> NDArray[np.float32]:
        action, _ = self.base_policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def _observe(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.append_base_action:
            return obs
        return np.concatenate([obs, self._base.astype(np.float64)])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the base policy; return the (augmented) observation."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._base = self._base_action(obs, True)
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Combine the scaled correction with the base action (``mode``) and step the env."""
        correction = np.asarray(action, dtype=np.float32)
        if correction.shape != (4,):
            raise ValueError(f"the residual action must have shape (4,), got {correction.shape}")
        if not np.all(np.isfinite(correction)):
            raise ValueError(f"the residual action must be finite, got {correction.tolist()}")
        applied = dead_zone(correction, self.deadband)  # once: for the action and for its cost
        combined = residual_action(self._base, applied, self.scale, self.mode)
        obs, reward, terminated, truncated, info = self.env.step(combined)
        info["base_action"] = self._base.copy()
        if self.correction_cost > 0.0:
            cost = -self.correction_cost * float(np.sum((self.scale * applied.astype(np.float64)) ** 2))
            info["reward_correction"] = cost
            reward = float(reward) + cost
        self._base = self._base_action(obs, False)
        return self._observe(obs), reward, terminated, truncated, info
