"""The sequential --against mode: its rounds, its error rate by simulation, and the command."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from zoe_env.leaderboard.sequential import FIRST_LOOK, SEQUENTIAL_ALPHA, boundaries, decide, rounds, simulate
from zoe_env.leaderboard.suite import load_suite

ROOT = Path(__file__).resolve().parents[1]
SUITE = str(Path(__file__).parent / "data" / "sequential-suite.toml")
TRIALS = 20_000
SLACK = 3.0 * math.sqrt(SEQUENTIAL_ALPHA * (1 - SEQUENTIAL_ALPHA) / TRIALS)  # 3 Monte Carlo s.e.


def test_rounds_hold_one_episode_of_every_stratum_its_cases_in_turn():
    suite = load_suite()
    dealt = rounds(suite.episodes())
    strata = list(suite.strata)
    counts = {s: sum(1 for ep in suite.episodes() if ep.stratum == s) for s in strata}
    assert len(dealt) == min(counts.values())
    for batch in dealt:
        assert [ep.stratum for ep in batch] == strata
    used = [ep for batch in dealt for ep in batch]
    assert len(set(used)) == len(used) and set(used) <= set(suite.episodes())
    for k, (name, stratum) in enumerate(suite.strata.items()):  # every prefix: the cases' shares
        sizes = {c.name: len(c.seeds) for c in stratum.cases}
        total = sum(sizes.values())
        for r in range(1, len(dealt) + 1):
            seen = [batch[k].case for batch in dealt[:r]]
            for case, size in sizes.items():
                assert abs(seen.count(case) - r * size / total) <= 1.0, (name, case, r)


@pytest.mark.parametrize("max_rounds", [3, 5, 10, 20])
def test_on_normal_rounds_the_test_errs_at_alpha_whatever_the_number_of_looks(max_rounds):
    got = simulate(lambda rng, size: rng.normal(1.5, 7.0, size) - 1.5, max_rounds, TRIALS, seed=21)
    assert abs(got["better"] + got["worse"] - SEQUENTIAL_ALPHA) <= SLACK
    assert abs(got["better"] - got["worse"]) <= 2 * SLACK  # two-sided: half each way


def test_testing_at_every_look_without_the_boundary_errs_far_more_often():
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 1.0, (TRIALS, 10))
    naive = np.zeros(TRIALS, dtype=bool)
    for n in range(FIRST_LOOK, 11):
        t = x[:, :n].mean(axis=1) / (x[:, :n].std(axis=1, ddof=1) / math.sqrt(n))
        naive |= np.abs(t) > stats.t.ppf(1 - SEQUENTIAL_ALPHA / 2, n - 1)
    assert naive.mean() > 2 * SEQUENTIAL_ALPHA  # what the boundary buys
    crit = boundaries(10)
    assert crit[-1] > stats.t.ppf(1 - SEQUENTIAL_ALPHA / 2, 9) and list(crit) == sorted(crit, reverse=True)


def test_on_the_suites_own_differences_the_looks_cost_at_most_a_point_of_error():
    study = json.loads((ROOT / "benchmarks" / "sequential_decision.json").read_text())
    max_rounds = study["max_rounds"]
    assert max_rounds == len(rounds(load_suite().episodes()))
    checked = 0
    for pairs in study["tracks"].values():
        for pair, data in pairs.items():
            per = [np.asarray(d) for d in data["centred_differences"]]

            def draw(rng, size, per=per):
                return np.mean([p[rng.integers(len(p), size=size)] for p in per], axis=0)

            looks = simulate(draw, max_rounds, TRIALS, seed=8)
            fixed = simulate(draw, max_rounds, TRIALS, seed=8, fixed=True)
            looked, once = looks["better"] + looks["worse"], fixed["better"] + fixed["worse"]
            assert looked <= once + 0.01 + SLACK, pair
            assert looked <= 0.075, pair  # the t test's own excess on skewed pairs: 7.1 %, in the docs
            checked += 1
    assert checked >= 5


def test_the_vectorised_simulation_concludes_as_decide_does_look_by_look():
    values = np.random.default_rng(2).normal(2.0, 4.0, (300, 10))
    got = simulate(lambda rng, size: values, 10, 300, seed=0)
    better = worse = spent = 0
    for row in values:
        for n in range(1, 11):
            d = decide(list(row[:n]), 10)
            if d.final:
                break
        better += d.verdict == "better"
        worse += d.verdict == "worse"
        spent += d.rounds_run
    assert got == {"better": better / 300, "worse": worse / 300, "mean_rounds": spent / 300}
    assert 0 < better < 300  # some decided early, some not: the comparison is not trivial


def test_a_large_difference_is_decided_before_the_suite_runs_out():
    got = simulate(lambda rng, size: rng.normal(12.0, 6.0, size), 10, 2000, seed=3)
    assert got["better"] >= 0.99 and got["mean_rounds"] <= 7.0


def test_decide_names_what_is_wrong_with_its_input():
    with pytest.raises(ValueError, match="at least 3 rounds, the tier has 2"):
        decide([1.0], 2)
    with pytest.raises(ValueError, match="not finite"):
        decide([1.0, float("nan"), 2.0], 10)
    with pytest.raises(ValueError, match="11 rounds' differences for a comparison of 10"):
        decide([1.0] * 11, 10)
    early = decide([5.0, 6.0], 10)
    assert early.verdict == "undecided" and not early.final and math.isnan(early.low)
    same = decide([0.0] * 10, 10)
    assert same.verdict == "undecided" and same.final and same.low == same.high == 0.0


def _zoe(*args: str, db: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "zoe_env.cli", "leaderboard", "--suite", SUITE, "--db", str(db), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
    )


def test_zoe_leaderboard_against_decides_a_pair_on_as_few_rounds_as_it_takes(tmp_path):
    spin = tmp_path / "spin.py"
    spin.write_text(
        "import numpy as np\n\n\ndef make_policy(observation_space, action_space):\n"
        "    class Spin:\n"
        "        def predict(self, obs, state=None, episode_start=None, deterministic=True):\n"
        "            return np.array([1.0, -1.0, 1.0, -1.0], dtype=np.float32), state\n\n"
        "    return Spin()\n"
    )
    copy = tmp_path / "copy_3d.py"  # kinematic_3d under another name: no difference to find
    copy.write_text((ROOT / "baselines" / "kinematic_3d.py").read_text())
    db = tmp_path / "store.db"
    out = tmp_path / "decision.json"
    done = _zoe("--entry", str(spin), "--against", "kinematic_3d", "--json", str(out), db=db)
    assert done.returncode == 0, done.stderr[-3000:]
    decision = json.loads(out.read_text())["tracks"]
    assert set(decision) == {"feedforward", "path_following"}
    for track in decision.values():
        assert track["verdict"] == "worse" and track["interval"][1] < 0 and track["rounds_run"] == 3
    assert "spin is worse" in done.stdout
    again = _zoe("--entry", str(copy), "--against", "kinematic_3d", "--json", str(out), db=db)
    assert again.returncode == 0, again.stderr[-3000:]
    tracks = json.loads(out.read_text())["tracks"]
    for track in tracks.values():  # every round run, and nothing told apart
        assert track["verdict"] == "undecided" and track["rounds_run"] == track["max_rounds"] == 3
        assert track["differences"] == [0.0, 0.0, 0.0]
    assert "undecided" in again.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--against", "kinematic_3d"], "exactly one --entry"),
        (
            ["--entry", "kinematic_2d", "--entry", "heading_pi", "--against", "kinematic_3d"],
            "exactly one --entry",
        ),
        (["--entry", "kinematic_2d", "--against", "kinematic_3d", "--quick"], "drop --quick"),
        (["--entry", "kinematic_3d", "--against", "kinematic_3d"], "both named 'kinematic_3d'"),
    ],
)
def test_zoe_leaderboard_against_refuses_what_it_cannot_decide(tmp_path, args, message):
    done = _zoe(*args, db=tmp_path / "store.db")
    assert done.returncode != 0 and message in done.stderr
    assert not (tmp_path / "store.db").exists()  # refused before a store is opened or an episode run


def test_against_stops_each_track_at_its_own_decision_and_runs_only_the_open_ones(tmp_path, monkeypatch):
    import argparse

    from zoe_env.leaderboard import command, report, runner

    planned: list[list[str]] = []
    rng = np.random.default_rng(4)

    def fake_plan(subs, suite, store, episodes, tracks=None, **_):
        planned.append(list(tracks or []))
        return []

    def fake_entry_track(suite, track, sub, rows, episodes=None):
        n = len(episodes)
        if track == "feedforward":  # the entry 30 points below, give or take: decided early
            base = 0.3 if sub.name == "kinematic_2d" else 0.6
            return {"scores": base + 0.05 * rng.standard_normal(n)}
        return {"scores": 0.5 + 0.05 * rng.standard_normal(n)}  # no difference: never decided

    monkeypatch.setattr(runner, "plan", fake_plan)
    monkeypatch.setattr(runner, "evaluate", lambda tasks, *a, **k: 0)
    monkeypatch.setattr(report, "entry_track", fake_entry_track)
    out = tmp_path / "decision.json"
    args = argparse.Namespace(
        entry=["kinematic_2d"], against="kinematic_3d", suite="heading-v1", db=str(tmp_path / "s.db"),
        workers=1, ray=None, json=str(out), step_timeout=2.0, episode_timeout=900.0,
        markdown=None, readme=None, plots=None, html=None, all=False, quick=False,
    )  # fmt: skip
    assert command.against_main(args) == 0
    tracks = json.loads(out.read_text())["tracks"]
    ff, pf = tracks["feedforward"], tracks["path_following"]
    assert ff["verdict"] == "worse" and FIRST_LOOK <= ff["rounds_run"] < ff["max_rounds"] == 10
    assert pf["verdict"] == "undecided" and pf["rounds_run"] == 10
    assert planned[: ff["rounds_run"]] == [["feedforward", "path_following"]] * ff["rounds_run"]
    assert planned[ff["rounds_run"] :] == [["path_following"]] * (10 - ff["rounds_run"])
