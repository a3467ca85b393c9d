"""The leaderboard: suite versioning, seeds, sandboxed scoring, the store, reports (TESTPLAN 8-10)."""

from __future__ import annotations

import itertools
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from zoe_env.leaderboard import report as rep
from zoe_env.leaderboard.runner import Limits, evaluate
from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess, parse_submission
from zoe_env.leaderboard.suite import SEED_RANGES, load_suite, seed_purpose

ROOT = Path(__file__).resolve().parents[1]
TINY = str(Path(__file__).parent / "data" / "tiny-suite.toml")
BASELINE_2D = str(ROOT / "baselines" / "kinematic_2d.py")
BASELINE_3D = str(ROOT / "baselines" / "kinematic_3d.py")

HOSTILE = """
import os, time, gc
import numpy as np
MODE = {mode!r}

class Policy:
    calls = 0
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        if self.calls < 3:
            return np.zeros(4, dtype=np.float32), None
        if MODE == "raise":
            raise RuntimeError("boom")
        if MODE == "nan":
            return np.array([np.nan, 0, 0, 0], dtype=np.float32), None
        if MODE == "shape":
            return np.zeros(3, dtype=np.float32), None
        if MODE == "hang":
            time.sleep(60)
        if MODE == "exit":
            os._exit(3)
        if MODE == "snoop":
            # the simulator, its RNG and the episode's seed live in another process
            import zoe_env.env
            if any(isinstance(o, zoe_env.env.ZoeEnv) for o in gc.get_objects()):
                raise RuntimeError("reached the evaluator's env")
        return np.full(4, 0.3, dtype=np.float32), None

def make_policy(observation_space, action_space):
    if MODE == "load":
        raise ImportError("missing dependency")
    return Policy()
"""


def _hostile(tmp_path: Path, mode: str) -> str:
    path = tmp_path / f"hostile_{mode}.py"
    path.write_text(HOSTILE.format(mode=mode))
    return str(path)


# -- suite -----------------------------------------------------------------------


def test_default_suite_is_valid_and_uses_only_evaluation_seeds():
    suite = load_suite()
    assert suite.version.startswith("heading-v0+")
    assert {"ramp_left", "ramp_right", "rough"} <= set(suite.scenarios)
    for sc in suite.scenarios.values():
        assert all(seed_purpose(s) == "evaluation" for s in sc.seeds)
    ranges = sorted(SEED_RANGES.values(), key=lambda r: r.start)
    for a, b in itertools.pairwise(ranges):
        assert a.stop <= b.start  # training, tuning and evaluation seeds never overlap
    from zoe_env.reproduce import SCENARIOS

    # the reproduction and the controller tests draw from the training/tuning side only
    assert all(seed_purpose(s) == "training" for sc in SCENARIOS.values() for s in sc.seeds)


def test_changing_a_scenario_changes_the_version(tmp_path):
    text = Path(TINY).read_text()
    base = load_suite(TINY).version
    changed = tmp_path / "changed.toml"
    changed.write_text(text.replace("episode_length = 2.0", "episode_length = 2.5"))
    assert load_suite(str(changed)).version != base
    reseeded = tmp_path / "reseeded.toml"
    reseeded.write_text(text.replace("1900001", "1900002"))
    assert load_suite(str(reseeded)).version != base
    assert load_suite(TINY).version == base  # stable


def test_suite_refuses_training_seeds(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(TINY).read_text().replace("1900000", "42"))
    with pytest.raises(ValueError, match="evaluation range"):
        load_suite(str(bad))


def test_rows_of_two_versions_are_never_ranked_together(tmp_path):
    suite = load_suite(TINY)
    row = {"suite_version": "other+123", "entry": "x"}
    with pytest.raises(ValueError, match="another suite version"):
        rep.build_report(suite, [row])


# -- sandbox ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mode", "reason"),
    [
        ("raise", "predict raised RuntimeError: boom"),
        ("nan", "non-finite"),
        ("shape", "shape (3,)"),
        ("hang", "timeout"),
        ("exit", "died"),
    ],
)
def test_hostile_policy_fails_with_its_reason(tmp_path, mode, reason):
    proc = PolicyProcess(_hostile(tmp_path, mode), step_timeout=1.0)
    import numpy as np

    obs = np.zeros(24)
    proc.act(obs, True)
    proc.act(obs, False)
    with pytest.raises(PolicyFailure, match=reason.replace("(", r"\(").replace(")", r"\)")):
        proc.act(obs, False)
    proc.close()


def test_failing_load_is_reported(tmp_path):
    proc = PolicyProcess(_hostile(tmp_path, "load"))
    with pytest.raises(PolicyFailure, match="loading failed: ImportError"):
        proc.start()


