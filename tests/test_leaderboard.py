"""The leaderboard: the suite and its version, screening, contained policies, the store, the report."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from zoe_env.leaderboard import report as rep
from zoe_env.leaderboard import screening
from zoe_env.leaderboard.entries import ALL, DEFAULT, baselines_dir, default_specs
from zoe_env.leaderboard.runner import Limits, evaluate, plan
from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess, parse_submission
from zoe_env.leaderboard.suite import AUDIT_RANGE, SEED_RANGES, _parse, load_suite, read_looks, seed_purpose

ROOT = Path(__file__).resolve().parents[1]
TINY = str(Path(__file__).parent / "data" / "tiny-suite.toml")
BASELINE_2D = str(baselines_dir() / "kinematic_2d.py")
BASELINE_3D = str(baselines_dir() / "kinematic_3d.py")
PURSUIT = str(baselines_dir() / "pure_pursuit.py")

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
        if MODE == "zero":
            return np.zeros(4, dtype=np.float32), None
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


# -- the suite ---------------------------------------------------------------------------


def _v0_seeds() -> set[int]:
    data = tomllib.loads((ROOT / "docs" / "history" / "heading-v0.toml").read_text())
    return {int(s) for sc in data["scenarios"].values() for s in sc["seeds"]}


def test_the_default_suite_scores_eight_feasible_episodes_a_stratum_on_fresh_seeds():
    suite = load_suite()
    assert suite.name == "heading-v1" and suite.tracks == ("feedforward", "path_following")
    assert len(suite.strata) == 8
    for stratum in suite.strata.values():
        assert len(stratum.episodes()) >= 8, stratum.name
    seeds = suite.seeds()
    assert all(seed_purpose(s) == "evaluation" and s >= 1_100_000 and s not in AUDIT_RANGE for s in seeds)
    # disjoint from heading-v0's seeds and from every look logged outside this suite
    assert not seeds & _v0_seeds()
    history = [
        json.loads(line)
        for f in (ROOT / "docs" / "history").glob("*.looks.jsonl")
        for line in f.read_text().splitlines()
        if line
    ]
    assert history and not seeds & {s for look in history for s in look["seeds"]}
    # every look at this suite's seeds is logged, the screening among them
    looks = read_looks(suite)
    assert any(look["what"].startswith("screening") for look in looks)
    assert all({"date", "code_hash", "what", "why", "seeds"} <= set(look) for look in looks)


def _tiny() -> dict:
    return tomllib.loads(Path(TINY).read_text())


def test_the_version_follows_the_rule_and_the_resolved_config_but_not_the_descriptions():
    base = _parse(_tiny(), None, "tiny").version
    worded = _tiny()
    worded["description"] = "another wording"
    worded["strata"]["flat"]["description"] = "two metres, flat"
    assert _parse(worded, None, "tiny").version == base
    ruled = _tiny()
    ruled["rule"]["heading_cap_deg"] = 20.0
    assert _parse(ruled, None, "tiny").version != base
    explicit = _tiny()  # the same configuration written out: the same version
    explicit["strata"]["flat"]["cases"]["short"]["kwargs"]["command"] = {"speed": 0.5}
    assert _parse(explicit, None, "tiny").version == base
    faster = _tiny()
    faster["strata"]["flat"]["cases"]["short"]["kwargs"]["command"] = {"speed": 0.6}
    assert _parse(faster, None, "tiny").version != base
    screened = _parse(_tiny(), {"stress": {"rough/short": [1200011]}}, "tiny")
    assert screened.version != base and screened.strata["rough"].cases[0].seeds == (1200010, 1200012)


def test_a_changed_env_default_changes_the_version(monkeypatch):
    from zoe_env import config

    base = _parse(_tiny(), None, "tiny").version
    monkeypatch.setitem(config.PRESETS, "flat", {**config.PRESETS["flat"], "command": {"speed": 0.45}})
    assert _parse(_tiny(), None, "tiny").version != base


def test_the_suite_refuses_seeds_outside_the_evaluation_range():
    for seed in (5, SEED_RANGES["tuning"].start, AUDIT_RANGE.start + 3):
        bad = _tiny()
        bad["strata"]["flat"]["cases"]["short"]["seeds"] = [seed]
        with pytest.raises(ValueError, match="outside the evaluation range"):
            _parse(bad, None, "tiny")


def test_the_screening_drops_exactly_the_seeds_no_reference_controller_completes():
    candidates = [("s", "c", "ZoeFlat-v1", {}, seed) for seed in range(1200100, 1200108)]
    completes_by = {
        "kinematic_3d": {1200100, 1200101},
        "kinematic_2d": {1200102},
        "pure_pursuit": set(),
        "stanley": {1200107},
    }
    asked = []

    def completes(task):
        asked.append(task)
        controller, _, _, seed = task
        return seed in completes_by[controller]

    result = screening.screen(candidates, completes)
    assert result["stress"] == {"s/c": [1200103, 1200104, 1200105, 1200106]}
    assert result["completed_by"]["s/c/1200107"] == "stanley"
    # completion only: a seed any controller completes is not asked again
    assert sum(1 for t in asked if t[3] == 1200100) == 1


def test_the_shipped_entries_and_their_declarations():
    assert set(DEFAULT) < set(ALL) and len(default_specs()) == len(DEFAULT)
    k3d, pursuit = parse_submission(BASELINE_3D), parse_submission(PURSUIT)
    assert k3d.feedforward_only and k3d.run_tracks(("feedforward", "path_following")) == ("feedforward",)
    assert k3d.scored_tracks(("feedforward", "path_following")) == ("feedforward", "path_following")
    assert pursuit.tracks == ("path_following",) and pursuit.run_tracks(
        ("feedforward", "path_following")
    ) == ("path_following",)


def test_a_baseline_is_registered_by_its_own_files_declaration_without_running_it(tmp_path):
    # the shipped files' declarations: the published five, and three more with --all (a new file
    # joins either set by its declaration alone)
    assert {"kinematic_2d", "kinematic_3d", "heading_pi", "pure_pursuit", "stanley"} <= set(DEFAULT)
    assert {"kinematic_3d_theta_only", "kinematic_3d_s_only", "heading_loop"} <= set(ALL) - set(DEFAULT)
    (tmp_path / "shown.py").write_text('LEADERBOARD = "default"\ndef make_policy(o, a):\n    return None\n')
    (tmp_path / "extra.py").write_text('LEADERBOARD = "more"\n')
    (tmp_path / "helper.py").write_text("import sys\n")
    loud = tmp_path / "loud.py"
    loud.write_text(f'open({str(tmp_path / "touched")!r}, "w")\nLEADERBOARD = "default"\n')
    from zoe_env.leaderboard.entries import declared_entries

    (tmp_path / "zz_feedforward.py").write_text('LEADERBOARD = "default"\nFEEDFORWARD_FIELDS_ONLY = True\n')
    declared = declared_entries(tmp_path)
    assert declared == {"extra": "more", "loud": "default", "shown": "default", "zz_feedforward": "default"}
    # the listing order: the default entries, the feedforward-field laws first, then the rest
    assert list(declared) == ["zz_feedforward", "loud", "shown", "extra"]
    assert not (tmp_path / "touched").exists()  # read, never run
    (tmp_path / "bad.py").write_text('LEADERBOARD = "published"\n')
    with pytest.raises(ValueError, match=r"bad\.py: LEADERBOARD must be one of \('default', 'more'\)"):
        declared_entries(tmp_path)
    (tmp_path / "bad.py").write_text("LEADERBOARD = KIND\n")
    with pytest.raises(ValueError, match="as a plain string, got KIND"):
        declared_entries(tmp_path)
    (tmp_path / "bad.py").write_text('LEADERBOARD: str = "more"\n')  # annotated: read as well
    assert declared_entries(tmp_path)["bad"] == "more"
    for text, match in (
        ('LEADERBOARD = "more"\nLEADERBOARD = "default"\n', "declared 2 times"),
        ('LEADERBOARD, X = "more", 1\n', "assigned alone"),
        ("LEADERBOARD = (\n", "must parse as Python"),
    ):
        (tmp_path / "bad.py").write_text(text)
        with pytest.raises(ValueError, match=rf"bad\.py: .*{match}"):
            declared_entries(tmp_path)


def test_a_submission_without_make_policy_is_refused_when_parsed(tmp_path):
    bad = tmp_path / "empty.py"
    bad.write_text("POLICY = None\n")
    with pytest.raises(ValueError, match="defines no make_policy"):
        parse_submission(str(bad))
    wrong = tmp_path / "wrong.py"
    wrong.write_text("TRACKS = ('racing',)\ndef make_policy(o, a):\n    return None\n")
    with pytest.raises(ValueError, match="TRACKS must name"):
        parse_submission(str(wrong))
    # parsing reads the source: module-level code never runs in the parent
    loud = tmp_path / "loud.py"
    loud.write_text(
        f"open({str(tmp_path / 'touched')!r}, 'w').write('x')\ndef make_policy(o, a):\n    return None\n"
    )
    parse_submission(str(loud))
    assert not (tmp_path / "touched").exists()


# -- contained policies -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mode", "reason"),
    [
        ("raise", "boom"),
        ("nan", "non-finite"),
        ("shape", "shape (3,)"),
        ("hang", "timeout"),
        ("exit", "died"),
    ],
)
def test_hostile_policy_fails_with_its_reason(tmp_path, mode, reason):
    proc = PolicyProcess(_hostile(tmp_path, mode), "path_following", step_timeout=1.0)
    obs = np.zeros(18)
    proc.act(obs, True)
    proc.act(obs, False)
    with pytest.raises(PolicyFailure, match=reason.replace("(", r"\(").replace(")", r"\)")):
        proc.act(obs, False)
    proc.close()


def test_failing_load_is_reported(tmp_path):
    proc = PolicyProcess(_hostile(tmp_path, "load"), "feedforward")
    with pytest.raises(PolicyFailure, match="loading failed: ImportError"):
        proc.start()


def test_hostile_entries_are_contained_and_the_run_goes_on(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    subs = [parse_submission(s) for s in [_hostile(tmp_path, m) for m in ("raise", "hang")] + [BASELINE_2D]]
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    tasks = plan(subs, suite, store, flat)
    assert len(tasks) == 2 * 2 * 2 + 2  # two seeds: the hostile ones on both tracks, the 2-D law once
    ran = evaluate(tasks, store, workers=2, limits=Limits(step=1.0, episode=120.0))
    assert ran == len(tasks)
    rows = store.rows(suite.version)
    by: dict[str, list] = {}
    for r in rows:
        by.setdefault(r["entry"], []).append(r)
    assert all(r["failure"] == "policy_error" and "boom" in r["reason"] for r in by["hostile_raise"])
    assert all(r["failure"] == "policy_error" and "timeout" in r["reason"] for r in by["hostile_hang"])
    assert all(r["completed"] for r in by["kinematic_2d"])


def test_a_stall_is_a_classified_failure_well_before_the_time_limit(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "stall.db")
    sub = parse_submission(_hostile(tmp_path, "zero"))
    rough = [
        (s.name, c, seed) for s in suite.strata.values() if s.name == "rough" for c, seed in s.episodes()
    ][:1]
    evaluate(plan([sub], suite, store, rough, tracks=["feedforward"]), store, workers=1)
    (row, _ref) = store.rows(suite.version)
    assert row["failure"] == "stuck" and row["time_s"] <= 15.0 + 0.05 + 1e-9  # the time limit is 26 s
    assert not row["completed"]


# -- the store, determinism, the report ---------------------------------------------------------


def _full_run(tmp_path, name, specs):
    suite = load_suite(TINY)
    store = Store(tmp_path / f"{name}.db")
    subs = [parse_submission(s) for s in specs]
    tasks = plan(subs, suite, store)
    calls: list[tuple[int, int, int]] = []
    shown = lambda done, total, rows: calls.append((done, total, len(rows)))  # noqa: E731
    assert evaluate(tasks, store, workers=2, progress=shown) == len(tasks)
    # the progress starts before the first task (its clock), then counts each task once
    assert [c[:2] for c in calls] == [(k, len(tasks)) for k in range(len(tasks) + 1)] and calls[0][2] == 0
    assert plan(subs, suite, store) == []  # resumed: nothing left to do
    rows = store.rows(suite.version)
    report = rep.build_report(suite, rows, subs)
    store.close()
    # each track's CPU-seconds: its ranked entries' runs and reference runs, as the workers timed them
    for track, t in report["tracks"].items():
        names = {e["entry"] for e in t["entries"]}
        seen = {s.name: ("feedforward" if s.feedforward_only else track) for s in subs}
        used = [r["wall_s"] for r in rows if r["entry"] in names and r["track"] == seen[r["entry"]]]
        assert t["episode_cpu_s"] == pytest.approx(sum(used)) and t["episode_cpu_s"] > 0
        assert t["mdd_x_sqrt_cpu_s"] == pytest.approx(t["min_detectable_difference"] * sum(used) ** 0.5)
        for timing in ("episode_cpu_s", "mdd_x_sqrt_cpu_s"):  # timings: not the same from run to run
            t.pop(timing)
    return suite, subs, report


def test_scoring_twice_gives_identical_numbers_and_the_report_has_its_shape(tmp_path):
    specs = [BASELINE_2D, BASELINE_3D, PURSUIT]
    suite, _, a = _full_run(tmp_path, "a", specs)
    _, _, b = _full_run(tmp_path, "b", specs)
    undated = [{k: v for k, v in r.items() if k != "date"} for r in (a, b)]
    assert json.dumps(undated[0], sort_keys=True) == json.dumps(undated[1], sort_keys=True)
    assert a["suite"] == "tiny-test" and a["version"] == suite.version and "scipy" in a["versions"]
    ff, pf = a["tracks"]["feedforward"], a["tracks"]["path_following"]
    assert {e["entry"] for e in ff["entries"]} == {
        "kinematic_2d",
        "kinematic_3d",
    }  # pursuit: path-following only
    assert {e["entry"] for e in pf["entries"]} == {"kinematic_2d", "kinematic_3d", "pure_pursuit"}
    entry = pf["entries"][0]
    assert {"entry", "score", "score_ci95", "rank_group", "completion", "strata"} <= set(entry)
    cell = entry["strata"]["rough"]
    assert {
        "n",
        "score",
        "ci95",
        "mean_abs_final_heading_error_deg",
        "median_abs_final_heading_error_deg",
        "rms_cross_track_m",
        "failures",
    } <= set(cell) and cell["n"] == 3
    assert all({"a", "b", "diff", "ci95", "poi"} <= set(p) for p in pf["pairs"]) and len(pf["pairs"]) == 3
    assert "min_detectable_difference" in pf and a["stress"] == []
    for e in pf["entries"]:
        low, high = e["score_ci95"]
        assert 0.0 <= low <= e["score"] <= high <= 100.0
    # a feedforward-only entry's path-following episodes are its feedforward ones, scored again
    k3d_ff = next(e for e in ff["entries"] if e["entry"] == "kinematic_3d")
    k3d_pf = next(e for e in pf["entries"] if e["entry"] == "kinematic_3d")
    assert k3d_ff["median_abs_final_heading_error_deg"] == k3d_pf["median_abs_final_heading_error_deg"]
    md = rep.to_markdown(a)
    assert suite.version in md and "| rank |" in md
    assert json.loads(rep.to_json(a))["version"] == suite.version
    paths = rep.plot(a, str(tmp_path / "plots"))
    assert {Path(p).name for p in paths} >= {"strata_feedforward.png", "profile_path_following.png"}


def test_rows_of_other_seeds_or_versions_are_never_ranked(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "mix.db")
    sub = parse_submission(BASELINE_2D)
    evaluate(plan([sub], suite, store), store, workers=2)
    # `zoe evaluate` rows on other seeds: stored, never in the suite's report
    (case,) = suite.strata["flat"].cases
    evaluate(plan([sub], suite, store, [("flat", case, 1200050)], purpose="evaluate"), store, workers=1)
    rows = store.rows(suite.version)
    assert all(r["purpose"] == "suite" for r in rows) and all(r["seed"] != 1200050 for r in rows)
    assert store.suite_versions() == store.suite_versions("evaluate") == [suite.version]
    assert store.suite_versions("audit") == [] and store.suite_versions(None) == [suite.version]
    report = rep.build_report(suite, rows, [sub])
    assert report["tracks"]["feedforward"]["entries"][0]["strata"]["flat"]["n"] == 2
    other = dataclasses.replace(suite, version="tiny-test+another")
    with pytest.raises(ValueError, match="another suite version"):
        rep.build_report(other, rows, [sub])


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
    while time.time() < deadline and count < 4:
        time.sleep(0.3)
        if db.exists():
            try:
                with sqlite3.connect(db, timeout=5) as con:
                    count = con.execute("SELECT COUNT(*) FROM episodes_v1").fetchone()[0]
            except sqlite3.OperationalError:
                count = 0
    assert count >= 4, "the run stored nothing within 120 s"
    os.killpg(proc.pid, signal.SIGKILL)  # the evaluator and all its workers, mid-run
    proc.wait()
    columns = "entry, stratum, seed, reference, final_heading_error_deg"
    query = f"SELECT {columns} FROM episodes_v1 WHERE purpose = 'suite'"
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        before = con.execute(query).fetchall()
    assert 4 <= len(before) < 20, "the run finished before it was killed; the test proves nothing"
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with sqlite3.connect(db) as con:
        after = con.execute(query).fetchall()
    assert len(after) == 20 and set(before) <= set(after)


def test_the_store_has_a_schema_version_and_refuses_a_newer_one(tmp_path):
    store = Store(tmp_path / "s.db")
    store.close()
    with sqlite3.connect(tmp_path / "s.db") as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == 2
        con.execute("PRAGMA user_version = 99")
    with pytest.raises(ValueError, match="newer than"):
        Store(tmp_path / "s.db")


def test_evaluate_cli_scores_any_seeds_outside_the_suite(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "zoe_env.cli",
        "evaluate",
        "--policy",
        BASELINE_3D,
        "--suite",
        TINY,
        "--stratum",
        "flat",
        "--seeds",
        "1200050-1200051",
        "--db",
        str(tmp_path / "e.db"),
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "seed 1200050" in done.stdout and "seed 1200051" in done.stdout and "stratum score" in done.stdout


def test_quick_is_a_smoke_run_that_claims_no_rank_anywhere(tmp_path):
    import json

    out = {k: tmp_path / f"q.{k}" for k in ("md", "json", "html")}
    cmd = [sys.executable, "-m", "zoe_env.cli", "leaderboard", "--quick", "--db", str(tmp_path / "q.db")]
    cmd += ["--markdown", str(out["md"]), "--json", str(out["json"]), "--html", str(out["html"])]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "QUICK: quick smoke run" in done.stdout and "heading-v1+" in done.stdout and "scipy" in done.stdout
    rows = [line.split() for line in done.stdout.splitlines() if line.split()[:1] == ["-"]]
    assert {r[1] for r in rows} == {"kinematic_2d", "kinematic_3d"}  # listed, rank "-"
    assert not any(line[:4].strip().isdigit() for line in done.stdout.splitlines())  # no rank
    for text in (done.stdout, out["md"].read_text(), out["html"].read_text()):
        assert "claims no rank, no significance and no resolution" in text
        assert "Holm-significant" not in text and "minimum detectable difference" not in text.lower()
    report = json.loads(out["json"].read_text())
    assert report["quick"] is True and report["audit"] == {}
    for t in report["tracks"].values():
        assert t["pairs"] == [] and t["min_detectable_difference"] is None
        assert {e["rank_group"] for e in t["entries"]} == {"-"}


def test_ray_cluster_runs_the_episodes(tmp_path, monkeypatch):
    """--ray ADDRESS: a local Ray head started here, the tasks run as its tasks."""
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
    start = [
        ray_bin,
        "start",
        "--head",
        f"--port={port}",
        "--num-cpus=2",
        "--include-dashboard=false",
        "--disable-usage-stats",
    ]
    subprocess.run(start, check=True, capture_output=True, env=env, timeout=180)
    try:
        suite = load_suite(TINY)
        # the submission lives in a folder of the driver's that is gone before the run: the
        # workers can only have it from the runtime environment that ships it
        own = tmp_path / "mine" / "policy.py"
        own.parent.mkdir()
        own.write_text(Path(BASELINE_2D).read_text())
        sub = parse_submission(str(own))
        flat = [
            (s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()
        ]
        store = Store(tmp_path / "ray.db")
        tasks = plan([sub], suite, store, flat)
        from zoe_env.leaderboard import runner

        real_ship = runner._ship

        def ship_then_remove(*args):
            shipped = real_ship(*args)
            own.parent.rename(tmp_path / "gone")  # staged: from now on only the shipped copy exists
            return shipped

        monkeypatch.setattr(runner, "_ship", ship_then_remove)
        ran = evaluate(tasks, store, ray_address=f"127.0.0.1:{port}")
        assert ran == 2 and not ray.is_initialized()
        rows = store.rows(suite.version)
        assert all(r["completed"] for r in rows) and {r["entry"] for r in rows} == {"policy"}
        (tmp_path / "gone").rename(own.parent)
        sub = parse_submission(str(own))
        local = Store(tmp_path / "local.db")
        evaluate(plan([sub], suite, local, flat), local, workers=1)
        # the same numbers as the local pool, bit for bit
        key = lambda rows: [(r["seed"], r["reference"], r["final_heading_error_deg"]) for r in rows]  # noqa: E731
        assert key(store.rows(suite.version)) == key(local.rows(suite.version))
    finally:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, env=env, timeout=120)


def test_an_sb3_model_is_a_submission(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import zoe_env  # noqa: F401

    model_path = tmp_path / "ppo_untrained.zip"
    PPO("MlpPolicy", gym.make("ZoeFlat-v1", track="feedforward"), seed=0, device="cpu", n_steps=64).save(
        model_path
    )
    suite = load_suite(TINY)
    store = Store(tmp_path / "sb3.db")
    sub = parse_submission(f"sb3:PPO:{model_path}:feedforward")
    assert sub.tracks == ("feedforward",)
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    assert evaluate(plan([sub], suite, store, flat), store, workers=1) == 2
    assert all(r["failure"] != "policy_error" for r in store.rows(suite.version))
    with pytest.raises(ValueError, match="TRACK must be"):
        parse_submission(f"sb3:PPO:{model_path}:racing")


def test_evaluate_refuses_the_suites_own_seeds_without_the_flag(tmp_path):
    cmd = [sys.executable, "-m", "zoe_env.cli", "evaluate", "--policy", BASELINE_2D, "--suite", TINY,
           "--stratum", "flat", "--seeds", "1200000-1200001", "--db", str(tmp_path / "e.db")]  # fmt: skip
    refused = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "--allow-suite-seeds" in refused.stderr and "1200000" in refused.stderr
    cmd.append("--allow-suite-seeds")
    allowed = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert allowed.returncode == 0, allowed.stderr
    assert allowed.stdout.count("a suite seed") == 2 * 2  # both seeds, on both tracks: marked
    store = Store(tmp_path / "e.db")
    assert store.rows(load_suite(TINY).version) == []  # never rows the suite's report would rank
    assert len(store.rows(load_suite(TINY).version, purpose="evaluate")) == 4


def test_choices_are_made_on_tuning_seeds_rebuilt_from_the_suites_strata():
    from zoe_env.leaderboard.suite import TUNING_BASES, on_tuning_seeds, seed_purpose

    suite = load_suite()
    tuned = on_tuning_seeds(suite, TUNING_BASES["agents"], 3)
    seeds = [seed for s in tuned.strata.values() for _, seed in s.episodes()]
    assert len(seeds) == 3 * len(suite.strata) and all(seed_purpose(s) == "tuning" for s in seeds)
    assert not set(seeds) & suite.seeds() and not tuned.stress()
    assert list(tuned.strata) == list(suite.strata) and tuned.version == suite.version
    # every case of a stratum gets its turn (the ramp's paper ramps and its variants)
    assert {c.name for c in tuned.strata["ramp"].cases} == {c.name for c in suite.strata["ramp"].cases}
    # the users' blocks never overlap
    blocks = {name: set(range(b, b + 100 * len(suite.strata))) for name, b in TUNING_BASES.items()}
    names = list(blocks)
    assert all(not blocks[a] & blocks[b] for i, a in enumerate(names) for b in names[i + 1 :])
    with pytest.raises(ValueError, match="leave the tuning range"):
        on_tuning_seeds(suite, 199_900, 3)


def test_evaluate_refuses_a_shipped_suites_seed_whatever_suite_file_names_it(tmp_path, monkeypatch):
    from zoe_env.leaderboard import command
    from zoe_env.leaderboard.suite import shipped_seeds

    copy = tmp_path / "copy.toml"  # heading-v1's seed under another suite's name and seed list
    copy.write_text(Path(TINY).read_text().replace("1200000, 1200001", "1100300, 1200001"))
    assert shipped_seeds()[1100300] == "heading-v1" and 1100300 in load_suite(str(copy)).seeds()
    cmd = [sys.executable, "-m", "zoe_env.cli", "evaluate", "--policy", BASELINE_2D, "--suite", str(copy),
           "--stratum", "flat", "--seeds", "1100300", "--db", str(tmp_path / "e.db")]  # fmt: skip
    refused = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "test set of heading-v1" in refused.stderr, refused.stderr
    # a seed of heading-v1 that the copy does not even list is refused the same way
    other = [*cmd[:-4], "--seeds", "1100301", "--db", str(tmp_path / "e.db")]
    refused = subprocess.run(other, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "1100301" in refused.stderr
    # with the flag, the look is logged in heading-v1's test-set log (here a copy of it)
    logged: list[tuple] = []
    monkeypatch.setattr(
        "zoe_env.leaderboard.screening.log_look",
        lambda path, what, why, seeds, code: logged.append((path, seeds)),
    )
    command._log_suite_seed_look(parse_submission(BASELINE_2D), "flat", [1100300, 1200001], shipped_seeds())
    assert logged == [(load_suite("heading-v1").path, [1100300])]


def test_the_sandbox_line_is_words_not_a_python_dict():
    from zoe_env.leaderboard import sandbox
    from zoe_env.leaderboard.report import sandbox_line

    line = sandbox_line(sandbox.probe())
    assert "{" not in line and "'" not in line, line
    assert "memory 4 GiB" in line and "capabilities all dropped" in line and "namespaces " in line


def test_evaluate_refuses_an_unknown_track_and_a_policy_that_cannot_load_before_any_episode(tmp_path):
    base = [sys.executable, "-m", "zoe_env.cli", "evaluate", "--suite", TINY, "--stratum", "flat",
            "--seeds", "100000", "--db", str(tmp_path / "e.db")]  # fmt: skip
    bad_track = subprocess.run(
        [*base, "--policy", BASELINE_2D, "--track", "nosuch"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad_track.returncode != 0 and "feedforward, path_following" in bad_track.stderr
    broken = tmp_path / "broken.py"
    broken.write_text("raise ImportError('no such thing')\ndef make_policy(o, a):\n    return None\n")
    refused = subprocess.run(
        [*base, "--policy", str(broken)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert refused.returncode != 0
    assert refused.stderr.count("no such thing") == 1 and "cannot run" in refused.stderr, refused.stderr
    assert not (tmp_path / "e.db").exists()  # stopped before the store or any episode


def test_the_main_job_runs_each_audit_episode_once_and_pairs_the_references_on_each_track(tmp_path):
    from collections import Counter

    from zoe_env.leaderboard.audit import FRESH_PER_STRATUM, plan_audit
    from zoe_env.leaderboard.command import audit_tasks, unique
    from zoe_env.leaderboard.entries import default_specs, is_baseline

    suite = load_suite()
    subs = [parse_submission(s) for s in default_specs()]
    refs = [s for s in subs if is_baseline(s.spec)]
    assert [r.name for r in refs] == [s.name for s in subs]  # every default entry is a shipped baseline
    store = Store(tmp_path / "plan.db")
    audits = plan_audit(subs, suite, store, lambda eps: [True] * len(eps))
    tasks = unique(audit_tasks(audits, refs, suite, store))
    store.close()
    fresh = FRESH_PER_STRATUM * len(suite.strata)
    counts = Counter((t.submission.name, t.track) for t in tasks)
    # each entry on the tracks it runs on, once: the feedforward-only laws' feedforward episodes are
    # also their path-following ones, where they are the path trackers' references
    assert counts == {(s.name, t): fresh for s in subs for t in s.run_tracks(suite.tracks)}
    assert (
        counts[("kinematic_2d", "feedforward")] == fresh and ("kinematic_2d", "path_following") not in counts
    )
    assert counts[("stanley", "path_following")] == fresh and ("stanley", "feedforward") not in counts
    k3d = next(s for s in subs if s.name == "kinematic_3d")
    assert k3d.run_tracks(("path_following",)) == ("feedforward",)


def _period_of(policy) -> float:
    return float(policy.dt if hasattr(policy, "dt") else policy.base.dt)


def test_the_control_period_reaches_every_baseline_and_a_policy_that_cannot_take_it_is_refused(tmp_path):
    import gymnasium as gym

    from zoe_env.drive import make_policy
    from zoe_env.interface import CONTROL_PERIOD, TRACKS
    from zoe_env.leaderboard.policy_host import load_policy
    from zoe_env.residual import Residual as ResidualDriver
    from zoe_env.residual import ResidualConfig, make_base

    for path in sorted(baselines_dir().glob("*.py")):
        sub = parse_submission(str(path)) if path.stem != "tune" else None
        if sub is None:
            continue
        for period in (CONTROL_PERIOD, 0.1, 0.02):
            assert _period_of(load_policy(sub.spec, sub.tracks[0], period)) == period, path.name
    assert _period_of(make_base("kinematic_3d", "feedforward", 0.1)) == 0.1
    assert ResidualDriver(ResidualConfig(track="feedforward"), 0.1).base.dt == 0.1
    # `zoe run` on an env at 10 Hz drives its entries at 10 Hz
    env = gym.make("ZoeRough-v1", track="feedforward", episode={"control_rate": 10.0})
    assert env.unwrapped.dt == 0.1 and _period_of(make_policy("kinematic_3d_s_only", env.unwrapped)) == 0.1
    env.close()
    # a make_policy without the argument assumes the default period and is refused at any other
    old = tmp_path / "old_style.py"
    old.write_text(
        "import numpy as np\nclass P:\n    def predict(self, obs, state=None, episode_start=None, "
        "deterministic=True):\n        return np.zeros(4, dtype=np.float32), None\n"
        "def make_policy(observation_space, action_space):\n    return P()\n"
    )
    assert load_policy(str(old), TRACKS[0]).predict(None)[0].shape == (4,)
    with pytest.raises(
        ValueError, match="takes no control_period, so it assumes 20 Hz, but this env runs at 10 Hz"
    ):
        load_policy(str(old), TRACKS[0], 0.1)
    # the same through the sandboxed policy process the board runs
    from zoe_env.interface import observation_space

    n_obs = observation_space("feedforward").shape[0]
    for period, refused in ((0.1, True), (CONTROL_PERIOD, False)):
        proc = PolicyProcess(str(old), "feedforward", files=(str(old),), control_period=period)
        try:
            if refused:
                with pytest.raises(PolicyFailure, match="takes no control_period"):
                    proc.act(np.zeros(n_obs), True)
            else:
                assert proc.act(np.zeros(n_obs), True).shape == (4,)
        finally:
            proc.close()
