"""The trained agents committed under agents/, one folder each: each loads, acts on its base's
track, and is what its training record says it is."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import zoe_env  # noqa: F401
from zoe_env.leaderboard.submission import parse_submission
from zoe_env.residual import BASES, ResidualConfig, ResidualPolicy

AGENTS = Path(__file__).resolve().parents[1] / "agents"
COMMITTED = sorted(p.parent for p in AGENTS.glob("*/residual.toml"))
FILES = {"model.zip", "residual.toml", "vecnormalize.pkl", "train.json", "evaluations.npz"}


def test_the_agents_of_the_report_are_committed_whole_and_small():
    assert COMMITTED, "no trained agent is committed under agents/"
    for folder in COMMITTED:
        assert {p.name for p in folder.iterdir()} == FILES, folder
        size = sum(p.stat().st_size for p in folder.iterdir())
        assert size < 5_000_000, (folder, size)  # a model, not a run folder with its replay buffer


@pytest.mark.parametrize("folder", COMMITTED, ids=[p.name for p in COMMITTED])
def test_a_committed_agent_loads_acts_and_matches_its_training_record(folder: Path):
    record = json.loads((folder / "train.json").read_text(encoding="utf-8"))
    config = ResidualConfig.load(folder)
    assert config.base in BASES
    # the folder's name ends with its training seed, and the record holds its whole config
    assert folder.name.endswith(f"_s{record['seed']}")
    for key, value in record["residual"].items():  # the training's residual config, key by key
        assert getattr(config, key) == value, key
    for key, value in record.get("overrides", {}).items():
        if key.startswith("residual."):
            assert getattr(config, key.removeprefix("residual.")) == value, key
    assert record["timesteps"] > 0 and (record["resumed_at"] or 0) < record["timesteps"]
    validations = np.load(folder / "evaluations.npz")
    assert int(validations["timesteps"][-1]) == record["timesteps"]
    # the board can score it, and it drives its track's observation to a correction in range
    submission = parse_submission(f"residual:{folder}")
    assert submission.tracks == (config.track,)
    agent = ResidualPolicy.load(folder)
    env = gym.make("ZoeRough-v1", track=config.track)
    obs, _ = env.reset(seed=100_000)
    for _ in range(20):
        action, _ = agent.predict(obs)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0) and np.isfinite(action).all()
        obs, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
    env.close()


def test_every_agent_of_the_final_report_is_committed():
    report = json.loads((AGENTS / "v2h-report.json").read_text(encoding="utf-8"))
    named = {run for g in report["groups"].values() for run in g["per_seed"]}
    named |= {run for a in report["ablations"].values() for run in a["runs"]} | set(report["ablations"])
    assert named and named <= {p.name for p in COMMITTED}, sorted(named - {p.name for p in COMMITTED})
