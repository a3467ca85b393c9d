"""Does a training return rank episodes as the leaderboard's score does? Measured on tuning seeds.

``python agents/reward_vs_score.py [--per-stratum 3] [--workers 2] [--json agents/reward_vs_score.json]``
drives, on each track, the shipped hyperparameter file's residual env (its base, mode, scale and
costs) over heading-v1's strata rebuilt on tuning seeds, with three correction policies: none
(the base itself); random (uniform in [-1, 1] each step, the same sequence for an episode's run
and its reference run: open loop); and feedback (tanh of a random linear map of what the agent
sees, drawn per episode: closed loop, so its reference run differs from a replay of its
corrections, as a learned agent's does). For every episode it records

* the training return under the env's own reward (``reward = "env"``: the heading, progress and
  cross-track terms against the commanded path) and under the score reward (``reward = "score"``,
  :class:`zoe_env.residual.ScoreShaping`), each with the file's correction costs;
* the leaderboard's per-episode score of the corrected controller, from its own run and its own
  reference run, as ``zoe leaderboard`` computes it;

and prints Spearman's rank correlation of each return with the score, per policy and pooled.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
CONFS = {"feedforward": "sac", "path_following": "sac_path_following"}
POLICIES = ("base", "random", "feedback")


def _episodes(per_stratum: int) -> list[tuple[str, str, dict[str, Any], int]]:
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    return on_tuning_seeds(load_suite(), TUNING_BASES["reward_check"], per_stratum).jobs()


def _residual_kwargs(track: str) -> dict[str, Any]:
    if str(HERE) not in sys.path:  # once a worker: every episode's job asks
        sys.path.insert(0, str(HERE))
    from train_residual import conf_path, load_hyperparams, residual_kwargs

    return residual_kwargs(load_hyperparams(conf_path(CONFS[track]), "ZoeRough-v1"))


def _drive(env: Any, seed: int, policy: str, reference: bool) -> tuple[float, float, float, dict[str, Any]]:
    """Drive one episode; return the returns with the wrapper's reward, with the env's (both with
    the correction costs) and the correction costs alone, and the last step's info."""
    rng = np.random.default_rng(seed)
    options = {"reference": True} if reference else None
    obs, _ = env.reset(seed=seed, options=options)
    shape = env.action_space.shape
    gain = rng.normal(0.0, 0.05, (shape[0], obs.size))  # the feedback policy's map (assumed spread)
    total = total_env = total_costs = 0.0
    while True:
        if policy == "random":
            action = rng.uniform(-1.0, 1.0, shape).astype(np.float32)
        elif policy == "feedback":
            action = np.tanh(gain @ obs).astype(np.float32)
        else:
            action = np.zeros(shape, np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        costs = info["reward_correction"] + info["reward_correction_rate"]
        total_env += float(info.get("reward_env", float(reward) - costs)) + costs
        total_costs += costs
        if terminated or truncated:
            return total, total_env, total_costs, info


def measure_one(
    job: tuple[str, str, tuple[str, str, dict[str, Any], int]], correction_cost: float | None = None
) -> dict[str, Any]:
    """Return one episode's two training returns and its leaderboard score."""
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.leaderboard.scoring import score_episode
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.residual import ResidualAction
    from zoe_env.rollout import summarise

    track, policy, (stratum, env_id, kwargs, seed) = job
    wrapper = _residual_kwargs(track)
    if correction_cost is not None:
        wrapper["correction_cost"] = correction_cost
    scored = ResidualAction(gym.make(env_id, track=track, **kwargs), **{**wrapper, "reward": "score"})
    plain = ResidualAction(gym.make(env_id, track=track, **kwargs), **{**wrapper, "reward": "env"})
    score_return, env_return, costs, info = _drive(scored, seed, policy, False)
    _, _, _, ref_info = _drive(plain, seed, policy, True)  # the corrected controller's own reference
    run = summarise(seed, info["metrics"], 0.0, False, None).as_dict()
    ref = summarise(seed, ref_info["metrics"], 0.0, True, None).as_dict()
    score = score_episode(load_suite().rule, track, run, ref).score
    scored.close()
    plain.close()
    return {
        "track": track,
        "policy": policy,
        "stratum": stratum,
        "seed": seed,
        "score": 100.0 * score,
        "return_score": score_return,
        "return_env": env_return,
        "correction_costs": costs,
    }


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return Spearman's rho of each return with the score, per track and policy, and pooled."""
    from scipy.stats import spearmanr

    out = []
    for track in CONFS:
        for policy in (*POLICIES, "pooled"):
            mine = [r for r in rows if r["track"] == track and (policy == "pooled" or r["policy"] == policy)]
            if len(mine) < 3:
                continue
            score = [r["score"] for r in mine]
            out.append(
                {
                    "track": track,
                    "policy": policy,
                    "episodes": len(mine),
                    "rho_env": float(spearmanr([r["return_env"] for r in mine], score).statistic),
                    "rho_score": float(spearmanr([r["return_score"] for r in mine], score).statistic),
                    "rho_score_uncosted": float(
                        spearmanr([r["return_score"] - r["correction_costs"] for r in mine], score).statistic
                    ),
                }
            )
    return out


def markdown(table: list[dict[str, Any]]) -> str:
    """Return the table as agents/README.md shows it."""
    lines = [
        "| track | corrections | episodes | Spearman: env reward's return "
        "| Spearman: score reward's return | the same without the correction costs |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in table:
        lines.append(
            f"| {r['track']} | {r['policy']} | {r['episodes']} | {r['rho_env']:.2f} | {r['rho_score']:.2f} "
            f"| {r['rho_score_uncosted']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-stratum", type=int, default=3, help="tuning episodes a stratum (8 strata)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--correction-cost", type=float, help="instead of the files' (v1's was 1.0)")
    p.add_argument("--json", metavar="PATH", help="write every episode and the table as JSON")
    args = p.parse_args(argv)
    jobs = [(t, pol, ep) for t in CONFS for pol in POLICIES for ep in _episodes(args.per_stratum)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(measure_one, jobs, [args.correction_cost] * len(jobs)))
    table = summarise(rows)
    print(markdown(table))
    if args.json:
        Path(args.json).write_text(json.dumps({"table": table, "episodes": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
