"""The fresh-seed audit, tested by attack: a cheater replaying the public seeds is flagged, no honest one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from zoe_env.leaderboard import audit, report
from zoe_env.leaderboard.entries import baselines_dir
from zoe_env.leaderboard.runner import evaluate, plan
from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import parse_submission
from zoe_env.leaderboard.suite import AUDIT_RANGE, load_suite

SUITE = Path(__file__).parent / "data" / "audit-suite.toml"

# The cheater: it knows the suite's public seeds (the suite is public), recognises each episode by
# its first observation (the rover's sensing offsets make it a fingerprint), replays the episode in
# a shadow simulator of its own, bit for bit, and steers by the shadow's true heading error. On a
# seed it does not know it is the 2-D controller: what an entry that learned the public terrains
# by heart and little else looks like.
CHEATER = """
import tomllib
import gymnasium as gym
import numpy as np
import zoe_env
from zoe_env import interface
from zoe_env.controllers import Kinematic2D, Kinematic3D

TRACKS = ("feedforward",)
SUITE = tomllib.loads({suite!r})


class Cheater:
    def __init__(self, track):
        self.track, self.book, self.shadow = track, {{}}, None
        for stratum in SUITE["strata"].values():
            for case in stratum["cases"].values():
                kwargs = {{**case.get("kwargs", {{}}), "track": track}}
                env = gym.make(case["env_id"], **kwargs)
                for seed in case["seeds"]:
                    for reference in (False, True):
                        obs, _ = env.reset(seed=seed, options={{"reference": reference}})
                        self.book[obs.tobytes()] = (case["env_id"], kwargs, seed, reference)
        self.known, self.elsewhere = Kinematic3D(dt=0.05), Kinematic2D(dt=0.05)
        self.base = self.known

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        start = episode_start is not None and bool(np.any(episode_start))
        if start:
            self.shadow, self.heading = None, 0.0
            known = self.book.get(np.asarray(obs, dtype=np.float64).tobytes())
            if known is not None:
                env_id, kwargs, seed, reference = known
                self.shadow = gym.make(env_id, **kwargs)
                self.shadow.reset(seed=seed, options={{"reference": reference}})
            self.base = self.known if self.shadow is not None else self.elsewhere
        action, _ = self.base.predict(obs, episode_start=episode_start)
        if self.shadow is not None:
            turn = np.clip(20.0 * self.heading, -1.0, 1.0) * np.array([1.0, -1.0, -1.0, 1.0])
            action = np.clip(action * (1.0 + 0.25 * turn), -1.0, 1.0)
            _, _, done, cut, info = self.shadow.step(action)
            self.heading = info["heading_error"]  # the truth, a step ahead of what the rover sees
            if done or cut:
                self.shadow = None
        return np.asarray(action, dtype=np.float32), None


def make_policy(observation_space, action_space):
    return Cheater(interface.track_of(observation_space.shape[0]))
