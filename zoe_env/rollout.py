"""The one episode runner: drive a policy through one episode and return the task's metrics.

The leaderboard's workers, ``zoe reproduce``, ``zoe run`` and the fidelity runs all drive their
episodes through :func:`run_episode`; the metrics themselves are the task's
(:meth:`zoe_env.task.DrivingTask.metrics`), measured on the truth where the backend has it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["EpisodeSummary", "Policy", "run_episode"]


class Policy(Protocol):
    """What :func:`run_episode` drives: stable-baselines3's ``predict`` (a controller, an SB3
    model, a residual agent, a submission's policy)."""

    def predict(
        self,
        observation: Any,
        /,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[Any, Any]:
        """Return the action for ``observation`` and the policy's next state."""
        ...


@dataclass(frozen=True)
class EpisodeSummary:
    """One episode's metrics (angles in degrees, lengths in metres, energy in joules)."""

    seed: int
    reference: bool  # the episode's reference run: the terrain removed
    completed: bool
    failure: str | None  # None, or one of zoe_env.task.FAILURES
    reason: str | None  # a backend's fault in words (physics_error, link_lost)
    final_heading_error_deg: float  # at the end, against the path tangent (A19)
    mean_abs_heading_error_deg: float
    max_abs_heading_error_deg: float
    final_cross_track_m: float
    rms_cross_track_m: float
    max_cross_track_m: float
    progress_m: float
    time_s: float
    steps: int
    mean_speed_m_s: float
    energy_j: float | None
    energy_per_metre_j: float | None
    action_smoothness: float  # mean squared step-to-step change of the scaled action, per wheel
    total_reward: float

    def as_dict(self) -> dict[str, Any]:
        """Return the summary as a plain dict."""
        return asdict(self)


def summarise(
    seed: int, metrics: dict[str, Any], total_reward: float, reference: bool, reason: str | None
) -> EpisodeSummary:
    """Return the :class:`EpisodeSummary` of a task's ``info["metrics"]``."""
    deg = math.degrees
    return EpisodeSummary(
        seed=seed,
        reference=reference,
        completed=bool(metrics["completed"]),
        failure=metrics["failure"],
        reason=reason,
        final_heading_error_deg=deg(metrics["final_heading_error"]),
        mean_abs_heading_error_deg=deg(metrics["mean_abs_heading_error"]),
        max_abs_heading_error_deg=deg(metrics["max_abs_heading_error"]),
        final_cross_track_m=float(metrics["final_cross_track_error"]),
        rms_cross_track_m=float(metrics["rms_cross_track_error"]),
        max_cross_track_m=float(metrics["max_abs_cross_track_error"]),
        progress_m=float(metrics["progress"]),
        time_s=float(metrics["time"]),
        steps=int(metrics["steps"]),
        mean_speed_m_s=float(metrics["mean_speed"]),
        energy_j=metrics["energy"],
        energy_per_metre_j=metrics["energy_per_metre"],
        action_smoothness=float(metrics["action_smoothness"]),
        total_reward=float(total_reward),
    )


def run_episode(
    env: Any,
    policy: Policy,
    seed: int,
    reference: bool = False,
    on_step: Callable[[dict[str, Any], Any, Any], None] | None = None,
    on_reset: Callable[[dict[str, Any], Any], None] | None = None,
    max_steps: int = 1_000_000,
) -> EpisodeSummary:
    """Drive ``policy`` (SB3's ``predict``) through one episode of ``env`` from ``seed``.

    ``reference`` runs the episode's reference (the terrain removed). ``on_step(info, obs,
    action)`` is called after every step with that step's ``info``, the observation it returned
    and the action that produced it; ``on_reset(info, obs)`` once with the reset's.
    """
    options = {"reference": True} if reference else None
    obs, info = env.reset(seed=seed, options=options)
    if on_reset is not None:
        on_reset(info, obs)
    total = 0.0
    for steps in range(1, max_steps + 1):
        action, _ = policy.predict(obs, episode_start=np.array([steps == 1]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if on_step is not None:
            on_step(info, obs, action)
        if terminated or truncated:
            break
    else:
        raise RuntimeError(f"the episode of seed {seed} did not end within {max_steps} steps")
    failure = info.get("failure")
    reason = info.get(failure) if isinstance(failure, str) and isinstance(info.get(failure), str) else None
    return summarise(seed, info["metrics"], total, reference, reason)
