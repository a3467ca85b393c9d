"""Evaluate submissions on a suite: episodes spread over local worker processes (or a Ray cluster).

A task is one (entry, track, stratum, case, seed): its terrain episode and its reference run (the
same seed and draws, the terrain removed), driven by :func:`zoe_env.rollout.run_episode` with the
entry's policy in a :class:`~zoe_env.leaderboard.submission.PolicyProcess`. Each worker process
keeps its envs and policy processes across tasks; the parent process alone opens the store and
stores each finished task's rows at once, in a transaction of its own.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zoe_env.leaderboard.store import EpisodeRow, Store
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess, Submission
from zoe_env.leaderboard.suite import Case, Suite

__all__ = ["Limits", "Task", "evaluate", "plan", "run_task", "versions"]


@dataclass(frozen=True)
class Limits:
    """Time limits of a policy (s)."""

    load: float = 120.0  # loading a submission (imports, model files)
    step: float = 2.0  # one predict() call
    # predict() time over an episode: at most `step` plus `step_mean` a step. 0.1 s is twice the
    # 20 Hz control period (assumed: a policy that cannot keep up at half rate cannot drive Zoe)
    step_mean: float = 0.1
    episode: float = 900.0  # one whole episode, wall clock
    # predict() time of one entry in one policy process, over all its tasks (a worker keeps one for
    # an entry's runs and one for its reference runs)
    entry: float = 1800.0
    memory: int = 4 * 2**30  # bytes of memory for the policy process (cgroup; RLIMIT_DATA too)
    sandbox: bool = True  # confine the policy process (zoe_env.leaderboard.sandbox)


@dataclass(frozen=True)
class Task:
    """One seed of one case for one entry, seen on ``track``: its episode and its reference run."""

    submission: Submission
    track: str
    stratum: str
    case: Case
    seed: int
    purpose: str
    suite_version: str
    with_reference: bool = True  # False: the episode alone (the stress list: completion only)

    def key(self) -> tuple[Any, ...]:
        """Return what the store keys the task's rows by (two equal keys are one task)."""
        sub = self.submission
        return (
            sub.name,
            sub.code_hash,
            self.suite_version,
            self.stratum,
            self.case.name,
            self.seed,
            self.track,
            self.purpose,
        )

    def expected_time(self) -> float:
        """Return the simulated seconds of the task (its two episodes), to run the longest first."""
        from zoe_env.leaderboard.suite import resolved_config

        cfg = resolved_config(self.case.env_id, self.case.kwargs, self.track)
        speed = cfg["command"]["speed_range"][0] if cfg["command"]["speed_range"] else cfg["command"]["speed"]
        runs = 2.0 if self.with_reference else 1.0
        return runs * float(cfg["episode"]["length"]) / max(abs(float(speed)), 0.05)


