"""Run one episode of a policy and summarise its heading error (the paper's measure)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["EpisodeSummary", "run_episode"]


@dataclass(frozen=True)
class EpisodeSummary:
    """Heading and tracking figures of one episode (angles in degrees, lengths in metres)."""

    seed: int
    final_heading_error_deg: float  # at the episode's end, against the path tangent (A19)
    mean_abs_heading_error_deg: float
    max_abs_heading_error_deg: float
    final_cross_track_m: float
    rms_cross_track_m: float
    progress_m: float
    steps: int
    sim_time_s: float
    total_reward: float
    terminated: bool
    truncated: bool
    physics_error: str | None

    def as_dict(self) -> dict[str, Any]:
        """Return the summary as a plain dict."""
        return asdict(self)


def run_episode(
    env: Any,
    policy: Any,
    seed: int,
    on_step: Callable[[dict[str, Any], Any, Any], None] | None = None,
    max_steps: int = 1_000_000,
    on_reset: Callable[[dict[str, Any]], None] | None = None,
) -> EpisodeSummary:
    """Drive ``policy`` (SB3 ``predict`` interface) through one episode of ``env`` from ``seed``.

    ``on_step(info, obs, action)`` is called after every step with that step's ``info``, the
    observation it returned and the action that produced it (e.g. to record a video frame or
    a trace); ``on_reset(info)`` once with the reset's ``info``.
    """
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(info)
    heading, cross = [], []
    total = 0.0
    terminated = truncated = False
    steps = 0
    for steps in range(1, max_steps + 1):
        action, _ = policy.predict(obs, episode_start=np.array([steps == 1]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if "physics_error" not in info:
            heading.append(info["heading_error"])
            cross.append(info["cross_track_error"])
        if on_step is not None:
            on_step(info, obs, action)
        if terminated or truncated:
            break
    h = np.degrees(np.asarray(heading)) if heading else np.zeros(1)
    c = np.asarray(cross) if cross else np.zeros(1)
    return EpisodeSummary(
        seed=seed,
        final_heading_error_deg=float(h[-1]),
        mean_abs_heading_error_deg=float(np.mean(np.abs(h))),
        max_abs_heading_error_deg=float(np.max(np.abs(h))),
        final_cross_track_m=float(c[-1]),
        rms_cross_track_m=float(math.sqrt(np.mean(c**2))),
        progress_m=float(info.get("progress", 0.0)),
        steps=steps,
        sim_time_s=float(info.get("time", 0.0)),
        total_reward=total,
        terminated=bool(terminated),
        truncated=bool(truncated),
        physics_error=info.get("physics_error"),
    )
