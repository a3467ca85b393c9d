"""Smoke test of the benchmark runner (its numbers are not asserted: machines are noisy)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
    for key in ("raw_physics_scaling", "async_vector_env_scaling", "subproc_vec_env_scaling", "direct"):
        assert scaling[key] > 0
    # each vector env is also measured against the same round's ceiling and in-process env
    for name in ("async_vector_env", "subproc_vec_env"):
        assert scaling[f"{name}_of_ceiling"] > 0 and scaling[f"{name}_one_worker_vs_direct"] > 0
    assert len(scaling["rounds"]["raw_physics_scaling"]) == len(scaling["rounds"]["direct"]) >= 1
    assert res["vector_scaling_info_truth_on"]["env_kwargs"] == {"info_truth": True}
    assert "rough, info_truth=True" in res["raw_and_env_per_preset"]
    assert res["kinematic3d_in_loop_info_truth_on"]["overhead_ratio"] > 0
    # the controller's part of its overhead ratio is measured, and is part of it
    k3d = res["kinematic3d_in_loop"]
    assert k3d["policy_us_per_step"] > 0 and 0 < k3d["policy_share_of_ratio"] < k3d["overhead_ratio"]
    assert "policy_us_per_step" not in res["raw_and_env_per_preset"]["rough"]
    # every ratio floor is checked with the default info and with the opt-in truth
    names = [f["name"] for f in res["floors"]]
    assert sum("info_truth=True" in n for n in names) == 3 and len(names) == 11
    assert res["reset_settling_ms"]["ZoeRough-v0"] > 0 and res["reset_ms"]["ZoeRough-v0"] > 0
    rough = res["raw_and_env_per_preset"]["rough"]
    assert rough["raw_real_time_factor"] > 0 and rough["real_time_factor"] > 0