def versions() -> dict[str, str]:
    """Return the versions of the packages that decide the results."""
    import importlib.metadata as md

    out = {"python": sys.version.split()[0]}
    for name in ("zoe-env", "mujoco", "gymnasium", "numpy", "scipy", "stable-baselines3", "torch"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            continue
    return out


# one policy process per entry, track, control period and kind of run: an episode's reference runs
# in another process than its run, so no state a policy keeps can pass from the run to its reference
_POLICIES: dict[tuple[str, str, float, bool], PolicyProcess] = {}
_ENVS: dict[str, Any] = {}
_LIMITS = Limits()


def _close_policies() -> None:
    for policy in _POLICIES.values():
        policy.close()
    _POLICIES.clear()


def _worker_init(limits: Limits) -> None:
    global _LIMITS
    _LIMITS = limits
    from multiprocessing import util

    util.Finalize(None, _close_policies, exitpriority=10)  # run as the worker process exits
    os.environ.setdefault("MUJOCO_GL", "egl")
    import zoe_env  # noqa: F401  (registers the env ids)


class _TimedPolicy:
    """A policy process seen through SB3's ``predict``, within the episode's time limits."""

    def __init__(self, process: PolicyProcess, limits: Limits) -> None:
        self.process, self.limits = process, limits
        self.deadline = time.perf_counter() + limits.episode
        self.spent_before, self.steps = process.predicting, 0

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        if time.perf_counter() > self.deadline:
            raise PolicyFailure(f"timeout: the episode took longer than {self.limits.episode:g} s")
        spent = self.process.predicting - self.spent_before  # loading is the entry budget's
        if spent > self.limits.step + self.limits.step_mean * self.steps:
            raise PolicyFailure(
                f"timeout: predict() took {spent:.1f} s over {self.steps} steps, more than "
                f"{self.limits.step:g} s + {self.limits.step_mean:g} s a step"
            )
        self.steps += 1
        start = bool(episode_start[0]) if episode_start is not None else False
        try:
            action = self.process.act(obs, episode_start=start)
        except PolicyFailure:
            raise
        except Exception as err:  # whatever the reply did to the evaluator's side is the policy's fault
            self.process.close()
            raise PolicyFailure(
                f"the evaluator could not use the policy's reply ({type(err).__name__})"
            ) from None
        return action.astype("float32"), None


def _env(case: Case, track: str) -> Any:
    import gymnasium as gym

    key = json.dumps([case.env_id, case.kwargs, track], sort_keys=True)
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = gym.make(case.env_id, **{**case.kwargs, "track": track}).unwrapped
    return env


def _row(
    task: Task, reference: bool, summary: Any, failure: str | None, reason: str | None, **measured: Any
) -> EpisodeRow:
    return EpisodeRow(
        entry=task.submission.name,
        code_hash=task.submission.code_hash,
        suite_version=task.suite_version,
        stratum=task.stratum,
        case_name=task.case.name,
        seed=task.seed,
        track=task.track,
        reference=reference,
        purpose=task.purpose,
        completed=bool(summary is not None and summary.completed),
        failure=failure,
        reason=reason,
        final_heading_error_deg=None if summary is None else summary.final_heading_error_deg,
        mean_abs_heading_error_deg=None if summary is None else summary.mean_abs_heading_error_deg,
        max_abs_heading_error_deg=None if summary is None else summary.max_abs_heading_error_deg,
        rms_cross_track_m=None if summary is None else summary.rms_cross_track_m,
        max_cross_track_m=None if summary is None else summary.max_cross_track_m,
        progress_m=None if summary is None else summary.progress_m,
        time_s=None if summary is None else summary.time_s,
        steps=0 if summary is None else summary.steps,
        energy_per_metre_j=None if summary is None else summary.energy_per_metre_j,
        action_smoothness=None if summary is None else summary.action_smoothness,
        versions=versions(),
        **measured,
    )


def _sampler(trace: list[float], every: int) -> Callable[[dict[str, Any], Any, Any], None]:
    """Return an ``on_step`` that appends the heading error (deg) to ``trace`` every ``every`` steps."""
    steps = [0]

    def sample(info: dict[str, Any], obs: Any, action: Any) -> None:
        if steps[0] % every == 0:
            trace.append(round(math.degrees(float(info["heading_error"])), 4))
        steps[0] += 1

    return sample


def run_task(task: Task, limits: Limits | None = None) -> list[EpisodeRow]:
    """Drive the task's episode and its reference run; never raises for a policy's fault."""
    from zoe_env.rollout import run_episode

    limits = limits or _LIMITS
    env = _env(task.case, task.track)
    every = max(1, round(1.0 / env.dt))  # the trace: one sample per second of simulated time
    rows = []
    for reference in (False, True) if task.with_reference else (False,):
        key = (task.submission.spec, task.track, float(env.dt), reference)
        policy = _POLICIES.get(key)
        if policy is None:
            policy = _POLICIES[key] = PolicyProcess(
                task.submission.spec,
                task.track,
                limits.load,
                limits.step,
                task.submission.files,
                limits.sandbox,
                limits.memory,
                limits.entry,
                control_period=float(env.dt),
            )
        trace: list[float] = []
        sample = _sampler(trace, every)
        start = time.perf_counter()
        timed = _TimedPolicy(policy, limits)
        try:
            summary = run_episode(env, timed, task.seed, reference=reference, on_step=sample)
        except PolicyFailure as err:
            policy.close()  # a fresh process for the next episode
            rows.append(
                _row(
                    task,
                    reference,
                    None,
                    "policy_error",
                    str(err),
                    wall_s=time.perf_counter() - start,
                    trace=trace,
                )
            )
            continue
        rows.append(
            _row(
                task,
                reference,
                summary,
                summary.failure,
                summary.reason,
                wall_s=time.perf_counter() - start,
                trace=trace,
            )
        )
    return rows


def plan(
    submissions: Sequence[Submission],
    suite: Suite,
    store: Store,
    episodes: Iterable[tuple[str, Case, int]] | None = None,
    purpose: str = "suite",
    tracks: Sequence[str] | None = None,
    with_reference: bool = True,
) -> list[Task]:
    """Return the tasks whose rows the store lacks: every entry, on the tracks its episodes run on.

    ``episodes`` (stratum, case, seed) defaults to the suite's own scored episodes; ``tracks``
    restricts the suite's tracks; ``with_reference=False`` plans the episodes alone.
    """
    chosen = (
        list(episodes)
        if episodes is not None
        else [(s.name, c, seed) for s in suite.strata.values() for c, seed in s.episodes()]
    )
    wanted = tuple(t for t in suite.tracks if tracks is None or t in tracks)
    out = []
    for sub in submissions:
        done = store.done(sub.name, sub.code_hash, suite.version, purpose)
        for track in sub.run_tracks(wanted):
            for stratum, case, seed in chosen:
                refs = (False, True) if with_reference else (False,)
                if any((stratum, case.name, seed, track, ref) not in done for ref in refs):
                    out.append(Task(sub, track, stratum, case, seed, purpose, suite.version, with_reference))
    return out


def _run(task: Task) -> list[EpisodeRow]:
    return run_task(task)


def evaluate(
    tasks: Sequence[Task],
    store: Store,
    workers: int | None = None,
    limits: Limits | None = None,
    progress: Callable[[int, int, list[EpisodeRow]], None] | None = None,
    ray_address: str | None = None,
) -> int:
    """Run ``tasks`` (the longest first) and store every row as its task finishes; return how many ran.

    ``workers`` defaults to all cores; ``ray_address`` runs the tasks on a Ray cluster instead
    (``pip install 'zoe-env[cluster]'``).
    """
    limits = limits or Limits()
    ordered = sorted(tasks, key=lambda t: -t.expected_time())
    finished = 0

    def record(rows: list[EpisodeRow]) -> None:
        nonlocal finished
        for row in rows:
            store.add(row)
        finished += 1
        if progress is not None:
            progress(finished, len(ordered), rows)

    if not ordered:
        return 0
    if progress is not None:
        progress(0, len(ordered), [])  # the clock of its rate starts now, not at the first result
    if ray_address is not None:
        _evaluate_on_ray(ordered, limits, ray_address, record)
        return finished
    n = max(1, min(workers or os.cpu_count() or 1, len(ordered)))
    with ProcessPoolExecutor(max_workers=n, initializer=_worker_init, initargs=(limits,)) as pool:
        pending: set[Future[list[EpisodeRow]]] = {pool.submit(_run, t) for t in ordered}
        while pending:
            done_now, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done_now:
                record(fut.result())
    return finished


SHIPPED = "@zoe-shipped@"  # a shipped submission's paths start here: the Ray job's working dir


def _ship(tasks: Sequence[Task], root: Path) -> list[Task]:
    """Copy every task's submission files under ``root`` and return the tasks pointing at the copies.

    Each submission's files keep their layout below their common folder, in ``root/<code hash>``;
    its spec and files name them from :data:`SHIPPED`, which a Ray worker replaces with its working
    directory (where Ray unpacks ``root``), so no path of the driver's machine reaches a worker.
    """
    import dataclasses
    import os.path
    import shutil

    shipped: dict[str, Submission] = {}
    for task in tasks:
        sub = task.submission
        if sub.code_hash in shipped or not sub.files:
            continue
        common = Path(os.path.commonpath([str(Path(f).parent) for f in sub.files]))
        here = root / sub.code_hash
        for f in sub.files:
            target = here / Path(f).relative_to(common)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, target)
        moved = f"{SHIPPED}/{sub.code_hash}"
        shipped[sub.code_hash] = dataclasses.replace(
            sub,
            spec=sub.spec.replace(str(common), moved),
            files=tuple(f.replace(str(common), moved) for f in sub.files),
        )
    return [
        dataclasses.replace(t, submission=shipped.get(t.submission.code_hash, t.submission)) for t in tasks
    ]


