"""Measure the physics choices of the model: timestep, control rate, wheel geometry, hfield resolution.

Run: ``python benchmarks/physics_choices.py`` (about 4 minutes on 2 cores). For each
candidate it drives the paper's ramp (left wheels, 0.15 m/s, straight) with the 2-D and the
3-D controller and reports the final heading errors, the share of the 2-D error the 3-D law
removes ("3-D cut"), and the physics speed as a ratio to the chosen configuration measured in
the same run. The figures are copied into ``assets/zoe/README.md``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from zoe_env import terrain
from zoe_env.controllers import Kinematic2D, Kinematic3D
from zoe_env.env import ZoeEnv
from zoe_env.rollout import run_episode


def _timestep(dt: float) -> Callable[[mujoco.MjSpec], None]:
    def edit(spec: mujoco.MjSpec) -> None:
        spec.option.timestep = dt

    return edit


def _sphere_wheels(spec: mujoco.MjSpec) -> None:
    for name in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr"):
        geom = spec.geom(name)
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [0.325, 0, 0]


def ramp(resolution: float = 0.1, control_rate: float = 20.0, edit: Any = None) -> dict[str, float]:
    """Return the 2-D and 3-D final heading errors (deg) on the paper's left ramp and the speed."""
    cfg = terrain.RampConfig(side="left", resolution=resolution)
    out: dict[str, float] = {}
    sim_time = 0.0
    elapsed = 0.0
    for name, cls in (("2d", Kinematic2D), ("3d", Kinematic3D)):
        env = ZoeEnv(terrain=cfg, speed=0.15, episode_length=9.0, control_rate=control_rate, model_edit=edit)
        policy = cls.for_env(env)
        start = time.perf_counter()
        summary = run_episode(env, policy, seed=0)
        elapsed += time.perf_counter() - start
        sim_time += summary.time_s
        out[name] = summary.final_heading_error_deg
    out["cut_pct"] = 100.0 * (1.0 - abs(out["3d"]) / abs(out["2d"]))
    out["real_time_factor"] = sim_time / elapsed
    return out


def straight_drift(edit: Any = None) -> float:
    """Return the heading drift (deg) of a 20 m straight 2-D run on flat ground."""
    env = ZoeEnv(terrain="flat", speed=0.5, episode_length=20.0, model_edit=edit)
    summary = run_episode(env, Kinematic2D.for_env(env), seed=0)
    return summary.final_heading_error_deg


def rough_speed(resolution: float, seconds: float = 10.0) -> float:
    """Return physics steps per second on the paper's rough terrain at ``resolution``."""
    env = ZoeEnv(terrain=terrain.RoughConfig(resolution=resolution), episode_length=20.0)
    policy = Kinematic2D.for_env(env)
    obs, _ = env.reset(seed=0)
    n = round(seconds / env.dt)
    start = time.perf_counter()
    for k in range(n):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(action)
    return n * env.frame_skip / (time.perf_counter() - start)


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()
    chosen = ramp()
    base = chosen["real_time_factor"]
    rows = [("chosen: dt 2 ms, 20 Hz, cylinder, hfield 10 cm", chosen)]
    rows.append(("dt 1 ms", ramp(edit=_timestep(0.001))))
    for rate in (10.0, 50.0, 100.0):
        rows.append((f"control {rate:.0f} Hz", ramp(control_rate=rate)))
    rows.append(("hfield 2 cm", ramp(resolution=0.02)))
    rows.append(("hfield 5 cm", ramp(resolution=0.05)))
    rows.append(("sphere wheels", ramp(edit=_sphere_wheels)))
    print("Ramp under the left wheels, 0.15 m/s (paper: 2-D 2.4 deg, 3-D eliminates it)")
    print(f"{'candidate':<48} {'2-D (deg)':>9} {'3-D (deg)':>9} {'3-D cut':>8} {'speed':>6}")
    for name, r in rows:
        speed = r["real_time_factor"] / base
        print(f"{name:<48} {r['2d']:9.2f} {r['3d']:9.2f} {r['cut_pct']:7.0f}% {speed:6.2f}")
    print(f"(speed: real-time factor against the chosen configuration's {base:.1f} x real time)")
    print()
    print("Flat ground, 20 m straight, 2-D law: heading drift")
    cylinder, sphere = straight_drift(), straight_drift(_sphere_wheels)
    print(f"  cylinder wheels: {cylinder:+.4f} deg   sphere wheels: {sphere:+.4f} deg")
    print()
    print("Rough terrain (sigma 0.15 m, l 0.75 m): physics speed against heightfield resolution")
    speeds = {res: rough_speed(res) for res in (0.025, 0.05, 0.1, 0.2)}
    for res, sps in speeds.items():
        print(f"  {res * 100:4.1f} cm: {sps:8.0f} steps/s  ({sps / speeds[0.1]:.2f} x the 10 cm default)")
    print(f"(a 20 m rough episode at 0.5 m/s is {20 / 0.5 * 500:.0f} physics steps)")


if __name__ == "__main__":
    main()