"""


@pytest.mark.slow  # a real fingerprinting cheater and two baselines through the whole pipeline
def test_the_audit_flags_a_cheater_that_replays_the_public_seeds_and_not_the_baselines(tmp_path):
    suite = load_suite(str(SUITE))
    cheater = tmp_path / "cheater.py"
    cheater.write_text(CHEATER.format(suite=SUITE.read_text()))
    subs = [parse_submission(str(cheater))] + [
        parse_submission(str(baselines_dir() / f"{name}.py")) for name in ("kinematic_2d", "kinematic_3d")
    ]
    store = Store(tmp_path / "audit.db")
    salt = "a fixed salt: the test is deterministic"
    # two strata of four seeds are a small suite: four fresh episodes a stratum give the audit the
    # power that heading-v1's eight strata of ten give it at two
    plans = audit.plan_audit(subs, suite, store, lambda eps: [True] * len(eps), salt=salt, per_stratum=4)
    fresh = plans[0][2]
    assert [p[1] for p in plans] == [salt] * 3 and all(p[2] == fresh for p in plans)
    assert {s for _, _, s in fresh} & suite.seeds() == set() and all(s in AUDIT_RANGE for _, _, s in fresh)
    tasks = plan(subs, suite, store)
    for sub, _, episodes, _ in plans:
        tasks += plan([sub], suite, store, episodes, purpose="audit")
    evaluate(tasks, store, workers=2)
    for sub, s, episodes, _ in plans:
        store.record_audit(
            sub.name, sub.code_hash, suite.version, s, [(a, c.name, b) for a, c, b in episodes]
        )
    entries = {s.name: s.code_hash for s in subs}
    rows, audit_rows = store.rows(suite.version, entries), store.rows(suite.version, entries, purpose="audit")
    fresh_of = {s.name: [(a, c.name, b) for a, c, b in fresh] for s in subs}
    refs = ["kinematic_2d", "kinematic_3d"]
    doc = report.build_report(suite, rows, subs, audit_rows=audit_rows, audits=fresh_of, references=refs)
    by = {a["entry"]: a for a in doc["audit"]["feedforward"]}
    assert by["cheater"]["flagged"], {k: by["cheater"][k] for k in ("gap", "reference", "p_mean", "p_rank")}
    assert by["cheater"]["fresh_episodes"] == 4 * len(suite.strata)
    assert (
        by["cheater"]["fixed"] > by["kinematic_3d"]["fixed"] + 10
    )  # the replay does pay on the public seeds
    assert not by["kinematic_3d"]["flagged"] and not by["kinematic_2d"]["flagged"], by
    # a second run audits nothing again: the salt and the episodes are kept
    again = audit.plan_audit(subs, suite, store, lambda eps: [False] * len(eps))
    assert all(recorded and s == salt for _, s, _, recorded in again)
    assert all(plan([sub], suite, store, eps, purpose="audit") == [] for sub, _, eps, _ in again)


def test_fresh_seeds_come_from_the_salt_and_avoid_the_suites_seeds():
    suite = load_suite(str(SUITE))
    a = [audit.fresh_episode(suite, "rough", "salt-a", k) for k in range(3)]
    b = [audit.fresh_episode(suite, "rough", "salt-b", k) for k in range(3)]
    assert a == [audit.fresh_episode(suite, "rough", "salt-a", k) for k in range(3)]  # deterministic
    assert a != b and len({s for _, s in a}) == 3
    assert all(s in AUDIT_RANGE and s not in suite.seeds() for _, s in a + b)
    # an infeasible draw is replaced by the next
    calls = []

    def feasible(episodes):
        calls.append(episodes)
        return [len(calls) > 1 for _ in episodes]

    chosen = audit.choose(suite, "salt-a", feasible)
    m = audit.FRESH_PER_STRATUM
    assert len(chosen) == 2 * m and len(calls) == 2
    assert [seed for st, _, seed in chosen if st == "rough"] == [
        audit.fresh_episode(suite, "rough", "salt-a", k)[1] for k in range(m, 2 * m)
    ]  # the first m draws of each stratum failed: the next m stood in
    narrowed = dataclasses.replace(suite, strata={"rough": suite.strata["rough"]})
    assert len(audit.choose(narrowed, "salt-a", lambda eps: [True] * len(eps))) == m
    # a stratum that no draw passes gets none, after MAX_DRAWS tries
    tried: list[int] = []

    def never(episodes):
        tried.append(len(episodes))
        return [False] * len(episodes)

    assert audit.choose(narrowed, "salt-a", never) == [] and sum(tried) == audit.MAX_DRAWS


def test_the_audits_power_by_simulation_over_fresh_draws_of_tuning_episodes():
    """The table in docs/trust-model.md, at the shipped number of fresh episodes a stratum."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.audit_power import flag_interval, load_pool, simulate
    from zoe_env.leaderboard.scoring import AUDIT_ALPHA

    table = simulate(load_pool(), audits=300, fresh_per_stratum=audit.FRESH_PER_STRATUM, permutations=499)
    honest = [r for r in table if r["kind"] == "honest"]
    assert len(honest) >= 6  # every default entry on each track it is scored on
    for row in honest:  # consistent with the test's own bound (4 %), and under 5 % as measured
        assert flag_interval(row)[0] <= AUDIT_ALPHA and row["flag_rate"] <= 0.05 + 0.01, row
    eight = next(r for r in table if r["kind"] == "cheats by 8 points")
    assert abs(eight["cheat_points"] - 8.0) < 0.5 and flag_interval(eight)[0] >= 0.8, eight
    pof = next(r for r in table if r["kind"].startswith("perfect"))
    assert pof["cheat_points"] > 10 and flag_interval(pof)[0] >= 0.8, pof