def _ray_task(task: Task, limits: Limits) -> list[EpisodeRow]:
    """Run one task inside a Ray worker (policy processes are reused across its tasks)."""
    import dataclasses

    _worker_init(limits)
    sub = task.submission
    if SHIPPED in sub.spec or any(SHIPPED in f for f in sub.files):
        here = os.getcwd()  # Ray's copy of the job's working dir
        sub = dataclasses.replace(
            sub,
            spec=sub.spec.replace(SHIPPED, here),
            files=tuple(f.replace(SHIPPED, here) for f in sub.files),
        )
        task = dataclasses.replace(task, submission=sub)
    return run_task(task, limits)


def _evaluate_on_ray(
    tasks: Sequence[Task], limits: Limits, address: str, record: Callable[[list[EpisodeRow]], None]
) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs Ray: pip install 'zoe-env[cluster]'") from None
    import tempfile

    started = not ray.is_initialized()
    with tempfile.TemporaryDirectory(prefix="zoe-ray-") as staging:
        # the runtime environment ships every submission's own files to the workers
        shipped = _ship(tasks, Path(staging))
        if started:
            ray.init(
                address=address,
                ignore_reinit_error=True,
                log_to_driver=False,
                runtime_env={"working_dir": staging},
            )
        try:
            remote = ray.remote(num_cpus=1)(_ray_task)
            pending = [remote.remote(t, limits) for t in shipped]
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    record(ray.get(ref))  # stored as each one finishes, like the local pool
        finally:
            if started:
                ray.shutdown()


