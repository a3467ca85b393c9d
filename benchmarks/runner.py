"""The speed benchmarks of zoe_env: one runner, a table on stdout and a JSON file.

Run from a source checkout: ``python -m benchmarks`` or ``zoe bench`` (``--quick`` for the CI
smoke test, ``--full`` adds the wall time of ``zoe leaderboard`` and ``zoe reproduce``).
Every figure is a median over repeats; every ratio is measured side by side in one run,
because these machines are shared and noisy. ``benchmarks/README.md`` holds the latest figures.
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; before mujoco is imported
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import zoe_env
from zoe_env import kinematics
from zoe_env.controllers import Kinematic3D
from zoe_env.env import ZoeEnv
from zoe_env.terrain import TERRAIN_PRESETS

from .vector_scaling import VECTOR_LABELS, vector_scaling

FLOORS = {
    # v1's floors: the env's Python, rover sensing included, <= 10 % of the physics step; the
    # chosen grid (12.5 cm) >= 1.5x the steps/s of the same env at 10 cm, side by side
    "overhead_ratio": 1.10,
    "grid_speedup": 1.5,
    "overhead_ratio_kinematic_3d": 1.12,
    "algorithm1_us": 60.0,
    "reset_ms": 50.0,
    "two_process_scaling": 1.7,
    "real_time_factor_per_core": 25.0,
    "video_fps_480": 10.0,
}


def _median(fn: Callable[[], float], repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads, warm start included


def drive(
    env: Any,
    steps: int,
    seed: int,
    policy: Any = None,
    record: list[tuple[Any, Any]] | None = None,
    predict_seconds: list[float] | None = None,
) -> float:
    """Return ``env.step``/s over ``steps`` steps from ``reset(seed)``, under ``policy`` or random actions.

    Only the steps are timed (with the policy's ``predict``): a reset inside the loop is not.
    Random actions back Zoë off its start pad and end an episode within 140 steps on some seeds
    (the map's edge is near), and Ant-v5 falls now and then; Zoë's reset costs ten steps
    (terrain generation, the settling physics) and the replayed physics has no resets in it, so
    timing them would charge the env's overhead with work the ratio's denominator never does.
    Reset time is its own figure (``reset_ms``).

    Random actions are drawn from a generator seeded by ``seed``, so a second call with the same
    arguments drives the same trajectory, bit for bit; with ``record`` it appends, for every step,
    MuJoCo's state before the step and the control the step applied (timing that call is moot).
    ``predict_seconds`` gets the policy's share of the timed total appended.
    """
    u = env.unwrapped
    m, d = u.model, u.data
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(steps, env.action_space.shape[0]))
    actions = actions.astype(env.action_space.dtype)
    obs, _ = env.reset(seed=seed)
    first = True
    elapsed = predicting = 0.0
    for k in range(steps):
        if record is not None:
            state = np.empty(mujoco.mj_stateSize(m, _STATE))
            mujoco.mj_getState(m, d, state, _STATE)
        start = time.perf_counter()
        if policy is not None:
            action, _ = policy.predict(obs, episode_start=np.array([first]))
            first = False
            predicting += time.perf_counter() - start
        else:
            action = actions[k]
        obs, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - start
        if record is not None:
            record.append((state, d.ctrl.copy()))
        if terminated or truncated:
            obs, _ = env.reset()
            first = True
    if predict_seconds is not None:
        predict_seconds.append(predicting)
    return steps / elapsed


def replay_step_rate(env: Any, record: list[tuple[Any, Any]]) -> float:
    """Return raw ``mj_step``/s on the recorded states: the env's own physics, no Python env around it."""
    u = env.unwrapped
    m, d, skip = u.model, u.data, u.frame_skip
    total = 0.0
    for state, ctrl in record:
        mujoco.mj_setState(m, d, state, _STATE)
        d.ctrl[:] = ctrl
        start = time.perf_counter()
        mujoco.mj_step(m, d, nstep=skip)
        total += time.perf_counter() - start
    return len(record) * skip / total


def overhead(env: Any, seconds: float, repeats: int, policy: Any = None) -> dict[str, float]:
    """Return raw and env rates and the overhead ratio = env step time / (frame_skip x raw step time).

    The raw rate replays the very states the env stepped through (recorded in an untimed drive of
    the same trajectory): on rough ground the physics costs more once the rover leaves
    its flat start pad, and a raw loop that stayed on the pad would flatter the ratio's denominator.
    The ratio is the median over repeats of each repeat's own ratio: a repeat's env drive and its
    replay run back to back on the same trajectory, so a burst of machine noise (these machines
    are shared) lands in one repeat's pair rather than on one side of a ratio of medians.
    With a policy, ``policy_us_per_step`` is its ``predict`` inside the loop (after ``mj_step``,
    caches cold) and ``policy_share_of_ratio`` that time over the same repeat's physics: the part
    of the overhead ratio that is the policy's, the rest being the env's.
    """
    steps = max(1, round(seconds / env.unwrapped.dt))
    skip = env.unwrapped.frame_skip
    raws, envs, ratios = [], [], []
    predicting: list[float] = []
    for seed in range(repeats):
        record: list[tuple[Any, Any]] = []
        drive(env, steps, seed, policy, record)  # untimed: the states to replay
        envs.append(drive(env, steps, seed, policy, predict_seconds=predicting))
        raws.append(replay_step_rate(env, record))
        ratios.append((1.0 / envs[-1]) / (skip / raws[-1]))
    raw, rate = statistics.median(raws), statistics.median(envs)
    out = {
        "raw_mj_step_per_s": raw,
        "env_step_per_s": rate,
        "overhead_ratio": statistics.median(ratios),
        "real_time_factor": rate * env.unwrapped.dt,
        "raw_real_time_factor": raw * env.unwrapped.model.opt.timestep,
    }
    if policy is not None:
        per_step = [t / steps for t in predicting]
        out["policy_us_per_step"] = statistics.median(per_step) * 1e6
        out["policy_share_of_ratio"] = statistics.median(
            t / (skip / r) for t, r in zip(per_step, raws, strict=True)
        )
    return out


def grid_speedup(seconds: float, repeats: int, coarse: float = 0.125, fine: float = 0.10) -> dict[str, float]:
    """Return ``ZoeRough-v1``'s env.step/s on its grid (``coarse``, m) and on ``fine``, side by side.

    Random actions, one core; each repeat drives both envs on the same seed back to back, and the
    speedup is the median of the repeats' own ratios.
    """
    import dataclasses

    rough = TERRAIN_PRESETS["rough"]
    envs = {grid: ZoeEnv(terrain=dataclasses.replace(rough, resolution=grid)) for grid in (coarse, fine)}
    steps = max(1, round(seconds / envs[coarse].dt))
    rates: dict[float, list[float]] = {coarse: [], fine: []}
    for seed in range(repeats):
        for grid, env in envs.items():
            rates[grid].append(drive(env, steps, seed))
    ratios = [a / b for a, b in zip(rates[coarse], rates[fine], strict=True)]
    for env in envs.values():
        env.close()
    return {
        "coarse_m": coarse,
        "fine_m": fine,
        "coarse_env_step_per_s": statistics.median(rates[coarse]),
        "fine_env_step_per_s": statistics.median(rates[fine]),
        "speedup": statistics.median(ratios),
        "real_time_factor": statistics.median(rates[coarse]) * envs[coarse].dt,
    }


def reset_ms(env_id: str, repeats: int, settle: bool = False) -> float:
    """Return the median time (ms) of ``reset`` with terrain generation, new seed each time.

    After the first reset the settled start state comes from the sim's cache (the same pad
    every seed); ``settle=True`` empties the cache before each reset: the first reset's cost.
    """
    env = gym.make(env_id)
    env.reset(seed=0)
    times = []
    for seed in range(1, repeats + 1):
        if settle:
            env.unwrapped.sim.clear_settle_cache()
        start = time.perf_counter()
        env.reset(seed=seed)
        times.append((time.perf_counter() - start) * 1e3)
    env.close()
    return statistics.median(times)


def video_fps(width: int, height: int, frames: int) -> float:
    """Return offscreen frames/s of the track camera on the default terrain."""
    env = ZoeEnv(terrain="rough", render_mode="rgb_array", width=width, height=height)
    env.reset(seed=0)
    env.render()  # context creation outside the timing
    start = time.perf_counter()
    for _ in range(frames):
        env.step(np.full(4, 0.38, dtype=np.float32))
        env.render()
    elapsed = time.perf_counter() - start
    env.close()
    return frames / elapsed


def peak_memory_mb() -> dict[str, float]:
    """Return the peak resident memory (MB) of a fresh process before and after one env runs.

    Read from /proc/self/status's VmHWM, the peak of this process image only: ``ru_maxrss``
    keeps the peak of the process before ``exec``, i.e. of this (much larger) runner.
    """
    code = (
        "import numpy as np, gymnasium as gym, mujoco, zoe_env\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'):\n"
        "            return float(line.split()[1])\n"
        "base = hwm()\n"
        "env = gym.make('ZoeRough-v1'); env.reset(seed=0)\n"
        "for _ in range(200): env.step(np.zeros(4, dtype=np.float32))\n"
        "print(base, hwm())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    base, peak = (float(v) / 1024.0 for v in out)  # VmHWM is in KiB
    return {"imports_mb": base, "peak_mb": peak, "env_mb": peak - base}


def profile_step(env_id: str = "ZoeRough-v1", steps: int = 200) -> dict[str, float]:
    """Return the share of MuJoCo's step time per stage (``data.timer``), in percent."""
    env = gym.make(env_id)
    env.reset(seed=0)
    d = env.unwrapped.data
    for t in d.timer:
        t.duration, t.number = 0.0, 0
    for _ in range(steps):
        env.step(np.full(4, 0.38, dtype=np.float32))
    timers = mujoco.mjtTimer
    stages = {
        "collision": timers.mjTIMER_POS_COLLISION,
        "constraint solver": timers.mjTIMER_CONSTRAINT,
        "position (other)": timers.mjTIMER_POSITION,
        "velocity": timers.mjTIMER_VELOCITY,
        "actuation": timers.mjTIMER_ACTUATION,
        "integration": timers.mjTIMER_ADVANCE,
    }
    total = d.timer[timers.mjTIMER_STEP].duration
    out = {name: 100.0 * d.timer[int(t)].duration / total for name, t in stages.items()}
    out["position (other)"] -= out["collision"]  # mjTIMER_POSITION includes collision
    env.close()
    return out


def step_spread(env_id: str = "ZoeRough-v1", steps: int = 600) -> dict[str, float]:
    """Return how the env step's time varies from step to step under random actions, and why.

    The lock step of a vector env waits for its slower worker, so the spread of one env's step
    times is what it pays. Returned: the coefficient of variation of the step's wall time and
    of MuJoCo's collision time within the same step (``data.timer``), and their correlation.
    """
    env = gym.make(env_id)
    env.reset(seed=0)
    collision = env.unwrapped.data.timer[mujoco.mjtTimer.mjTIMER_POS_COLLISION]
    rng = np.random.default_rng(0)
    walls, collisions = [], []
    for a in rng.uniform(-1, 1, size=(steps, 4)).astype(np.float32):
        before = collision.duration
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        walls.append(time.perf_counter() - start)
        collisions.append(collision.duration - before)
        if terminated or truncated:
            env.reset()
    env.close()
    wall, coll = np.array(walls), np.array(collisions)
    return {
        "steps": steps,
        "step_cv": float(wall.std() / wall.mean()),
        "collision_cv": float(coll.std() / coll.mean()),
        "correlation": float(np.corrcoef(wall, coll)[0, 1]),
    }


def wall_time(cmd: list[str]) -> float:
    """Return the wall time (s) of a command."""
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - start


def run(quick: bool, full: bool, scaling: bool = True) -> dict[str, Any]:
    """Run every benchmark and return the results."""
    seconds, repeats = (0.5, 1) if quick else (10.0, 9)  # simulated seconds per repeat
    res: dict[str, Any] = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": sys.version.split()[0],
            "mujoco": mujoco.__version__,
            "zoe_env": zoe_env.__version__,
        }
    }
    res["raw_and_env_per_preset"] = {}
    for preset in TERRAIN_PRESETS:
        env = ZoeEnv(terrain=preset)
        res["raw_and_env_per_preset"][preset] = overhead(env, seconds, repeats)
        env.close()
    # the privileged truth in info is opt-in; what it costs is measured beside the default
    truthful = ZoeEnv(terrain="rough", info_truth=True)  # every drive resets it with its own seed
    res["raw_and_env_per_preset"]["rough, info_truth=True"] = overhead(truthful, seconds, repeats)
    rough = ZoeEnv(terrain="rough")
    res["kinematic_3d_in_loop"] = overhead(rough, seconds, repeats, Kinematic3D.for_env(rough))
    res["kinematic_3d_in_loop_info_truth_on"] = overhead(
        truthful, seconds, repeats, Kinematic3D.for_env(truthful)
    )
    res["ant_v5"] = overhead(gym.make("Ant-v5"), seconds, repeats)
    res["grid_speedup"] = grid_speedup(seconds, repeats)
    number = 200 if quick else 2000
    pose = (0.2, 0.1, 0.05, 0.03)
    scaler = kinematics.FeedforwardScaler()
    omega = np.full(4, 1.5)
    res["algorithm1_us"] = _median(
        lambda: (
            timeit.timeit(lambda: kinematics.compensated_steer_angles(*pose), number=number) / number * 1e6
        ),
        repeats + 2,
    )
    res["algorithm2_us"] = _median(
        lambda: (
            timeit.timeit(
                lambda: scaler.update(0.2, -0.2, 0.1, 0.05, 0.03, 0.001, omega, 0.05), number=number
            )
            / number
            * 1e6
        ),
        repeats + 2,
    )
    res["reset_ms"] = {eid: reset_ms(eid, 3 if quick else 15) for eid in zoe_env.ENV_IDS}
    res["reset_settling_ms"] = {
        eid: reset_ms(eid, 3 if quick else 15, settle=True) for eid in zoe_env.ENV_IDS
    }
    # 12 interleaved rounds of about 5 s: fewer, longer pairs spread by 0.3x from run to run
    # (benchmarks/README.md)
    rounds, vector_seconds = (1, 2.0) if quick else (12, 60.0)
    if scaling:
        res["vector_scaling"] = vector_scaling("ZoeRough-v1", vector_seconds, repeats=rounds)
        res["vector_scaling_info_truth_on"] = vector_scaling(
            "ZoeRough-v1", vector_seconds, {"info_truth": True}, raw=False, repeats=rounds
        )
    res["video_fps_480"] = video_fps(480, 480, 5 if quick else 40)
    res["memory"] = peak_memory_mb()
    res["profile_rough_step_pct"] = profile_step()
    res["step_spread"] = step_spread(steps=100 if quick else 600)
    if full:
        with tempfile.TemporaryDirectory() as tmp:
            zoe = [sys.executable, "-m", "zoe_env.cli"]
            res["wall_leaderboard_s"] = wall_time([*zoe, "leaderboard", "--db", os.path.join(tmp, "b.db")])
            res["wall_leaderboard_second_run_s"] = wall_time(
                [*zoe, "leaderboard", "--db", os.path.join(tmp, "b.db")]
            )
            res["wall_reproduce_s"] = wall_time([*zoe, "reproduce"])
    return res


def floors(res: dict[str, Any]) -> list[tuple[str, float, float, bool]]:
    """Return (name, measured, floor, holds) for each floor of benchmarks/README.md."""
    # each ratio with the default info and with the opt-in privileged truth (info_truth=True)
    rough = res["raw_and_env_per_preset"]["rough"]
    truthful = res["raw_and_env_per_preset"]["rough, info_truth=True"]
    rows = [
        ("overhead ratio, rough (<=)", rough["overhead_ratio"], FLOORS["overhead_ratio"]),
        ("overhead ratio, rough, info_truth=True (<=)", truthful["overhead_ratio"], FLOORS["overhead_ratio"]),
        (
            "overhead ratio with Kinematic3D (<=)",
            res["kinematic_3d_in_loop"]["overhead_ratio"],
            FLOORS["overhead_ratio_kinematic_3d"],
        ),
        (
            "overhead ratio with Kinematic3D, info_truth=True (<=)",
            res["kinematic_3d_in_loop_info_truth_on"]["overhead_ratio"],
            FLOORS["overhead_ratio_kinematic_3d"],
        ),
        (
            "ZoeRough-v1 12.5 cm grid / 10 cm, steps/s (>=)",
            res["grid_speedup"]["speedup"],
            FLOORS["grid_speedup"],
        ),
        ("Algorithm 1, us per call (<=)", res["algorithm1_us"], FLOORS["algorithm1_us"]),
        ("reset ZoeRough-v1, ms (<=)", res["reset_ms"]["ZoeRough-v1"], FLOORS["reset_ms"]),
        (
            "first reset ZoeRough-v1 (settling), ms (<=)",
            res["reset_settling_ms"]["ZoeRough-v1"],
            FLOORS["reset_ms"],
        ),
        (
            "real-time factor per core, ZoeRough-v1 (>=)",
            rough["real_time_factor"],
            FLOORS["real_time_factor_per_core"],
        ),
        ("offscreen video 480x480, frames/s (>=)", res["video_fps_480"], FLOORS["video_fps_480"]),
    ]
    if "vector_scaling" in res:
        rows += [
            ("2-process scaling (>=)", res["vector_scaling"]["scaling"], FLOORS["two_process_scaling"]),
            (
                "2-process scaling, info_truth=True (>=)",
                res["vector_scaling_info_truth_on"]["scaling"],
                FLOORS["two_process_scaling"],
            ),
        ]
    return [(n, v, f, v <= f if "(<=)" in n else v >= f) for n, v, f in rows]


def table(res: dict[str, Any]) -> str:
    """Return the results as a text table."""
    lines = [
        f"{'terrain preset':<20} {'raw mj_step/s':>14} {'env.step/s':>11} {'overhead':>9} {'x real time':>12}"
    ]
    for name, r in {
        **res["raw_and_env_per_preset"],
        "rough + Kinematic3D": res["kinematic_3d_in_loop"],
        "  the same, truth on": res["kinematic_3d_in_loop_info_truth_on"],
        "Ant-v5 (peer)": res["ant_v5"],
    }.items():
        lines.append(
            f"{name:<20} {r['raw_mj_step_per_s']:14.0f} {r['env_step_per_s']:11.1f} "
            f"{r['overhead_ratio']:9.3f} {r['real_time_factor']:12.1f}"
        )
    lines.append("")
    g = res["grid_speedup"]
    lines.append(
        f"ZoeRough-v1 grid: {g['coarse_m'] * 100:g} cm {g['coarse_env_step_per_s']:.0f} steps/s "
        f"({g['real_time_factor']:.1f}x real time) against {g['fine_m'] * 100:g} cm "
        f"{g['fine_env_step_per_s']:.0f}: {g['speedup']:.2f}x side by side"
    )
    k3d = res["kinematic_3d_in_loop"]
    lines.append(
        f"Kinematic3D.predict in the loop: {k3d['policy_us_per_step']:.0f} us/step, "
        f"{k3d['policy_share_of_ratio']:.3f} of its overhead ratio"
    )
    lines.append(
        f"Algorithm 1: {res['algorithm1_us']:.1f} us/call   Algorithm 2: {res['algorithm2_us']:.1f} us/call"
    )
    lines.append("reset (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in res["reset_ms"].items()))
    lines.append(
        "  the first, settling the rover (ms): "
        + ", ".join(f"{k} {v:.1f}" for k, v in res["reset_settling_ms"].items())
    )

    def vector_classes(v: dict[str, Any]) -> str:
        return ", ".join(
            f"{label} {v[f'{key}_scaling']:.2f}x ({v[f'{key}_1']:.0f} -> {v[f'{key}_2']:.0f} steps/s)"
            for label, key in VECTOR_LABELS
        )

    if "vector_scaling" in res:
        v = res["vector_scaling"]
        lines.append(
            f"2-process scaling: raw physics (the cores' ceiling) {v['raw_physics_scaling']:.2f}x, "
            + vector_classes(v)
        )
        lines.append(
            "  within each round: of the ceiling "
            + ", ".join(f"{label} {v[f'{key}_of_ceiling']:.2f}" for label, key in VECTOR_LABELS)
            + f"; one worker vs one env in-process ({v['direct']:.0f} steps/s) "
            + ", ".join(f"{label} {v[f'{key}_one_worker_vs_direct']:.2f}" for label, key in VECTOR_LABELS)
        )
        lines.append(
            "  an AsyncVectorEnv step, timed in its workers: 1 worker "
            f"{v['clocked_1_busy_ms']:.2f} ms of env step + "
            f"{v['clocked_1_round_trip_ms']:.2f} ms round trip; "
            f"2 workers {v['clocked_2_busy_ms']:.2f} ms, the slower {v['clocked_2_slowest_ms']:.2f} ms "
            f"(lock step x{v['clocked_2_lock_step_factor']:.3f}; the same two trajectories one after the "
            f"other x{v['trajectories_lock_step_factor']:.3f}) + {v['clocked_2_round_trip_ms']:.2f} ms"
        )
        lines.append(
            "2-process scaling with info_truth=True: " + vector_classes(res["vector_scaling_info_truth_on"])
        )
    lines.append(f"offscreen video 480x480 (step + render): {res['video_fps_480']:.1f} frames/s")
    mem = res["memory"]
    lines.append(
        f"memory: {mem['imports_mb']:.0f} MB after imports, {mem['peak_mb']:.0f} MB peak with one env "
        f"({mem['env_mb']:.0f} MB for the env)"
    )
    lines.append(
        "MuJoCo step on rough terrain (data.timer): "
        + ", ".join(f"{k} {v:.0f} %" for k, v in res["profile_rough_step_pct"].items())
    )
    spread = res["step_spread"]
    lines.append(
        f"  from step to step, {spread['steps']} random-action steps: the env step's spread (CV) "
        f"{spread['step_cv']:.2f}, the collision's {spread['collision_cv']:.2f}, "
        f"correlated {spread['correlation']:.2f}"
    )
    for key in ("wall_leaderboard_s", "wall_leaderboard_second_run_s", "wall_reproduce_s"):
        if key in res:
            lines.append(f"{key}: {res[key]:.1f} s")
    lines.append("")
    lines.append("floors:")
    for name, value, floor, ok in floors(res):
        lines.append(f"  [{'ok' if ok else 'MISS'}] {name:<54} {value:9.2f}   floor {floor:g}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, print the table and write the JSON."""
    parser = argparse.ArgumentParser(prog="zoe bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny repeats: a smoke test (CI)")
    parser.add_argument("--full", action="store_true", help="also time zoe leaderboard and zoe reproduce")
    parser.add_argument(
        "--no-scaling", dest="scaling", action="store_false", help="skip the 2-process scaling study"
    )
    parser.add_argument("--json", help="also write the results as JSON (benchmarks/results.json)")
    args = parser.parse_args(argv)
    if args.scaling:  # its vector envs include SB3's SubprocVecEnv
        from zoe_env._extras import require

        require(
            "rl", "zoe bench's 2-process scaling study (--no-scaling skips it)", "stable_baselines3", "torch"
        )
    res = run(args.quick, args.full, args.scaling)
    res["floors"] = [{"name": n, "value": v, "floor": f, "holds": ok} for n, v, f, ok in floors(res)]
    print(table(res))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0
