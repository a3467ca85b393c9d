"""What the rover's sensing costs kinematic_3d on the feedforward track, and which part of it.

``python agents/sensing_headroom.py [--per-stratum 3] [--workers 2] [--json agents/sensing_headroom.json]``
scores kinematic_3d (its tuned gains, ``baselines/kinematic_3d.py``) on heading-v1's strata
rebuilt on tuning seeds under six sensing configurations, each episode against its own
reference run under the same sensing, as the leaderboard scores it:

* ``rover``: the v1 ids' default (``zoe_env.sensors.PROFILES["rover"]``);
* ``rover, true dh``: the same, with Δh_robot the simulator's truth instead of inferred from roll;
* ``rover, exact encoders``: the same, with the steer and axle-roll encoders' calibration offsets
  and quantisation removed (Δh inferred from roll as on the rover);
* ``rover, exact attitude``: the same, with the IMU's roll and pitch exact;
* ``rover, exact wheels``: the same, with the wheel encoders unquantised and odometry's rolling
  radius exact;
* ``ideal``: every sensor exact (the paper's simulation).

It prints each configuration's score and its paired difference from ``rover`` with the
leaderboard's stratified bootstrap CI (:func:`zoe_env.leaderboard.scoring.compare`): where the
points that sensing costs are, and so where a learned estimate could win them back.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

SENSING: dict[str, Any] = {
    "rover": "rover",
    "rover, true dh": {"profile": "rover", "dh_robot": "truth"},
    "rover, exact encoders": {
        "profile": "rover",
        "steer_offset": 0.0,
        "roll_offset": 0.0,
        "steer_resolution": 0.0,
        "roll_resolution": 0.0,
    },
    "rover, exact attitude": {"profile": "rover", "attitude_noise": 0.0},
    "rover, exact wheels": {"profile": "rover", "wheel_counts": 0, "odometry_scale": 0.0},
    "ideal": "ideal",
}
TRACK = "feedforward"


def _episodes(per_stratum: int) -> list[tuple[str, str, dict[str, Any], int]]:
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    return on_tuning_seeds(load_suite(), TUNING_BASES["sensing_headroom"], per_stratum).jobs()


def score_one(job: tuple[str, tuple[str, str, dict[str, Any], int]]) -> dict[str, Any]:
    """Return one episode's score (points) under one sensing configuration."""
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.leaderboard.entries import load_baseline
    from zoe_env.leaderboard.scoring import score_episode
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.rollout import run_episode

    name, (stratum, env_id, kwargs, seed) = job
    module = load_baseline("kinematic_3d")
    env = gym.make(env_id, track=TRACK, sensing=SENSING[name], **kwargs)
    policy = module.make_policy(env.observation_space, env.action_space, control_period=env.unwrapped.dt)
    run = run_episode(env, policy, seed)
    ref = run_episode(env, policy, seed, reference=True)
    env.close()
    score = score_episode(load_suite().rule, TRACK, run.as_dict(), ref.as_dict()).score
    return {"sensing": name, "stratum": stratum, "seed": seed, "score": 100.0 * score}


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return each configuration's score and its paired difference from ``rover`` with its CI."""
    from zoe_env.leaderboard.scoring import compare
    from zoe_env.leaderboard.suite import load_suite

    order = sorted({(r["stratum"], r["seed"]) for r in rows})
    labels = [stratum for stratum, _ in order]
    by_key = {(r["sensing"], r["stratum"], r["seed"]): r["score"] for r in rows}
    entries = {name: np.array([by_key[(name, *k)] for k in order]) / 100.0 for name in SENSING}
    scores, pairs = compare(entries, labels, load_suite().rule)
    out = []
    for name in SENSING:
        row: dict[str, Any] = {"sensing": name, "score": scores[name].score, "ci": scores[name].ci}
        for c in pairs:
            if {c.a, c.b} == {name, "rover"}:
                sign = 1.0 if c.a == name else -1.0
                low, high = sorted((sign * c.ci[0], sign * c.ci[1]))
                row["vs_rover"] = {"diff": sign * c.diff, "ci": [low, high]}
        out.append(row)
    return out


def markdown(table: list[dict[str, Any]], episodes: int) -> str:
    """Return the table as agents/README.md shows it."""
    lines = [
        f"| sensing ({episodes} tuning episodes) | kinematic_3d's score [95 % CI] "
        "| minus rover's [paired 95 % CI] |",
        "|---|---:|---:|",
    ]
    for r in table:
        vs = r.get("vs_rover")
        diff = "—" if vs is None else f"{vs['diff']:+.1f} [{vs['ci'][0]:+.1f}, {vs['ci'][1]:+.1f}]"
        lines.append(f"| {r['sensing']} | {r['score']:.1f} [{r['ci'][0]:.1f}, {r['ci'][1]:.1f}] | {diff} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-stratum", type=int, default=3, help="tuning episodes a stratum (8 strata)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", metavar="PATH", help="write every episode and the table as JSON")
    args = p.parse_args(argv)
    episodes = _episodes(args.per_stratum)
    jobs = [(name, ep) for name in SENSING for ep in episodes]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(score_one, jobs))
    table = summarise(rows)
    print(markdown(table, len(episodes)))
    if args.json:
        Path(args.json).write_text(json.dumps({"table": table, "episodes": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
