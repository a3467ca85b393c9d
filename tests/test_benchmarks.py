"""Smoke test of the benchmark runner (its numbers are not asserted: machines are noisy)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import SubprocVecEnv

import zoe_env  # noqa: F401  (registers the env ids)
from benchmarks.vector_scaling import drive_vector, lock_step

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_runner_quick(tmp_path):
    out = tmp_path / "bench.json"
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", "--json", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    res = json.loads(out.read_text())
    assert set(res["raw_and_env_per_preset"]) >= {"rough", "flat", "ramp_left"}
    assert res["ant_v5"]["raw_mj_step_per_s"] > 0 and res["algorithm1_us"] > 0
    assert {f["name"] for f in res["floors"]} and "floors:" in done.stdout
    scaling = res["vector_scaling"]
    approx = pytest.approx
    assert scaling["raw_physics_scaling"] == approx(scaling["raw_physics_2"] / scaling["raw_physics_1"])
    # each vector env is also measured against the same round's ceiling and in-process env
    for name in ("async_vector_env", "subproc_vec_env"):
        ratio = scaling[f"{name}_2"] / scaling[f"{name}_1"]
        assert scaling[f"{name}_scaling"] == approx(ratio)
        assert scaling[f"{name}_of_ceiling"] == approx(ratio / scaling["raw_physics_scaling"])
        assert scaling[f"{name}_one_worker_vs_direct"] == approx(scaling[f"{name}_1"] / scaling["direct"])
    assert scaling["scaling"] == scaling[f"{scaling['best']}_scaling"]
    assert len(scaling["rounds"]["raw_physics_scaling"]) == len(scaling["rounds"]["direct"]) >= 1
    # a lock-step vector env waits for its slower worker: never less than the workers' mean
    assert scaling["clocked_1_lock_step_factor"] == 1.0 and scaling["clocked_2_lock_step_factor"] >= 1.0
    assert scaling["clocked_2_slowest_ms"] >= scaling["clocked_2_busy_ms"] > 0
    for k in (1, 2):  # the factor is the slower worker over the mean; the rest of the wall is the round trip
        c = {key[len(f"clocked_{k}_") :]: v for key, v in scaling.items() if key.startswith(f"clocked_{k}_")}
        assert c["lock_step_factor"] == approx(c["slowest_ms"] / c["busy_ms"])
        assert c["round_trip_ms"] == approx(c["wall_ms"] - c["slowest_ms"])
    assert scaling["trajectories_lock_step_factor"] >= 1.0
    assert "lock step x" in done.stdout
    spread = res["step_spread"]
    assert spread["steps"] >= 100 and spread["step_cv"] > 0 and spread["collision_cv"] > 0
    assert res["vector_scaling_info_truth_on"]["env_kwargs"] == {"info_truth": True}
    assert "rough, info_truth=True" in res["raw_and_env_per_preset"]
    assert res["kinematic_3d_in_loop_info_truth_on"]["overhead_ratio"] > 0
    # the controller's part of its overhead ratio is measured, and is part of it
    k3d = res["kinematic_3d_in_loop"]
    assert k3d["policy_us_per_step"] > 0 and 0 < k3d["policy_share_of_ratio"] < k3d["overhead_ratio"]
    share = 1e-6 * k3d["policy_us_per_step"] * k3d["env_step_per_s"] * k3d["overhead_ratio"]
    assert k3d["policy_share_of_ratio"] == approx(share)
    assert "policy_us_per_step" not in res["raw_and_env_per_preset"]["rough"]
    # every ratio floor is checked with the default info and with the opt-in truth
    names = [f["name"] for f in res["floors"]]
    assert sum("info_truth=True" in n for n in names) == 3 and len(names) == 12
    grid = res["grid_speedup"]
    assert grid["coarse_m"] == 0.125 and grid["fine_m"] == 0.10
    assert grid["speedup"] == approx(grid["coarse_env_step_per_s"] / grid["fine_env_step_per_s"])
    assert res["reset_settling_ms"]["ZoeRough-v1"] > 0 and res["reset_ms"]["ZoeRough-v1"] > 0
    env = gym.make("ZoeRough-v1").unwrapped
    for name, row in res["raw_and_env_per_preset"].items():  # each figure from the two rates it names
        assert row["real_time_factor"] == approx(row["env_step_per_s"] * env.dt), name
        assert row["raw_real_time_factor"] == approx(row["raw_mj_step_per_s"] * env.model.opt.timestep), name
        assert row["overhead_ratio"] == approx(row["raw_real_time_factor"] / row["real_time_factor"]), name
    for floor in res["floors"]:  # a floor holds exactly when its value is on the right side of it
        below = floor["name"].endswith("(<=)")
        assert floor["holds"] == (
            floor["value"] <= floor["floor"] if below else floor["value"] >= floor["floor"]
        )


def test_one_and_two_workers_drive_the_same_trajectories():
    """The 2-process scaling's premise: one worker from seed s + 1 is worker 1 of two from s."""
    rng = np.random.default_rng(3)
    # forward with noise, so that both rovers leave the flat start pad onto their seeds' terrain
    actions = np.clip(0.6 + 0.3 * rng.standard_normal((40, 2, 4)), -1, 1).astype(np.float32)
    fns = [lambda: gym.make("ZoeRough-v1")]
    classes = (
        lambda n: gym.vector.AsyncVectorEnv(fns * n, context="fork"),  # as the runner makes them
        lambda n: SubprocVecEnv(fns * n, start_method="fork"),
    )
    for make in classes:
        one, two = make(1), make(2)
        try:
            each = [drive_vector(one, 7 + i, actions[:, i : i + 1])[1][0] for i in (0, 1)]
            seconds, both = drive_vector(two, 7, actions)
            again = drive_vector(one, 8, actions[:, :1])[1][0]  # seed 8 under worker 0's actions
        finally:
            one.close()
            two.close()
        assert seconds > 0 and both.shape == (2, *each[0].shape)
        np.testing.assert_array_equal(both[0], each[0])
        np.testing.assert_array_equal(both[1], each[1])
        # and the seed and the actions each change the trajectory, so the match is not trivial
        assert not np.array_equal(each[0], each[1]) and not np.array_equal(again, each[1])
        assert not np.array_equal(again, each[0])


