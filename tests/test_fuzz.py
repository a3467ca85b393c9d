"""Fuzzing: 1000 random-action episodes over 50 seeds and the extreme terrain presets."""

from __future__ import annotations

import numpy as np

from zoe_env.env import ZoeEnv

EXTREME = ("rough_extreme", "step_high", "cross_slope_steep", "ramp_left", "ramp_right")
NOMINAL = ("rough", "flat", "step", "cross_slope")


def _fuzz(preset: str, episodes: int, seeds: int, rng: np.random.Generator) -> dict[str, int]:
    env = ZoeEnv(terrain=preset, episode={"max_time": 1.0})  # 20 control steps an episode
    counts = {"episodes": 0, "physics_errors": 0, "steps": 0}
    for k in range(episodes):
        obs, info = env.reset(seed=k % seeds)
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        done = False
        while not done:
            # wide actions, some far out of range, to reach the clipping path too
            action = (rng.uniform(-1.5, 1.5, 4) * rng.choice([1.0, 4.0])).astype(np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            counts["steps"] += 1
            assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
            assert np.isfinite(reward)
            assert all(np.all(np.isfinite(v)) for v in info.values() if isinstance(v, float | np.ndarray))
            if info["failure"] == "physics_error":
                assert truncated and info["physics_error"].startswith("MuJoCo warning")
                counts["physics_errors"] += 1
            done = terminated or truncated
        counts["episodes"] += 1
    env.close()
    return counts


def test_random_actions_never_crash_or_go_non_finite():
    rng = np.random.default_rng(2024)
    total = 0
    for preset in EXTREME:
        counts = _fuzz(preset, episodes=160, seeds=50, rng=rng)
        total += counts["episodes"]
    for preset in NOMINAL:
        counts = _fuzz(preset, episodes=50, seeds=50, rng=rng)
        assert counts["physics_errors"] == 0, preset  # the nominal presets raise no MuJoCo warning
        total += counts["episodes"]
    assert total == 1000
