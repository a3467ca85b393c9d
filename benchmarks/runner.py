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
from zoe_env.env import TERRAIN_PRESETS, ZoeEnv

FLOORS = {
    "overhead_ratio": 1.05,
    "overhead_ratio_kinematic3d": 1.12,
    "algorithm1_us": 60.0,
    "reset_ms": 50.0,
    "two_process_scaling": 1.7,
    "real_time_factor_per_core": 25.0,
    "video_fps_480": 10.0,
}


def _median(fn: Callable[[], float], repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def raw_step_rate(env: Any, seconds: float, rng: np.random.Generator) -> float:
    """Return raw ``mj_step``/s of ``env``'s model under random wheel commands (no Python env)."""
    m, d = env.unwrapped.model, env.unwrapped.data
    skip = env.unwrapped.frame_skip
    low, high = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    n = max(1, round(seconds / (m.opt.timestep * skip)))
    ctrls = rng.uniform(low, high, size=(n, m.nu))
    start = time.perf_counter()
    for k in range(n):
        d.ctrl[:] = ctrls[k]
        mujoco.mj_step(m, d, nstep=skip)
    return n * skip / (time.perf_counter() - start)


def env_step_rate(env: Any, seconds: float, rng: np.random.Generator, policy: Any = None) -> float:
    """Return ``env.step``/s under random actions (or ``policy``'s), resetting when done."""
    n = max(1, round(seconds / env.unwrapped.dt))
    obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
    actions = rng.uniform(-1, 1, size=(n, env.action_space.shape[0])).astype(np.float32)
    first = True
    start = time.perf_counter()
    for k in range(n):
        if policy is not None:
            action, _ = policy.predict(obs, episode_start=np.array([first]))
            first = False
        else:
            action = actions[k]
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
            first = True
    return n / (time.perf_counter() - start)


def overhead(env: Any, seconds: float, repeats: int, policy: Any = None) -> dict[str, float]:
    """Return raw and env rates and the overhead ratio = env step time / (frame_skip x raw step time)."""
    rng = np.random.default_rng(0)
    raws, envs = [], []
    for _ in range(repeats):  # interleaved: machine noise hits both alike
        env.reset(seed=0)
        raws.append(raw_step_rate(env, seconds, rng))
        envs.append(env_step_rate(env, seconds, rng, policy))
    raw, rate = statistics.median(raws), statistics.median(envs)
    skip = env.unwrapped.frame_skip
    return {
        "raw_mj_step_per_s": raw,
        "env_step_per_s": rate,
        "overhead_ratio": (1.0 / rate) / (skip / raw),
        "real_time_factor": rate * env.unwrapped.dt,
    }


def reset_ms(env_id: str, repeats: int) -> float:
    """Return the median time (ms) of ``reset`` with terrain generation, new seed each time."""
    env = gym.make(env_id)
    env.reset(seed=0)
    times = []
    for seed in range(1, repeats + 1):
        start = time.perf_counter()
        env.reset(seed=seed)
        times.append((time.perf_counter() - start) * 1e3)
    env.close()
    return statistics.median(times)


def vector_scaling(env_id: str, seconds: float) -> dict[str, float]:
    """Return env steps/s with 1 process and with 2 (Gymnasium AsyncVectorEnv), and their ratio."""
    rates = {}
    for n in (1, 2):
        venv = gym.vector.AsyncVectorEnv([lambda: gym.make(env_id)] * n, context="fork")
        venv.reset(seed=0)
        steps = max(1, round(seconds / 0.05))
        acts = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, 4)).astype(np.float32)
        start = time.perf_counter()
        for k in range(steps):
            venv.step(acts[k])
        rates[n] = steps * n / (time.perf_counter() - start)
        venv.close()
    return {
        "one_process_steps_per_s": rates[1],
        "two_process_steps_per_s": rates[2],
        "scaling": rates[2] / rates[1],
    }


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
    """Return the peak resident memory (MB) of a fresh process before and after one env runs."""
    code = (
        "import resource, numpy as np, gymnasium as gym, mujoco, zoe_env\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "env = gym.make('ZoeRough-v0'); env.reset(seed=0)\n"
        "for _ in range(200): env.step(np.zeros(4, dtype=np.float32))\n"
        "print(base, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    base, peak = (float(v) / 1024.0 for v in out)  # ru_maxrss is in KiB on Linux
    return {"imports_mb": base, "peak_mb": peak, "env_mb": peak - base}


def profile_step(env_id: str = "ZoeRough-v0", steps: int = 200) -> dict[str, float]:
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


def wall_time(cmd: list[str]) -> float:
    """Return the wall time (s) of a command."""
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - start


def run(quick: bool, full: bool) -> dict[str, Any]:
    """Run every benchmark and return the results."""
    seconds, repeats = (0.5, 1) if quick else (2.0, 3)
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
    rough = ZoeEnv(terrain="rough")
    res["kinematic3d_in_loop"] = overhead(rough, seconds, repeats, Kinematic3D.for_env(rough))
    res["ant_v5"] = overhead(gym.make("Ant-v5"), seconds, repeats)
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
    res["vector_scaling"] = vector_scaling("ZoeRough-v0", 2.0 if quick else 15.0)
    res["video_fps_480"] = video_fps(480, 480, 5 if quick else 40)
    res["memory"] = peak_memory_mb()
    res["profile_rough_step_pct"] = profile_step()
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
    """Return (name, measured, floor, holds) for each floor of issue 8."""
    rough = res["raw_and_env_per_preset"]["rough"]
    rows = [
        ("overhead ratio, rough (<=)", rough["overhead_ratio"], FLOORS["overhead_ratio"]),
        (
            "overhead ratio with Kinematic3D (<=)",
            res["kinematic3d_in_loop"]["overhead_ratio"],
            FLOORS["overhead_ratio_kinematic3d"],
        ),
        ("Algorithm 1, us per call (<=)", res["algorithm1_us"], FLOORS["algorithm1_us"]),
        ("reset ZoeRough-v0, ms (<=)", res["reset_ms"]["ZoeRough-v0"], FLOORS["reset_ms"]),
        ("2-process scaling (>=)", res["vector_scaling"]["scaling"], FLOORS["two_process_scaling"]),
        (
            "real-time factor per core, ZoeRough-v0 (>=)",
            rough["real_time_factor"],
            FLOORS["real_time_factor_per_core"],
        ),
        ("offscreen video 480x480, frames/s (>=)", res["video_fps_480"], FLOORS["video_fps_480"]),
    ]
    return [(n, v, f, v <= f if "(<=)" in n else v >= f) for n, v, f in rows]


def table(res: dict[str, Any]) -> str:
    """Return the results as a text table."""
    lines = [
        f"{'terrain preset':<20} {'raw mj_step/s':>14} {'env.step/s':>11} {'overhead':>9} {'x real time':>12}"
    ]
    for name, r in {
        **res["raw_and_env_per_preset"],
        "rough + Kinematic3D": res["kinematic3d_in_loop"],
        "Ant-v5 (peer)": res["ant_v5"],
    }.items():
        lines.append(
            f"{name:<20} {r['raw_mj_step_per_s']:14.0f} {r['env_step_per_s']:11.1f} "
            f"{r['overhead_ratio']:9.3f} {r['real_time_factor']:12.1f}"
        )
    lines.append("")
    lines.append(
        f"Algorithm 1: {res['algorithm1_us']:.1f} us/call   Algorithm 2: {res['algorithm2_us']:.1f} us/call"
    )
    lines.append("reset (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in res["reset_ms"].items()))
    v = res["vector_scaling"]
    lines.append(
        f"AsyncVectorEnv: 1 process {v['one_process_steps_per_s']:.0f} steps/s, "
        f"2 processes {v['two_process_steps_per_s']:.0f} steps/s, scaling {v['scaling']:.2f}x"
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
    for key in ("wall_leaderboard_s", "wall_leaderboard_second_run_s", "wall_reproduce_s"):
        if key in res:
            lines.append(f"{key}: {res[key]:.1f} s")
    lines.append("")
    lines.append("floors:")
    for name, value, floor, ok in floors(res):
        lines.append(f"  [{'ok' if ok else 'MISS'}] {name:<45} {value:9.2f}   floor {floor:g}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, print the table and write the JSON."""
    parser = argparse.ArgumentParser(prog="zoe bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny repeats: a smoke test (CI)")
    parser.add_argument("--full", action="store_true", help="also time zoe leaderboard and zoe reproduce")
    parser.add_argument("--json", default="benchmarks/results.json", help="where to write the JSON")
    args = parser.parse_args(argv)
    res = run(args.quick, args.full)
    res["floors"] = [{"name": n, "value": v, "floor": f, "holds": ok} for n, v, f, ok in floors(res)]
    print(table(res))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0