def progress_bar(total_label: str = "episodes") -> Callable[[int, int, list[EpisodeRow]], None]:
    """Return a progress callback drawing a tqdm bar (with its ETA) on stderr; failures are printed.

    The bar counts the tasks run now (stored ones are not tasks) from the call with ``done == 0``;
    it is hidden when the ``zoe_env`` logger's level is set above INFO (``zoe -q``).
    """
    from tqdm import tqdm

    bar: list[Any] = []

    def show(done: int, total: int, rows: list[EpisodeRow]) -> None:
        if not bar:
            quiet = logging.getLogger("zoe_env").level > logging.INFO  # set so by ``zoe -q``
            bar.append(
                tqdm(
                    total=total, unit="task", desc=total_label, file=sys.stderr, dynamic_ncols=True,
                    disable=quiet,
                )
            )  # fmt: skip
        for row in rows:
            if row.failure is not None:
                kind = "reference run" if row.reference else "episode"
                # above the bar (shown or hidden), whoever configured logging: a result, not a note
                bar[0].write(
                    f"  {row.entry} {row.stratum} seed {row.seed} {kind}: {row.failure} {row.reason or ''}",
                    file=sys.stderr,
                )
        if done:
            bar[0].update(done - bar[0].n)
        if done == total:
            bar[0].close()

    return show
