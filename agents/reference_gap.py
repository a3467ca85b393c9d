"""Does the score reward's reference stand for the board's? Measured on tuning seeds.

``python agents/reference_gap.py RUN [RUN ...] [--per-stratum 2] [--json FILE]`` drives each
trained residual agent (a ``zoe train`` folder) over heading-v1's strata rebuilt on tuning seeds
(``TUNING_BASES["agents"]``, the seeds ``agents/evaluate_agents.py`` scores on) and scores every
episode twice from the same run:

* against the board's reference: the agent's own run of the seed on flat ground, closed loop
  (``zoe leaderboard`` and ``evaluate_agents.py`` score this);
* against the score reward's reference (``zoe_env.residual.ScoreShaping``, the last step of a
  training episode): the run's own corrections replayed, open loop, over the base on the same
  flat ground.

It prints, per agent, both means, their paired difference and the mean |correction| (in [0, 1])
in the run and in its flat reference run.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np


def _episodes(per_stratum: int) -> list[tuple[str, str, dict[str, Any], int]]:
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    return on_tuning_seeds(load_suite(), TUNING_BASES["agents"], per_stratum).jobs()


def measure_one(job: tuple[str, tuple[str, str, dict[str, Any], int]]) -> dict[str, Any]:
    """Return one episode's board score, replay score and mean corrections (points, [0, 1])."""
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.leaderboard.scoring import score_episode
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.residual import ResidualPolicy, ScoreShaping
    from zoe_env.rollout import run_episode

    folder, (stratum, env_id, kwargs, seed) = job
    rule = load_suite().rule
    env = gym.make(env_id, **{**kwargs, "track": "feedforward"}).unwrapped
    agent = ResidualPolicy.load(folder, dt=env.dt)
    corrections: list[np.ndarray] = []
    predict = agent.model.predict

    def recorded(x: Any, deterministic: bool = True) -> Any:
        c, s = predict(x, deterministic=deterministic)
        corrections.append(np.asarray(c, dtype=np.float32).reshape(-1))
        return c, s

    agent.model.predict = recorded
    run = run_episode(env, agent, seed)
    in_run = list(corrections)
    corrections.clear()
    ref = run_episode(env, agent, seed, reference=True)
    in_ref = list(corrections)
    board = score_episode(rule, "feedforward", run.as_dict(), ref.as_dict())
    # the score reward's reference, as training computes it: the run's corrections replayed over the base
    shaping = ScoreShaping(env, agent.config, env.dt)
    shaping.start(seed, env)
    _, _, replayed = shaping.replay(in_run)
    replay = score_episode(rule, "feedforward", run.as_dict(), replayed)
    env.close()
    return {
        "agent": folder,
        "stratum": stratum,
        "seed": seed,
        "board": 100.0 * board.score,
        "replay": 100.0 * replay.score,
        "correction_run": float(np.mean(np.abs(in_run))) if in_run else 0.0,
        "correction_reference": float(np.mean(np.abs(in_ref))) if in_ref else 0.0,
        "heading_run_deg": run.final_heading_error_deg,
        "heading_own_reference_deg": ref.final_heading_error_deg,
        "heading_replayed_reference_deg": replayed["final_heading_error_deg"],
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Return per agent the mean over strata of each score and their paired difference."""
    from zoe_env.leaderboard.scoring import mean_over_strata

    out = {}
    for agent in dict.fromkeys(r["agent"] for r in rows):
        mine = [r for r in rows if r["agent"] == agent]
        labels = [r["stratum"] for r in mine]
        board = np.array([r["board"] for r in mine]) / 100.0
        replay = np.array([r["replay"] for r in mine]) / 100.0
        out[agent] = {
            "episodes": len(mine),
            "board": float(mean_over_strata(board, labels)),
            "replay": float(mean_over_strata(replay, labels)),
            "replay_minus_board": float(mean_over_strata(replay - board, labels)),
            "correction_run": float(np.mean([r["correction_run"] for r in mine])),
            "correction_reference": float(np.mean([r["correction_reference"] for r in mine])),
        }
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Measure every agent named; print the table and write the JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="zoe train folders")
    p.add_argument("--per-stratum", type=int, default=2)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json")
    args = p.parse_args(argv)
    episodes = _episodes(args.per_stratum)
    jobs = [(run, ep) for run in args.runs for ep in episodes]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(measure_one, jobs))
    out = {"per_stratum": args.per_stratum, "agents": summarise(rows), "episodes": rows}
    print(
        "| agent | episodes | score, own reference (the board's) | score, replayed reference (the "
        "reward's) | replayed - own | mean \\|correction\\|, run | mean \\|correction\\|, its reference |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for agent, a in out["agents"].items():
        print(
            f"| `{agent}` | {a['episodes']} | {a['board']:.1f} | {a['replay']:.1f} | "
            f"{a['replay_minus_board']:+.1f} | {a['correction_run']:.2f} | {a['correction_reference']:.2f} |"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
