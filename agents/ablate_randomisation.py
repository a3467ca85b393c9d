"""Which of the randomised scenario's perturbations makes the 3-D controller's heading drift?

The leaderboard's ``rough_randomised`` scenario perturbs the paper's rough terrain four ways at
once (sensor noise, a step of latency, friction, and the roll-inferred Δh_robot of the real
rover). This script drives ``kinematic_3d`` on the nominal scenario with each perturbation
alone, all of them, and all but one, on seeds of the **tuning** range (never the suite's
evaluation seeds), and prints the mean and max |final heading error|: what a residual on top
of the controller has to correct, and where it has nothing to correct; and the range over the
seeds of each episode's largest |heading error|, the transients a heading feedback would see
on the way. Two more rows drive the
controller without Algorithm 2 (``use_s_comp=False``), the part that reads Δh_robot.

    python agents/ablate_randomisation.py            # 10 tuning seeds, 2.5-4 minutes
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import zoe_env  # noqa: F401  (registers the ids)
from zoe_env.controllers import Kinematic3D
from zoe_env.leaderboard.suite import SEED_RANGES, load_suite
from zoe_env.rollout import run_episode

SCENARIO = "rough_randomised"


def cases(randomised: dict[str, object]) -> dict[str, dict[str, object]]:
    """Return {label: env kwargs}: none, each perturbation alone, all, all but each one."""
    out: dict[str, dict[str, object]] = {"none (the nominal rough scenario)": {}}
    out.update({f"only {k}": {k: v} for k, v in randomised.items()})
    out["all (rough_randomised)"] = dict(randomised)
    out.update({f"all but {k}": {j: w for j, w in randomised.items() if j != k} for k in randomised})
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the mean and max |final heading error| of kinematic_3d under each perturbation set."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="tuning seeds from 100000 on")
    args = parser.parse_args(argv)
    if not 1 <= args.seeds <= len(SEED_RANGES["tuning"]):
        parser.error(f"--seeds must be in 1..{len(SEED_RANGES['tuning'])}, got {args.seeds}")
    scenario = load_suite().scenarios[SCENARIO]
    seeds = SEED_RANGES["tuning"][: args.seeds]
    print(f"kinematic_3d on {scenario.env_id}, tuning seeds {seeds.start}-{seeds.stop - 1}")
    # the last column: the largest |heading error| within each episode, its range over the seeds
    # (the transients a heading-feedback residual sees, beside the final heading it is scored on)
    print(f"{'perturbations':<40} {'mean |final heading| deg':>25} {'max':>6} {'max within episodes':>20}")
    runs = [(label, kwargs, {}) for label, kwargs in cases(dict(scenario.kwargs)).items()]
    # and the controller without Algorithm 2, which is what consumes Δh_robot
    runs += [
        ("none, without s_comp", {}, {"use_s_comp": False}),
        ("all, without s_comp", dict(scenario.kwargs), {"use_s_comp": False}),
    ]
    for label, kwargs, controller in runs:
        env = gym.make(scenario.env_id, **kwargs)
        episodes = [run_episode(env, Kinematic3D.for_env(env, **controller), s) for s in seeds]
        errors = [abs(r.final_heading_error_deg) for r in episodes]
        peaks = [r.max_abs_heading_error_deg for r in episodes]
        within = f"{min(peaks):.1f}-{max(peaks):.1f}"
        print(f"{label:<40} {np.mean(errors):25.3f} {np.max(errors):6.2f} {within:>20}", flush=True)
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
