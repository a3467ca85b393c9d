"""Which sensing numbers decide a ranking: kinematic_3d and pure pursuit with each number halved and doubled.

``python benchmarks/sensing_sensitivity.py [--per-stratum N] [--workers N]``. Each number of the
``rover`` profile (``zoe_env.sensors.PROFILES``) is scaled by 0.5 and by 2 in turn, the others kept,
and both controllers drive heading-v1's strata rebuilt on tuning seeds (each episode against its
reference run, as the leaderboard scores them): kinematic_3d on the feedforward track, pure pursuit
(the baseline's tuned look-ahead) on the path-following track. The table goes to
``docs/sensing.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

NUMBERS = (
    "attitude_noise",
    "gyro_noise_density",
    "gyro_bias",
    "gyro_bias_walk",
    "steer_offset",
    "steer_resolution",
    "roll_offset",
    "roll_resolution",
    "wheel_counts",
    "odometry_scale",
)
FACTORS = (0.5, 2.0)


def _sensing(name: str | None, factor: float) -> dict[str, Any]:
    from zoe_env.sensors import PROFILES

    rover = PROFILES["rover"]
    if name is None:
        return {"profile": "rover"}
    value = getattr(rover, name)
    # counts per revolution: halving the resolution's step is doubling the counts
    scaled = round(value / factor) if name == "wheel_counts" else value * factor
    return {"profile": "rover", name: scaled}


def episodes_of(episodes: list[Any]) -> list[list[Any]]:
    """Return (stratum, case, seed) of each episode as JSON can hold them."""
    return [[st, c.name, seed] for st, c, seed in episodes]


def _episode(
    task: tuple[str, str, dict[str, Any], str, dict[str, Any], int],
) -> tuple[float | None, float | None, float]:
    """Return (|final heading error against the reference run| (deg) or None, the run's RMS
    cross-track (m) or None, the episode's score): ``scoring.score_episode``'s."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.leaderboard import scoring
    from zoe_env.leaderboard.entries import load_baseline
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.rollout import run_episode

    controller, track, sensing, env_id, kwargs, seed = task
    env = gym.make(env_id, **{**kwargs, "track": track, "sensing": sensing}).unwrapped
    module = load_baseline(controller)
    policy = module.make_policy(env.observation_space, env.action_space, control_period=env.dt)
    run = run_episode(env, policy, seed)
    ref = run_episode(env, policy, seed, reference=True)
    scored = scoring.score_episode(load_suite().rule, track, run.as_dict(), ref.as_dict())
    return scored.heading_error_deg, scored.rms_cross_track_m, scored.score


def study(
    per_stratum: int = 3, workers: int | None = None, raw: str | None = None
) -> dict[str, dict[str, Any]]:
    """Return each (number, factor)'s (score, change from nominal, its paired CI) per controller.

    The key "nominal" is the profile itself (no change, no CI).
    """
    from zoe_env.leaderboard import scoring
    from zoe_env.leaderboard.suite import TUNING_BASES, load_suite, on_tuning_seeds

    suite = on_tuning_seeds(load_suite("heading-v1"), TUNING_BASES["sensing"], per_stratum)
    episodes = [(s.name, c, seed) for s in suite.strata.values() for c, seed in s.episodes()]
    labels = [e[0] for e in episodes]
    variants = [("nominal", None, 1.0)] + [(f"{n} x{f:g}", n, f) for n in NUMBERS for f in FACTORS]
    controllers = (("kinematic_3d", "feedforward"), ("pure_pursuit", "path_following"))
    tasks = [
        (c, track, _sensing(name, f), case.env_id, case.kwargs, seed)
        for _, name, f in variants
        for c, track in controllers
        for _, case, seed in episodes
    ]
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        results = list(pool.map(_episode, tasks))
    if raw is not None:  # every episode's measurements, before anything is made of them
        with open(raw, "w", encoding="utf-8") as fh:
            json.dump(
                {"variants": [v[0] for v in variants], "episodes": episodes_of(episodes), "results": results},
                fh,
            )
    out: dict[str, dict[str, Any]] = {}
    k = 0
    nominal: dict[str, Any] = {}
    for label, _, _ in variants:
        out[label] = {}
        for c, _ in controllers:
            measured = results[k : k + len(episodes)]
            k += len(episodes)
            s = np.asarray([score for _, _, score in measured])
            if label == "nominal":
                nominal[c] = s
                scores, _ = scoring.compare({"x": s}, labels, suite.rule)
                out[label][c] = (scores["x"].score, None, None)
            else:  # paired with the nominal profile: the same seeds, the same terrains
                scores, pairs = scoring.compare({"x": s, "nominal": nominal[c]}, labels, suite.rule)
                out[label][c] = (scores["x"].score, pairs[0].diff, pairs[0].ci)
    return out


def table(out: dict[str, dict[str, Any]]) -> str:
    """Return the study as a Markdown table: each score, its change from the nominal profile and
    that change's paired 95 % bootstrap CI (bold where the CI excludes 0)."""
    lines = [
        "| rover profile | kinematic_3d (feedforward) | pure pursuit (path following) |",
        "|---|---:|---:|",
    ]
    for label, scores in out.items():
        cells = []
        for c in ("kinematic_3d", "pure_pursuit"):
            score, diff, ci = scores[c]
            if diff is None:
                cells.append(f"{score:.1f}")
                continue
            text = f"{diff:+.1f} [{ci[0]:+.1f}, {ci[1]:+.1f}]"
            cells.append(f"{score:.1f} ({'**' + text + '**' if ci[0] > 0 or ci[1] < 0 else text})")
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the study and print its table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-stratum", type=int, default=3, help="tuning seeds per stratum (default 3)")
    p.add_argument("--workers", type=int, help="processes (default: all cores)")
    p.add_argument("--raw", help="also write every episode's measurements as JSON")
    args = p.parse_args(argv)
    print(table(study(args.per_stratum, args.workers, args.raw)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
