"""How large a trained agent's deterministic correction is, on flat and on rough ground.

``python agents/inspect_correction.py RUN [RUN ...]``: each agent drives two tuning episodes
(seeds 100,010 and 100,011) of ``ZoeFlat-v1`` and of ``ZoeRough-v1`` on its own track, for 12 s
each, and the mean, spread and mean magnitude of its correction u (in [-1, 1], before the
config's scale) are printed.
"""

from __future__ import annotations

import sys

import numpy as np

SEEDS = (100010, 100011)  # tuning seeds, outside the validation block 100,000-100,007
STEPS = 240  # 12 s at 20 Hz, the training episodes' length


def corrections(run: str, env_id: str) -> np.ndarray:
    """Return the agent's correction at every step of its episodes on ``env_id``."""
    import gymnasium as gym

    import zoe_env  # noqa: F401  (registers the ids)
    from zoe_env.residual import ResidualPolicy

    policy = ResidualPolicy.load(run)
    out = []
    for seed in SEEDS:
        env = gym.make(env_id, track=policy.config.track)
        obs, _ = env.reset(seed=seed)
        for step in range(STEPS):
            seen = policy.residual.start(obs) if step == 0 else policy.residual.next(obs)
            x = seen if policy.stats is None else policy.stats.normalize_obs(seen)
            u, _ = policy.model.predict(x, deterministic=True)
            out.append(float(np.asarray(u).ravel()[0]))
            obs, _, terminated, truncated, _ = env.step(policy.residual.act(u))
            if terminated or truncated:
                break
        env.close()
    return np.asarray(out)


def main(argv: list[str] | None = None) -> None:
    """Print the corrections' statistics, one line per agent and terrain."""
    runs = sys.argv[1:] if argv is None else argv
    if not runs:
        raise SystemExit(__doc__)
    for run in runs:
        for env_id in ("ZoeFlat-v1", "ZoeRough-v1"):
            u = corrections(run, env_id)
            print(
                f"{run} {env_id}: u mean {u.mean():+.3f}, std {u.std():.3f}, mean |u| {np.abs(u).mean():.3f} "
                f"({u.size} steps)"
            )


if __name__ == "__main__":
    main()
