"""Evaluate submissions on a suite: episodes spread over local worker processes.

Each worker process holds the environments and, per submission, one sandboxed
:class:`~zoe_env.leaderboard.submission.PolicyProcess`. The main process stores each finished
episode at once, in its own transaction.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from zoe_env.leaderboard.store import EpisodeRow, Store
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess, Submission
from zoe_env.leaderboard.suite import Scenario, Suite

__all__ = ["Limits", "Task", "evaluate", "run_episode", "versions"]

FAILED_HEADING_PENALTY_DEG = 90.0  # |final heading error| a failed episode counts as in the ranking


@dataclass(frozen=True)
class Limits:
    """Time limits of the sandbox (s)."""

    load: float = 120.0  # loading a submission (imports, model files)
    step: float = 2.0  # one predict() call
    episode: float = 900.0  # one whole episode, wall clock


@dataclass(frozen=True)
class Task:
    """One episode to evaluate."""

    submission: Submission
    scenario: Scenario
    seed: int


def versions() -> dict[str, str]:
    """Return the versions of the packages that decide the results."""
    import importlib.metadata as md

    out = {"python": sys.version.split()[0]}
    for name in ("zoe-env", "mujoco", "gymnasium", "numpy", "stable-baselines3", "torch"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            continue
    return out


_POLICIES: dict[str, PolicyProcess] = {}
_LIMITS = Limits()


def _worker_init(limits: Limits) -> None:
    global _LIMITS
    _LIMITS = limits
    os.environ.setdefault("MUJOCO_GL", "egl")
    import zoe_env  # noqa: F401  (registers the env ids)


def run_episode(task: Task, limits: Limits | None = None) -> EpisodeRow:
    """Drive one episode of ``task`` with its sandboxed policy; never raises for policy faults."""
    limits = limits or _LIMITS
    import zoe_env  # noqa: F401

    sub, sc = task.submission, task.scenario
    policy = _POLICIES.get(sub.spec)
    if policy is None:
        policy = _POLICIES[sub.spec] = PolicyProcess(sub.spec, limits.load, limits.step)
    env = gym.make(sc.env_id, **{**sc.kwargs, "info_truth": True})  # wheel power, for the energy
    dt = float(env.unwrapped.dt)
    start = time.perf_counter()
    obs, info = env.reset(seed=task.seed)
    heading: list[float] = []
    cross: list[float] = []
    energy = 0.0
    status, reason = "ok", None
    terminated = truncated = False
    steps = 0
    try:
        while True:
            if time.perf_counter() - start > limits.episode:
                raise PolicyFailure(f"timeout: the episode took longer than {limits.episode:g} s")
            action = policy.act(obs, episode_start=steps == 0)
            obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
            steps += 1
            if "physics_error" in info:
                status, reason = "failed", f"physics: {info['physics_error']}"
                break
            heading.append(math.degrees(info["heading_error"]))
            cross.append(abs(info["cross_track_error"]))
            energy += info["wheel_power"] * dt
            if terminated or truncated:
                break
    except PolicyFailure as err:
        status, reason = "failed", str(err)
        policy.close()  # a fresh process for the next episode
    env.close()
    completed = (
        status == "ok"
        and truncated
        and not terminated
        and info.get("progress", 0.0) >= (env.unwrapped.episode_length - 1e-6)
    )
    if status == "ok" and not completed:
        reason = "rolled over or left the map" if terminated else "timed out before the end of the path"
    every = max(1, round(1.0 / dt))
    return EpisodeRow(
        entry=sub.name,
        code_hash=sub.code_hash,
        suite_version="",
        scenario=sc.name,
        seed=task.seed,
        status=status,
        reason=reason,
        final_heading_error_deg=heading[-1] if heading and status == "ok" else None,
        rms_heading_error_deg=float(np.sqrt(np.mean(np.square(heading)))) if heading else None,
        max_cross_track_m=max(cross) if cross else None,
        completed=completed,
        energy_j=energy if status == "ok" else None,
        steps=steps,
        wall_s=time.perf_counter() - start,
        trace=[round(h, 4) for h in heading[::every]],
        versions=versions(),
    )


def _run(task: Task) -> EpisodeRow:
    return run_episode(task)


def evaluate(
    submissions: Sequence[Submission],
    suite: Suite,
    store: Store,
    scenarios: Iterable[str] | None = None,
    seeds: dict[str, Sequence[int]] | None = None,
    workers: int | None = None,
    limits: Limits | None = None,
    progress: Callable[[int, int, EpisodeRow], None] | None = None,
    ray_address: str | None = None,
) -> int:
    """Evaluate every submission on the suite's episodes that the store lacks; return how many ran.

    ``scenarios`` restricts the scenario names; ``seeds`` overrides a scenario's seed list
    (``zoe evaluate``). ``workers`` defaults to all cores. ``ray_address`` runs the episodes as
    tasks on a Ray cluster instead (``pip install 'zoe-env[cluster]'``).
    """
    limits = limits or Limits()
    names = list(scenarios) if scenarios is not None else list(suite.scenarios)
    for name in names:
        if name not in suite.scenarios:
            raise ValueError(
                f"suite {suite.name} has no scenario {name!r}; it has {', '.join(suite.scenarios)}"
            )
    tasks = []
    for sub in submissions:
        done = store.done(sub.name, sub.code_hash, suite.version)
        for name in names:
            sc = suite.scenarios[name]
            for seed in (seeds or {}).get(name, sc.seeds):
                if (name, int(seed)) not in done:
                    tasks.append(Task(sub, sc, int(seed)))
    # the longest episodes first, so that the last ones to finish are short
    tasks.sort(key=lambda t: -_expected_length(t.scenario))
    n = max(1, min(workers or os.cpu_count() or 1, len(tasks) or 1))
    finished = 0
    if not tasks:
        return 0

    def record(row: EpisodeRow) -> None:
        nonlocal finished
        store.add(EpisodeRow(**{**row.__dict__, "suite_version": suite.version}))
        finished += 1
        if progress is not None:
            progress(finished, len(tasks), row)

    if ray_address is not None:
        _evaluate_on_ray(tasks, limits, ray_address, record)
        return finished
    with ProcessPoolExecutor(max_workers=n, initializer=_worker_init, initargs=(limits,)) as pool:
        pending: set[Future[EpisodeRow]] = {pool.submit(_run, t) for t in tasks}
        while pending:
            done_now, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done_now:
                record(fut.result())
    return finished


def _ray_episode(task: Task, limits: Limits) -> EpisodeRow:
    """Run one episode inside a Ray worker (policy processes are reused across its tasks)."""
    _worker_init(limits)
    return run_episode(task, limits)


def _evaluate_on_ray(
    tasks: Sequence[Task], limits: Limits, address: str, record: Callable[[EpisodeRow], None]
) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs Ray: pip install 'zoe-env[cluster]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(_ray_episode)
        pending = [remote.remote(t, limits) for t in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                record(ray.get(ref))  # stored as each one finishes, like the local pool
    finally:
        if started:
            ray.shutdown()


def _expected_length(sc: Scenario) -> float:
    spec = gym.spec(sc.env_id)
    kwargs = {**spec.kwargs, **sc.kwargs}
    return float(kwargs.get("episode_length", 20.0)) / max(abs(float(kwargs.get("speed", 0.5))), 0.05)


def progress_bar(stream: Any = None) -> Callable[[int, int, EpisodeRow], None]:
    """Return a progress callback that redraws one line on ``stream`` (stderr by default)."""
    stream = stream or sys.stderr
    start = time.perf_counter()

    def show(done: int, total: int, row: EpisodeRow) -> None:
        width = 30
        filled = round(width * done / total)
        elapsed = time.perf_counter() - start
        eta = elapsed / done * (total - done)
        mark = "" if row.status == "ok" else f"  ({row.entry} {row.scenario} failed: {row.reason})"
        stream.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} episodes, "
            f"{elapsed:5.0f} s, eta {eta:4.0f} s{mark}"
        )
        if done == total or mark:
            stream.write("\n")
        stream.flush()

    return show