def test_hostile_entries_are_contained_and_the_run_goes_on(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    specs = [_hostile(tmp_path, m) for m in ("raise", "hang", "snoop")] + [BASELINE_2D]
    subs = [parse_submission(s) for s in specs]
    limits = Limits(step=1.0, episode=120.0)
    ran = evaluate(subs, suite, store, scenarios=["flat_short"], workers=2, limits=limits)
    assert ran == 8
    rows = store.rows(suite.version)
    by_entry = {}
    for r in rows:
        by_entry.setdefault(r["entry"], []).append(r)
    assert all(r["status"] == "failed" and "boom" in r["reason"] for r in by_entry["hostile_raise"])
    assert all(r["status"] == "failed" and "timeout" in r["reason"] for r in by_entry["hostile_hang"])
    assert all(r["status"] == "ok" and r["completed"] for r in by_entry["hostile_snoop"])  # found nothing
    assert all(r["status"] == "ok" and r["completed"] for r in by_entry["kinematic_2d"])
    report = rep.build_report(suite, rows)
    assert report["entries"][0]["entry"] in ("kinematic_2d", "hostile_snoop")
    assert {e["entry"] for e in report["entries"][-2:]} == {"hostile_raise", "hostile_hang"}


# -- store, determinism, reports -----------------------------------------------------


def test_scoring_twice_gives_identical_numbers_and_resumes(tmp_path):
    suite = load_suite(TINY)
    subs = [parse_submission(BASELINE_2D), parse_submission(BASELINE_3D)]
    reports = []
    for k in range(2):
        store = Store(tmp_path / f"run{k}.db")
        assert evaluate(subs, suite, store, workers=2) == 10
        assert evaluate(subs, suite, store, workers=2) == 0  # resumed: nothing left to do
        reports.append(rep.build_report(suite, store.rows(suite.version)))
        store.close()
    strip = [{e["entry"]: e["scenarios"] for e in r["entries"]} for r in reports]
    for entry in strip[0].values():
        for sc in entry.values():
            sc.pop("failures")
    for entry in strip[1].values():
        for sc in entry.values():
            sc.pop("failures")
    assert json.dumps(strip[0], sort_keys=True) == json.dumps(strip[1], sort_keys=True)
    r = reports[0]
    assert r["suite_version"] == suite.version and r["seeds"] == 5 and "mujoco" in r["versions"]
    assert r["entries"][0]["scenarios"]["flat_short"]["env_id"] == "ZoeFlat-v0"
    for e in r["entries"]:
        for sc in e["scenarios"].values():
            low, high = sc["ci95"]
            assert low <= sc["mean_abs_final_heading_error_deg"] <= high
    md = rep.to_markdown(r)
    assert suite.version in md and "| rank |" in md
    assert json.loads(rep.to_json(r))["suite_version"] == suite.version
    paths = rep.plot(r, str(tmp_path / "plots"))
    assert any(p.endswith("leaderboard_scenarios.png") for p in paths)


def test_the_table_keeps_long_entry_names_in_their_own_columns():
    def entry(rank, name, mean):
        scenario = {
            "mean_abs_final_heading_error_deg": mean,
            "ci95": [mean - 0.1, mean + 0.1],
            "failures": [],
        }
        return {
            "rank": rank,
            "entry": name,
            "score_deg": mean,
            "rms_heading_error_deg": 1.0,
            "completion": 1.0,
            "complete_suite": True,
            "scenarios": {"rough_randomised": scenario, "ramp_left": scenario},
        }

    long_name = "residual_kinematic3d:a_rather_long_model_name"
    report = {
        "versions": {"zoe-env": "0"},
        "suite_version": "s+1",
        "seeds": 2,
        "date": "2026-12-15",
        "entries": [entry(1, "kinematic_3d", 0.9), entry(2, long_name, 0.3)],
    }
    lines = rep.to_table(report).splitlines()
    ranked = [line for line in lines if line.lstrip().startswith(("1 ", "2 "))]
    # the score column starts at the same place on every row, after the longest name
    assert len({line.index(".", line.index("kinematic")) for line in ranked}) == 1
    assert all(long_name not in line or f"{long_name} " in line for line in ranked)
    start = lines.index("mean |final heading error| (deg) [95 % bootstrap CI] per scenario") + 1
    scenario_table = lines[start : start + 3]
    assert f"kinematic_3d {long_name}" in " ".join(scenario_table[0].split())
    assert len({len(line) for line in scenario_table}) == 1  # every row as wide as the header


def test_kill_minus_9_loses_no_finished_episode(tmp_path):
    db = tmp_path / "kill.db"
    cmd = [
        sys.executable,
        "-m",
        "zoe_env.cli",
        "leaderboard",
        "--suite",
        TINY,
        "--db",
        str(db),
        "--workers",
        "1",
        "--entry",
        BASELINE_2D,
        "--entry",
        BASELINE_3D,
    ]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 120
    count = 0
    while time.time() < deadline and count < 2:
        time.sleep(0.5)
        if db.exists():
            try:
                with sqlite3.connect(db, timeout=5) as con:
                    count = con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
            except sqlite3.OperationalError:
                count = 0
    assert count >= 2, "the run stored nothing within 120 s"
    os.killpg(proc.pid, signal.SIGKILL)  # the evaluator and all its workers, mid-run
    proc.wait()
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        before = con.execute("SELECT entry, scenario, seed, final_heading_error_deg FROM episodes").fetchall()
    assert len(before) >= 2
    assert len(before) < 10, "the run finished before it was killed; the test proves nothing"
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{10 - len(before)} episodes evaluated now" in done.stdout
    with sqlite3.connect(db) as con:
        after = con.execute("SELECT entry, scenario, seed, final_heading_error_deg FROM episodes").fetchall()
    assert len(after) == 10 and set(before) <= set(after)


def test_evaluate_cli_scores_any_seeds(tmp_path):
    out = tmp_path / "eval.json"
    cmd = [
        sys.executable,
        "-m",
        "zoe_env.cli",
        "evaluate",
        "--policy",
        BASELINE_3D,
        "--suite",
        TINY,
        "--scenario",
        "flat_short",
        "--seeds",
        "5-6",
        "--db",
        str(tmp_path / "e.db"),
        "--json",
        str(out),
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    sc = doc["entries"][0]["scenarios"]["flat_short"]
    assert sc["seeds"] == [5, 6] and sc["completion"] == 1.0


def test_default_leaderboard_ranks_3d_above_2d(tmp_path):
    """The main job: every entry on the default suite (about five minutes on 2 cores)."""
    md = tmp_path / "board.md"
    cmd = [
        sys.executable,
        "-m",
        "zoe_env.cli",
        "leaderboard",
        "--db",
        str(tmp_path / "board.db"),
        "--markdown",
        str(md),
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr
    ranked = [
        line.split()[1] for line in done.stdout.splitlines() if line.strip()[:1].isdigit() and "%" in line
    ]
    # the paper's result; agents/entries.txt may rank trained entries anywhere around them
    assert ranked.index("kinematic_3d") < ranked.index("kinematic_2d")
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "0 episodes evaluated now" in again.stdout
    assert "| kinematic_3d |" in md.read_text()


def test_ray_cluster_runs_the_episodes(tmp_path, monkeypatch):
    """--ray ADDRESS: a local Ray head started here, episodes run as its tasks."""
    import secrets

    import ray  # the cluster extra: make test installs it

    ray_bin = str(Path(sys.executable).parent / "ray")
    port = "6391"
    # Ray 2.5x+ clusters require token authentication: a token of our own, never ~/.ray
    token = tmp_path / "ray_token"
    token.write_text(secrets.token_hex(32))
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    env = dict(os.environ)
    subprocess.run(
        [
            ray_bin,
            "start",
            "--head",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
        ],
        check=True,
        capture_output=True,
        env=env,
        timeout=180,
    )
    try:
        suite = load_suite(TINY)
        store = Store(tmp_path / "ray.db")
        subs = [parse_submission(BASELINE_2D)]
        ran = evaluate(subs, suite, store, scenarios=["flat_short"], ray_address=f"127.0.0.1:{port}")
        assert ran == 2 and not ray.is_initialized()
        rows = store.rows(suite.version)
        local = Store(tmp_path / "local.db")
        evaluate(subs, suite, local, scenarios=["flat_short"], workers=1)
        # the same numbers as the local pool, bit for bit
        key = [(r["seed"], r["final_heading_error_deg"]) for r in rows]
        assert key == [(r["seed"], r["final_heading_error_deg"]) for r in local.rows(suite.version)]
    finally:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, env=env, timeout=120)


def test_sb3_and_residual_submissions(tmp_path):
    """An SB3 .zip, and a residual on a named base: a zero-scale residual scores as its base."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    import zoe_env  # noqa: F401

    model_path = tmp_path / "ppo_untrained.zip"
    PPO("MlpPolicy", gym.make("ZoeFlat-v0"), seed=0, device="cpu", n_steps=64).save(model_path)
    suite = load_suite(TINY)
    store = Store(tmp_path / "sb3.db")
    specs = [f"sb3:PPO:{model_path}", f"residual:kinematic3d:PPO:{model_path}:0.0", BASELINE_3D]
    subs = [parse_submission(s) for s in specs]
    assert evaluate(subs, suite, store, scenarios=["flat_short"], workers=2) == 6
    rows = store.rows(suite.version)
    by = {}
    for r in rows:
        by.setdefault(r["entry"], []).append(r)
    assert all(r["status"] == "ok" for r in rows)
    residual = [r["final_heading_error_deg"] for r in by["residual_kinematic3d:ppo_untrained"]]
    base = [r["final_heading_error_deg"] for r in by["kinematic_3d"]]
    assert residual == base
    with pytest.raises(ValueError, match="residual:BASE"):
        parse_submission(f"residual:telepathy:PPO:{model_path}")
