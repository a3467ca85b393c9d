"""Screen a suite's candidate seeds for feasibility: completion only, never error.

``python -m zoe_env.leaderboard.screening [SUITE]``. Each candidate episode is driven by the
reference controllers in turn (:data:`REFERENCE_CONTROLLERS`, at their tuned gains, under the
episode's own configuration) until one completes it; a candidate that none completes is not
scored and goes to the suite's stress list. The result is written to
``<suite>.screening.json`` beside the suite (part of its version) and the look to its test-set
log. How well a controller drives an episode never decides whether the episode is scored.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

__all__ = ["REFERENCE_CONTROLLERS", "code_version", "log_look", "screen"]

# The reference controllers, as the leaderboard's baselines build them (their tuned gains).
REFERENCE_CONTROLLERS = ("kinematic_3d", "kinematic_2d", "pure_pursuit", "stanley")


def _completes(task: tuple[str, str, dict[str, Any], int]) -> bool:
    """Return whether the named baseline completes the episode (env id, kwargs, seed)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.interface import TRACKS
    from zoe_env.leaderboard.entries import load_baseline
    from zoe_env.rollout import run_episode

    name, env_id, kwargs, seed = task
    tracks = getattr(load_baseline(name), "TRACKS", TRACKS)
    env = gym.make(
        env_id, **{**kwargs, "track": "path_following" if "path_following" in tracks else tracks[0]}
    )
    module = load_baseline(name)
    policy = module.make_policy(env.observation_space, env.action_space, control_period=env.unwrapped.dt)  # type: ignore[attr-defined]
    return run_episode(env.unwrapped, policy, seed).completed


def screen(
    candidates: Sequence[tuple[str, str, str, dict[str, Any], int]],
    completes: Callable[[tuple[str, str, dict[str, Any], int]], bool] = _completes,
    controllers: Sequence[str] = REFERENCE_CONTROLLERS,
    workers: int | None = None,
) -> dict[str, Any]:
    """Return the screening of (stratum, case, env id, kwargs, seed) candidates.

    ``completes((controller, env_id, kwargs, seed))`` says whether a controller completes an
    episode; controllers are tried in order until one does.
    """
    remaining = list(candidates)
    completed_by: dict[str, str] = {}
    for controller in controllers:
        tasks = [(controller, env_id, kwargs, seed) for _, _, env_id, kwargs, seed in remaining]
        if workers == 1 or completes is not _completes:
            results = [completes(t) for t in tasks]
        else:
            with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
                results = list(pool.map(completes, tasks))
        left = []
        for cand, ok in zip(remaining, results, strict=True):
            if ok:
                completed_by[f"{cand[0]}/{cand[1]}/{cand[4]}"] = controller
            else:
                left.append(cand)
        remaining = left
        if not remaining:
            break
    stress: dict[str, list[int]] = {}
    for stratum, case, _, _, seed in remaining:
        stress.setdefault(f"{stratum}/{case}", []).append(seed)
    return {"controllers": list(controllers), "stress": stress, "completed_by": completed_by}


def log_look(
    suite_path: str | Path, what: str, why: str, seeds: Sequence[int], code_hash: str
) -> dict[str, Any]:
    """Append one look at a suite's seeds to its test-set log; return the record."""
    path = Path(suite_path)
    record = {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "code_hash": code_hash,
        "what": what,
        "why": why,
        "seeds": sorted(int(s) for s in seeds),
    }
    with path.with_name(path.stem + ".looks.jsonl").open("a") as fh:
        fh.write(json.dumps(record, sort_keys=True) + "\n")
    return record


def code_version() -> str:
    """Return the checkout's short commit, or the package's result hash outside a checkout."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,  # the package's checkout, not the caller's folder
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        from zoe_env.leaderboard.submission import package_hash

        return "package:" + package_hash()[:12]


def main(argv: list[str] | None = None) -> int:
    """Screen the suite's candidates, write its screening record and log the look."""
    from zoe_env.leaderboard.suite import load_suite

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("suite", nargs="?", default="heading-v1", help="a suite name or .toml path")
    p.add_argument("--workers", type=int, help="processes (default: all cores)")
    args = p.parse_args(argv)
    suite = load_suite(args.suite)
    candidates = [
        (s.name, c.name, c.env_id, c.kwargs, seed)
        for s in suite.strata.values()
        for c in s.cases
        for seed in (*c.seeds, *c.stress)
    ]
    result = screen(candidates, workers=args.workers)
    result["suite"] = suite.name
    result["date"] = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d")
    target = Path(suite.path).with_name(Path(suite.path).stem + ".screening.json")
    target.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    log_look(
        suite.path,
        "screening: completion of the reference controllers on every candidate episode",
        "feasibility: a candidate no reference controller completes is not scored",
        [c[4] for c in candidates],
        code_version(),
    )
    n = sum(len(v) for v in result["stress"].values())
    print(f"{len(candidates)} candidates, {n} on the stress list: {result['stress']}; wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
