"""The asymmetric residual agent: a critic that sees the simulator's truth, an actor that does not."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import zoe_env  # noqa: F401
from zoe_env.residual import (
    ACTOR_KEY,
    TRUTH_FIELDS,
    TRUTH_KEY,
    ResidualAction,
    ResidualConfig,
    ResidualPolicy,
)

pytest.importorskip("stable_baselines3")
from stable_baselines3 import SAC
from stable_baselines3.sac.policies import MultiInputPolicy

from zoe_env.sb3_policies import AsymmetricSACPolicy

ROOT = Path(__file__).resolve().parents[1]
WRAPPER = {
    "base": "kinematic_3d",
    "mode": "turn",
    "scale": 0.25,
    "reward": "score",
    "critic_truth": True,
    "history_frames": 4,
    "history_every": 3,
}


def _env(**extra):
    return ResidualAction(gym.make("ZoeRough-v1", track="feedforward"), **{**WRAPPER, **extra})


def _episode(env, steps: int, seed: int = 180_004):
    """Drive ``steps`` steps of random corrections; return the observations and infos."""
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=seed)
    seen, infos = [obs], [info]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        seen.append(obs)
        infos.append(info)
        assert not (terminated or truncated)
    return seen, infos


def _tensor(obs):
    return {k: torch.as_tensor(v, dtype=torch.float32).unsqueeze(0) for k, v in obs.items()}


def _actor_and_critic(policy, obs):
    """Return the actor's distribution parameters and the critics' values of action 0.3 at ``obs``."""
    with torch.no_grad():
        mean, log_std, _ = policy.actor.get_action_dist_params(_tensor(obs))
        q = torch.cat(policy.critic(_tensor(obs), torch.full((1, 1), 0.3)), dim=1)
    return mean.detach().numpy().tobytes() + log_std.detach().numpy().tobytes(), q.detach().numpy()


def test_the_env_is_a_dict_of_what_the_actor_sees_and_the_truth_and_passes_gymnasiums_checker():
    env = _env()
    assert set(env.observation_space.spaces) == {ACTOR_KEY, TRUTH_KEY}
    assert env.observation_space[TRUTH_KEY].shape == (len(TRUTH_FIELDS),)
    check_env(env, skip_render_check=True)
    with pytest.raises(ValueError, match="critic_truth needs reward='score'"):
        ResidualConfig(critic_truth=True)
    with pytest.raises(ValueError, match="history_frames must be an integer"):
        ResidualConfig(history_frames=-1)


def test_the_truth_is_the_simulators_and_the_history_is_what_the_actor_saw_before():
    env = _env()
    seen, infos = _episode(env, 60)
    field = {name: k for k, name in enumerate(TRUTH_FIELDS)}
    lefts = []
    for obs, info in zip(seen, infos, strict=True):
        truth = obs[TRUTH_KEY]
        assert np.all(np.isfinite(truth))
        assert truth[field["heading_error"]] == info["heading_error"]
        assert truth[field["cross_track_error"]] == info["cross_track_error"]
        assert truth[field["heading_deviation"]] == env.shaping.deviation(info)
        lefts.append(truth[field["path_left"]])
    assert lefts[0] == 1.0 and all(b < a for a, b in itertools.pairwise(lefts[10:]))
    # the sensing's errors, the estimate against the truth of the same reading
    estimate = env.unwrapped.backend.truth_info()["estimate"]
    last = seen[-1][TRUTH_KEY]
    assert last[field["dh_robot_error"]] == estimate["error"]["dh_robot"]
    assert last[field["yaw_error"]] == estimate["error"]["yaw"]
    # the truth moves with the episode: the heading deviation is not a constant
    deviations = {obs[TRUTH_KEY][field["heading_deviation"]] for obs in seen}
    assert len(deviations) > 30
    # frame j of the actor's input at step t is frame 0 of step t - 3j; before the start, the first
    width = env.observation_space[ACTOR_KEY].shape[0] // 5
    frames = [obs[ACTOR_KEY].reshape(5, width) for obs in seen]
    for t, f in enumerate(frames):
        for j in range(1, 5):
            assert f[j].tobytes() == frames[max(0, t - 3 * j)][0].tobytes(), (t, j)


def test_the_actor_does_not_move_when_only_the_truth_changes_and_the_critic_does():
    """By value: the actor's mean and spread at every observation are bit for bit the same under
    zeros, noise and another step's truth, and move when what it sees changes; the critics move
    with the truth. A plain MultiInputPolicy, whose actor reads every key, fails the same check."""
    env = _env()
    seen, _ = _episode(env, 40)
    rng = np.random.default_rng(1)
    for policy_class, leaks in ((AsymmetricSACPolicy, False), (MultiInputPolicy, True)):
        model = SAC(policy_class, env, seed=0, device="cpu", use_sde=True, learning_starts=0)
        policy = model.policy
        actor_moved = critic_moved = 0
        for t, obs in enumerate(seen):
            actor, critic = _actor_and_critic(policy, obs)
            for truth in (
                np.zeros(len(TRUTH_FIELDS)),
                rng.normal(0.0, 10.0, len(TRUTH_FIELDS)),
                seen[(t + 17) % len(seen)][TRUTH_KEY],
            ):
                other_actor, other_critic = _actor_and_critic(policy, {**obs, TRUTH_KEY: truth})
                actor_moved += other_actor != actor
                critic_moved += not np.array_equal(other_critic, critic)
            if not leaks:
                other = seen[(t + 17) % len(seen)][ACTOR_KEY]
                moved, _ = _actor_and_critic(policy, {**obs, ACTOR_KEY: other})
                assert moved != actor, t  # the actor reads what it sees
        checks = 3 * len(seen)
        assert critic_moved >= checks - 1
        assert (actor_moved >= checks - 1) if leaks else actor_moved == 0


def test_a_trained_asymmetric_agent_drives_as_its_actor_did_in_training_without_the_truth():
    """The agent's actions on the plain env (no truth: zeros in its place) are the model's on the
    training wrapper's observations, where the truth was the simulator's, step for step."""
    env = _env(scale=0.2)
    model = SAC(AsymmetricSACPolicy, env, seed=0, device="cpu", use_sde=True, learning_starts=0)
    policy = ResidualPolicy(env.config, model)
    plain = gym.make("ZoeRough-v1", track="feedforward")
    wobs, _ = env.reset(seed=11)
    obs, _ = plain.reset(seed=11)
    corrections = set()
    for k in range(120):
        correction, _ = model.predict(wobs, deterministic=True)
        corrections.add(float(correction[0]))
        wobs, *_ = env.step(correction)
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = plain.step(action)
        assert obs.tobytes() == wobs[ACTOR_KEY][: obs.size].tobytes(), k
    assert len(corrections) > 50  # a correction that moves, not a zero one


def test_zoe_train_refuses_the_truth_for_a_policy_whose_actor_would_read_it(tmp_path):
    common = ["--out", str(tmp_path / "a"), "--timesteps", "0", "--no-progress-bar"]
    for extra, reason in (
        (["--set", "residual.critic_truth=true"], "critic_truth and policy"),  # sac.yml's MlpPolicy
        (["--conf", "sac_asymmetric", "--set", "residual.critic_truth=false"], "critic_truth and policy"),
        (["--conf", "sac_asymmetric", "--algo", "td3"], "with --algo sac"),
    ):
        done = subprocess.run(
            [sys.executable, str(ROOT / "agents" / "train_residual.py"), *common, *extra],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=300,
        )
        assert done.returncode != 0 and reason in done.stderr, (extra, done.stderr[-2000:])
    assert not (tmp_path / "a").exists()  # refused before anything was built


def test_under_latency_the_truth_holds_the_error_of_what_the_actor_sees_and_the_draws():
    """With readings two steps late, each sensing error is the observation's value minus the truth
    now (so it holds the latency's share), and the draws are the episode's."""
    from zoe_env import interface

    env = _env()
    lagged = ResidualAction(
        gym.make("ZoeRough-v1", track="feedforward", randomisation={"latency_steps": [2, 2]}), **WRAPPER
    )
    field = {name: k for k, name in enumerate(TRUTH_FIELDS)}
    roll = interface.field_slice("roll", "feedforward").start
    for e, latency in ((env, 0), (lagged, 2)):
        seen, infos = _episode(e, 40)
        for obs, info in zip(seen, infos, strict=True):
            truth = obs[TRUTH_KEY]
            now = e.unwrapped.backend.truth_info()["estimate"] if obs is seen[-1] else None
            if now is not None:
                assert truth[field["roll_error"]] == pytest.approx(
                    obs[ACTOR_KEY][roll] - now["roll"], abs=1e-12
                )
            length = e.unwrapped.config.episode.length
            assert truth[field["path_left"]] == pytest.approx(1.0 - info["progress"] / length, abs=1e-12)
            assert truth[field["latency_steps"]] == latency
            assert truth[field["friction_scale"]] == truth[field["mass_scale"]] == 1.0


def test_a_critic_truth_agent_whose_actor_reads_the_truth_is_refused_at_load(tmp_path):
    env = _env()
    for policy_class, refused in ((MultiInputPolicy, True), (AsymmetricSACPolicy, False)):
        folder = tmp_path / policy_class.__name__
        folder.mkdir()
        SAC(policy_class, env, seed=0, device="cpu", learning_starts=0).save(str(folder / "model.zip"))
        env.config.dump(folder)
        if refused:
            with pytest.raises(ValueError, match="must read its observation only"):
                ResidualPolicy.load(folder)
        else:
            assert ResidualPolicy.load(folder).config.critic_truth


def test_the_history_starts_without_being_told_and_keeps_copies_of_what_it_saw():
    """A first call without ``episode_start`` starts the history; a caller reusing its observation
    buffer does not rewrite the frames already kept."""
    from zoe_env.residual import Residual

    r = Residual(ResidualConfig(history_frames=2, history_every=1, append_base_action=False))
    buffer = np.zeros(
        r.actor_space(gym.make("ZoeRough-v1", track="feedforward").observation_space).shape[0] // 3
    )
    outs = []
    for k in (1.0, 2.0, 3.0):
        buffer[:] = k
        outs.append(r.next(buffer))
    assert [float(o[0]) for o in outs[-1].reshape(3, -1)] == [3.0, 2.0, 1.0]


def test_critic_first_sac_keeps_its_actor_bit_for_bit_until_the_delay_and_then_moves_it():
    from zoe_env.sb3_policies import CriticFirstSAC

    def params(module):
        return {k: v.detach().clone() for k, v in module.state_dict().items()}

    for delay, actor_moves in ((10_000, False), (100, True)):
        model = CriticFirstSAC(
            "MlpPolicy", "Pendulum-v1", seed=0, device="cpu", learning_starts=50, actor_delay=delay
        )
        actor, critic = params(model.actor), params(model.critic)
        model.learn(300)
        moved = {k: not torch.equal(v, params(model.actor)[k]) for k, v in actor.items()}
        assert any(not torch.equal(v, params(model.critic)[k]) for k, v in critic.items())
        assert any(moved.values()) == actor_moves, delay
        assert model.actor_released == actor_moves
    with pytest.raises(ValueError, match="actor_delay must be an integer"):
        CriticFirstSAC("MlpPolicy", "Pendulum-v1", actor_delay=-1)


def test_critic_first_sac_moves_its_actor_at_its_scale_of_the_critics_rate_and_that_step_is_smaller():
    from zoe_env.sb3_policies import CriticFirstSAC

    def actor_step(scale):
        model = CriticFirstSAC(
            "MlpPolicy", "Pendulum-v1", seed=0, device="cpu", learning_starts=50, actor_lr_scale=scale
        )
        before = {k: v.detach().clone() for k, v in model.actor.state_dict().items()}
        model.learn(120)
        lrs = (
            [g["lr"] for g in model.actor.optimizer.param_groups],
            [g["lr"] for g in model.critic.optimizer.param_groups],
        )
        moved = sum(float((v - before[k]).abs().sum()) for k, v in model.actor.state_dict().items())
        return lrs, moved

    (full_actor, full_critic), full_moved = actor_step(1.0)
    (slow_actor, slow_critic), slow_moved = actor_step(0.1)
    assert full_actor == full_critic == slow_critic
    assert slow_actor == pytest.approx([0.1 * lr for lr in slow_critic])
    assert 0.0 < slow_moved < 0.5 * full_moved
    for bad in (0.0, 1.5, True, "0.1"):
        with pytest.raises(ValueError, match="actor_lr_scale must be a number in"):
            CriticFirstSAC("MlpPolicy", "Pendulum-v1", actor_lr_scale=bad)


def test_zoe_train_runs_critic_first_sac_from_its_setting_and_saves_an_agent_that_loads_as_sac(tmp_path):
    out = tmp_path / "agent"
    args = ["--out", str(out), "--timesteps", "0", "--no-progress-bar", "--set", "actor_delay=500"]
    args += ["--set", "actor_lr_scale=0.25"]
    done = subprocess.run(
        [sys.executable, str(ROOT / "agents" / "train_residual.py"), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    agent = ResidualPolicy.load(out)
    assert agent.config.algo == "SAC" and agent.model.actor_delay == 500
    assert agent.model.actor_lr_scale == 0.25