def test_lock_step_splits_a_vector_step_into_the_slower_worker_and_the_round_trip():
    # two workers, two steps: 1 ms and 3 ms for the first, 2 ms and 1 ms for the second
    busy = np.array([[1e-3, 3e-3], [2e-3, 1e-3]])
    split = lock_step(10e-3, busy)  # 10 ms of wall time for the two vector steps
    assert split["slowest_ms"] == pytest.approx((2 + 3) / 2)  # the slower worker at each step
    assert split["busy_ms"] == pytest.approx((1.5 + 2) / 2)
    assert split["lock_step_factor"] == pytest.approx(5 / 3.5)
    assert split["round_trip_ms"] == pytest.approx((10 - 5) / 2) and split["wall_ms"] == pytest.approx(5)
    # one worker waits for nobody
    assert lock_step(4e-3, busy[:1])["lock_step_factor"] == 1.0


def test_the_suite_design_spread_is_the_leaderboards_stratified_bootstrap():
    """The design study's analytic SE of a paired difference agrees with the leaderboard's own
    bootstrap on the tuning pool (within the bootstrap's n / (n - 1) and its resampling noise)."""
    from benchmarks.suite_design import design_se
    from zoe_env.leaderboard.scoring import compare
    from zoe_env.leaderboard.suite import load_suite

    pool = json.loads((ROOT / "tests" / "data" / "audit-episodes.json").read_text())
    labels = np.array([ep[0] for ep in pool["episodes"]])
    strata = list(dict.fromkeys(labels))
    scores = {k: np.asarray(v) for k, v in pool["tracks"]["path_following"].items()}
    _, pairs = compare(scores, labels, load_suite().rule)
    for c in pairs:
        d = 100.0 * (scores[c.a] - scores[c.b])
        sigma = {s: float(np.std(d[labels == s], ddof=1)) for s in strata}
        counts = {s: float(np.sum(labels == s)) for s in strata}
        assert design_se(sigma, counts) == pytest.approx(c.se, rel=0.08), (c.a, c.b)


def test_neyman_and_the_joint_optimum_beat_every_other_allocation_of_the_same_cost():
    from benchmarks.suite_design import design_se, joint_optimum, neyman

    rng = np.random.default_rng(0)
    strata = [f"s{k}" for k in range(6)]
    sigma = {s: float(v) for s, v in zip(strata, rng.uniform(5, 40, 6), strict=True)}
    other = {s: float(v) for s, v in zip(strata, rng.uniform(5, 40, 6), strict=True)}
    cost = {s: float(v) for s, v in zip(strata, rng.uniform(5, 50, 6), strict=True)}
    budget = 3000.0
    best = neyman(sigma, cost, budget)
    joint = joint_optimum([sigma, other], cost, budget)
    for counts in (best, joint):
        assert sum(counts[s] * cost[s] for s in strata) == pytest.approx(budget)
    for _ in range(200):  # random allocations of the same budget
        w = rng.dirichlet(np.ones(6))
        counts = {s: budget * w[k] / cost[s] for k, s in enumerate(strata)}
        assert design_se(sigma, best) <= design_se(sigma, counts) + 1e-9
        worst = max(design_se(sigma, counts), design_se(other, counts))
        assert max(design_se(sigma, joint), design_se(other, joint)) <= worst * (1 + 1e-4)
    # the figure of merit MDD x sqrt(CPU-s) is a property of the design, not of its size
    doubled = {s: 2 * n for s, n in best.items()}
    assert design_se(sigma, doubled) * np.sqrt(2 * budget) == pytest.approx(
        design_se(sigma, best) * np.sqrt(budget)
    )


def test_the_control_variate_estimate_finds_a_covariate_that_predicts_and_refuses_noise():
    """The nested leave-one-out keeps a covariate that explains the difference (ratio far below 1)
    and, given only noise, ends near 1: it does not choose on the held-out episode."""
    from benchmarks.control_variates import nested_ratio

    rng = np.random.default_rng(3)
    x = rng.normal(size=16)
    d = 5.0 * x + rng.normal(scale=1.0, size=16)
    ratio, chosen = nested_ratio(d, {"signal": x, "noise": rng.normal(size=16)})
    assert ratio < 0.2 and chosen["signal"] >= 15
    ratios = [
        nested_ratio(rng.normal(size=16), {f"n{k}": rng.normal(size=16) for k in range(8)})[0]
        for _ in range(60)
    ]
    assert 0.9 < float(np.median(ratios)) < 1.5
