"""Choose the path trackers' gains on tuning seeds, by the suite's own path-following score.

``python baselines/tune.py [--per-stratum N] [--workers N]``. Every stratum of heading-v1 is
rebuilt on seeds of the tuning range (``SEED_RANGES["tuning"]``: never an evaluation seed), each
candidate gain drives every episode and its reference run, and the episodes are scored by the
suite's rule on the path-following track. The table it prints is recorded in
``baselines/README.md``, and each tracker's file keeps the gain it chose: the highest score.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

CANDIDATES: dict[str, list[dict[str, float]]] = {
    "PurePursuit": [{"lookahead": v} for v in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)],
    "Stanley": [{"gain": v} for v in (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0)],
    "HeadingPI": [
        {"kp_heading": kp, "ki_heading": ki} for kp in (0.2, 0.5, 1.0, 2.0, 4.0) for ki in (0.0, 0.05, 0.2)
    ],
}


def tuning_suite(per_stratum: int) -> Any:
    """Return heading-v1 with each stratum on ``per_stratum`` of the baselines' tuning seeds."""
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    return on_tuning_seeds(load_suite("heading-v1"), TUNING_BASES["baselines"], per_stratum)


def _episode(
    task: tuple[str, dict[str, float], str, dict[str, Any], int],
) -> float:
    """Return the episode's path-following score (``scoring.score_episode``)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env import controllers
    from zoe_env.leaderboard import scoring
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.rollout import run_episode

    cls_name, gains, env_id, kwargs, seed = task
    env = gym.make(env_id, **{**kwargs, "track": "path_following"}).unwrapped
    policy = getattr(controllers, cls_name)(dt=env.dt, **gains)
    run = run_episode(env, policy, seed)
    ref = run_episode(env, policy, seed, reference=True)
    return scoring.score_episode(load_suite().rule, "path_following", run.as_dict(), ref.as_dict()).score


def tune(
    per_stratum: int = 2, workers: int | None = None, only: dict[str, list[dict[str, float]]] | None = None
) -> dict[str, list[tuple[dict[str, float], float]]]:
    """Return, per tracker, each candidate's path-following score on the tuning suite (``only``: those)."""
    candidates = CANDIDATES if only is None else only
    from zoe_env.leaderboard import scoring

    suite = tuning_suite(per_stratum)
    episodes = [(s.name, c, seed) for s in suite.strata.values() for c, seed in s.episodes()]
    labels = [e[0] for e in episodes]
    tasks = [
        (cls, g, c.env_id, c.kwargs, seed)
        for cls, grid in candidates.items()
        for g in grid
        for _, c, seed in episodes
    ]
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        results = list(pool.map(_episode, tasks))
    out: dict[str, list[tuple[dict[str, float], float]]] = {}
    k = 0
    for cls, grid in candidates.items():
        for gains in grid:
            s = results[k : k + len(episodes)]
            k += len(episodes)
            score = scoring.compare({"x": np.asarray(s)}, labels, suite.rule)[0]["x"].score
            out.setdefault(cls, []).append((gains, score))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the tuning and print each tracker's table and choice."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-stratum", type=int, default=2, help="tuning seeds per stratum (default 2)")
    p.add_argument("--workers", type=int, help="processes (default: all cores)")
    p.add_argument(
        "--new", metavar="JSON", help='only these candidates, e.g. \'{"Stanley": [{"gain": 0.1}]}\''
    )
    args = p.parse_args(argv)
    only = json.loads(args.new) if args.new else None
    for cls, rows in tune(args.per_stratum, args.workers, only).items():
        print(f"{cls}: path-following score on {args.per_stratum} tuning seeds per stratum")
        for gains, score in rows:
            print(f"  {gains}: {score:.1f}")
        best = max(rows, key=lambda r: r[1])
        print(f"  chosen: {best[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
