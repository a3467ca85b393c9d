"""Residual RL: the config, the wrapper an agent trains in, the policy it ships as, its seeds."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from _rollout import lockstep
from gymnasium.utils.env_checker import check_env

import zoe_env  # noqa: F401
from zoe_env import interface
from zoe_env.leaderboard.entries import load_baseline
from zoe_env.residual import (
    ResidualAction,
    ResidualConfig,
    ResidualPolicy,
    TrainingSeeds,
    ValidationSeeds,
    find_agent,
)

ROOT = Path(__file__).resolve().parents[1]


def _base(name: str, track: str):
    module = load_baseline(name)
    return module.make_policy(interface.observation_space(track), interface.action_space())


@pytest.mark.parametrize(
    ("base", "track"), [("kinematic_3d", "feedforward"), ("heading_pi", "path_following")]
)
def test_a_zero_correction_drives_exactly_as_the_base(base, track):
    plain = gym.make("ZoeRough-v1", track=track)
    wrapped = ResidualAction(gym.make("ZoeRough-v1", track=track), base=base, correction_cost=1.0)
    policy = _base(base, track)
    obs, _ = plain.reset(seed=7)
    wobs, _ = wrapped.reset(seed=7)
    size = interface.obs_size(track)
    assert wobs.shape == (size + 4,) and wrapped.observation_space.contains(wobs)
    for k in range(120):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        np.testing.assert_array_equal(wobs[size:], action)  # the base action is appended
        obs, r1, t1, u1, _ = plain.step(action)
        wobs, r2, t2, u2, info = wrapped.step(np.zeros(4, dtype=np.float32))
        assert obs.tobytes() == wobs[:size].tobytes() and (r1, t1, u1) == (r2, t2, u2)
        assert info["reward_correction"] == 0.0


def test_the_correction_is_scaled_combined_and_charged():
    env = ResidualAction(
        gym.make("ZoeFlat-v1", track="feedforward"), scale=0.5, correction_cost=2.0, correction_rate_cost=1.0
    )
    env.reset(seed=0)
    base = env.residual.base_action.copy()
    c = np.array([1.0, -1.0, 0.5, 0.0], dtype=np.float32)
    expected = np.clip(base + 0.5 * c, -1.0, 1.0)
    np.testing.assert_allclose(env.residual.act(c), expected, rtol=0, atol=1e-7)
    _, _, _, _, info = env.step(c)
    wheels = 0.5 * c.astype(np.float64)
    assert info["reward_correction"] == pytest.approx(-2.0 * np.sum(wheels**2))
    assert info["reward_correction_rate"] == pytest.approx(-1.0 * np.sum(wheels**2))  # from zero
    _, _, _, _, info = env.step(c)
    assert info["reward_correction_rate"] == 0.0  # the same correction again: no change to pay for
    turn = ResidualAction(gym.make("ZoeFlat-v1", track="feedforward"), mode="turn", scale=0.25)
    assert turn.action_space.shape == (1,)
    turn.reset(seed=0)
    b = turn.residual.base_action.copy()
    np.testing.assert_allclose(
        turn.residual.act(np.array([1.0], dtype=np.float32)),
        np.clip(b * (1 + 0.25 * np.array([1, -1, -1, 1])), -1, 1),
    )
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        turn.step(np.zeros(4, dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        turn.step(np.array([np.nan], dtype=np.float32))


def test_the_authority_scales_the_correction_and_its_schedule_ramps_it_from_zero():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from zoe_env.sb3_callbacks import AuthoritySchedule

    env = ResidualAction(
        gym.make("ZoeFlat-v1", track="feedforward"), mode="turn", scale=0.25, correction_cost=1.0
    )
    env.reset(seed=0)
    full = env.residual.act(np.array([0.8], dtype=np.float32))
    env.set_authority(0.0)  # no authority: the base itself, and nothing to pay, whatever the actor asks
    np.testing.assert_array_equal(
        env.residual.act(np.array([0.8], dtype=np.float32)), env.residual.base_action
    )
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert info["reward_correction"] == 0.0
    env.set_authority(0.5)
    half = env.residual.wheels(np.array([0.8], dtype=np.float32))
    env.set_authority(1.0)
    np.testing.assert_allclose(half, 0.5 * env.residual.wheels(np.array([0.8], dtype=np.float32)), rtol=1e-6)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.residual.act(np.array([0.8], dtype=np.float32)), full)  # 1: as before
    for bad in (-0.1, 1.5, float("nan"), True):
        with pytest.raises(ValueError, match="authority must be a number in"):
            env.set_authority(bad)
    # the schedule: linear in the run's env steps, 0 at its start, 1 from ramp_steps on
    venv = DummyVecEnv([lambda: ResidualAction(gym.make("ZoeFlat-v1", track="feedforward"), mode="turn")] * 2)
    schedule = AuthoritySchedule(ramp_steps=1000)

    class Run:  # what BaseCallback reads of its model
        num_timesteps = 0
        logger = None

        def get_env(self):
            return venv

    run = Run()
    schedule.init_callback(run)  # type: ignore[arg-type]
    schedule.on_training_start({}, {})
    seen = [venv.get_attr("residual")[1].authority]
    for steps in (250, 1000, 4000):
        run.num_timesteps = steps
        schedule.on_step()
        seen.append(venv.get_attr("residual")[1].authority)
    assert seen == [0.0, 0.25, 1.0, 1.0]
    with pytest.raises(ValueError, match="ramp_steps must be an integer >= 1"):
        AuthoritySchedule(ramp_steps=0)


def test_the_config_is_checked_and_round_trips_through_its_file(tmp_path):
    for bad, match in (
        ({"base": "telepathy"}, "residual base must be one of"),
        ({"mode": "mul"}, "residual mode must be one of"),
        ({"scale": 0.0}, "residual scale must be > 0"),
        ({"correction_cost": -1.0}, "correction_cost must be >= 0"),
        ({"gate": 0.05, "gate_release": 0.07}, "gate_release must be in"),
        ({"track": "vision"}, "track must be one of"),
        ({"algo": "DQN"}, "algo must be one of"),
        ({"deadband": 0.1}, "unknown keys \\['deadband'\\]"),
    ):
        with pytest.raises(ValueError, match=match):
            ResidualConfig.from_dict(bad)
    config = ResidualConfig(base="heading_pi", track="path_following", mode="turn", scale=0.25, gate=0.07)
    config.dump(tmp_path)
    assert ResidualConfig.load(tmp_path) == config
    with pytest.raises(ValueError, match="the env's"):
        ResidualAction(gym.make("ZoeFlat-v1", track="feedforward"), track="path_following")
    with pytest.raises(ValueError, match="runs on"):
        ResidualAction(gym.make("ZoeFlat-v1", track="feedforward"), base="heading_pi")


def test_the_wrapper_passes_gymnasiums_checker_and_records_its_arguments():
    env = ResidualAction(gym.make("ZoeRough-v1", track="feedforward"), scale=0.2, gate=0.07)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(env, skip_render_check=True)
    assert env._saved_kwargs == {"scale": 0.2, "gate": 0.07}
    rebuilt = ResidualAction(gym.make("ZoeRough-v1", track="feedforward"), **env._saved_kwargs)
    assert rebuilt.config == env.config


def test_a_shut_gate_gives_the_base_action_and_rough_ground_opens_it():
    env = ResidualAction(gym.make("ZoeRough-v1", track="feedforward"), gate=0.07, gate_release=0.035)
    env.reset(seed=3)
    full = np.ones(4, dtype=np.float32)
    opened_at = None
    for k in range(400):
        base = env.residual.base_action.copy()
        shut = not env.residual.gate.open
        action = env.residual.act(full)
        if shut:
            assert action.tobytes() == base.tobytes()
        elif opened_at is None:
            opened_at = k
        _, _, done, cut, info = env.step(full)
        assert info["gate_open"] == (not shut)
        if done or cut:
            break
    assert opened_at is not None and opened_at > 20  # a 5 s average needs time to rise


def _episode_seeds(env, n: int, first: int | None) -> list[int]:
    """Return the episode seeds the env below ``env`` is reset with over ``n`` resets."""
    seen: list[int] = []
    inner = env.env.unwrapped
    original = inner.reset

    def spy(*, seed=None, options=None):
        seen.append(seed)
        return original(seed=seed, options=options)

    inner.reset = spy
    env.reset(seed=first)
    for _ in range(n - 1):
        env.reset()
    return seen


def test_training_draws_every_episode_from_the_training_range_and_validation_replays_its_own():
    seeds = _episode_seeds(TrainingSeeds(gym.make("ZoeFlat-v1")), 300, first=123)
    assert all(0 <= s <= 99_999 for s in seeds) and len(set(seeds)) > 250
    assert _episode_seeds(TrainingSeeds(gym.make("ZoeFlat-v1")), 300, first=123) == seeds  # reproducible
    assert _episode_seeds(TrainingSeeds(gym.make("ZoeFlat-v1")), 300, first=124) != seeds
    with pytest.raises(ValueError, match="one seed purpose"):
        TrainingSeeds(gym.make("ZoeFlat-v1"), low=0, high=150_000)
    cycle = ValidationSeeds(gym.make("ZoeFlat-v1"), (170_000, 170_001))
    assert _episode_seeds(cycle, 3, first=0) == [170_000, 170_001, 170_000]
    assert _episode_seeds(cycle, 1, first=5) == [170_000]  # a seeded reset starts them over


class _Linear:
    """A stand-in for an SB3 model: a fixed linear map of the agent's observation."""

    def __init__(self, size: int, out: int, seed: int = 0, spread: float = 0.05) -> None:
        self.w = np.random.default_rng(seed).normal(0.0, spread, (out, size))

    def predict(self, obs, deterministic=True):
        return np.tanh(self.w @ np.asarray(obs, dtype=np.float64)).astype(np.float32), None


def test_the_shipped_policy_drives_exactly_as_the_wrapper_it_trained_in():
    config = ResidualConfig(scale=0.2)
    env = ResidualAction(gym.make("ZoeRough-v1", track="feedforward"), scale=0.2)
    model = _Linear(env.observation_space.shape[0], 4)
    policy = ResidualPolicy(config, model)
    plain = gym.make("ZoeRough-v1", track="feedforward")
    wobs, _ = env.reset(seed=11)
    obs, _ = plain.reset(seed=11)
    for k in range(150):
        correction, _ = model.predict(wobs)
        wobs, *_ = env.step(correction)
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = plain.step(action)
        assert obs.tobytes() == wobs[: obs.size].tobytes(), k


def _train(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            str(ROOT / "agents" / "train_residual.py"),
            "--out",
            str(tmp_path / "agent"),
            "--timesteps",
            "200",
            "--eval-freq",
            "100",
            "--eval-episodes",
            "1",
            "--no-progress-bar",
            *extra,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )


def test_zoe_train_writes_an_agent_the_leaderboard_runs_in_its_sandbox(tmp_path):
    done = _train(tmp_path, "--seed", "3")
    assert done.returncode == 0, done.stderr[-3000:]
    folder = tmp_path / "agent"
    record = json.loads((folder / "train.json").read_text())
    assert record["seed"] == 3 and record["timesteps"] == 200 and record["validation_seeds"][0] >= 100_000
    assert record["conf"] == "sac"  # the shipped file by name, not a site-packages path
    assert {p.name for p in folder.iterdir()} >= {
        "residual.toml",
        "model.zip",
        "vecnormalize.pkl",
        "evaluations.npz",
    }
    assert find_agent(str(folder)) == folder.resolve()
    from zoe_env.leaderboard.submission import PolicyProcess, parse_submission

    sub = parse_submission(f"residual:{folder}")
    assert sub.name == "agent" and sub.tracks == ("feedforward",)
    local = ResidualPolicy.load(folder)
    env = gym.make("ZoeRough-v1", track="feedforward")
    obs, _ = env.reset(seed=1)
    proc = PolicyProcess(sub.spec, "feedforward", files=sub.files)
    proc.start()
    try:
        for k in range(20):
            remote = proc.act(obs, episode_start=k == 0)
            mine, _ = local.predict(obs, episode_start=np.array([k == 0]))
            np.testing.assert_array_equal(np.asarray(remote, dtype=np.float32), mine)
            obs, *_ = env.step(mine)
    finally:
        proc.close()
    assert proc.sandbox_status is not None


def test_zoe_train_names_its_shipped_files_and_refuses_others_in_one_line(tmp_path):
    from zoe_env.cli import main

    for name in ("sac", "sac_asymmetric", "sac_path_following"):
        done = subprocess.run(
            [sys.executable, "-m", "zoe_env", "train", "--print-conf", name],
            capture_output=True,
            text=True,
            cwd=tmp_path,  # any folder
            timeout=120,
        )
        assert done.returncode == 0, done.stderr
        path = Path(done.stdout.strip())
        assert path.is_file() and path.name == f"{name}.yml" and "ZoeRough-v1" in path.read_text()
    for argv, reason in (
        (
            ["--print-conf", "nope"],
            "no shipped file 'nope'; they are sac, sac_asymmetric, sac_path_following",
        ),
        (
            ["--conf", "nope", "--out", str(tmp_path / "a")],
            "neither a shipped file (sac, sac_asymmetric, sac_path_following)",
        ),
        (["--seed", "1"], "--out DIR is required"),
    ):
        with pytest.raises(SystemExit) as err:
            main(["train", *argv])
        assert reason in str(err.value), argv
    assert not (tmp_path / "a").exists()  # refused before anything was built


def test_zoe_train_refuses_a_seed_outside_its_range(tmp_path):
    for seed in ("-1", str(2**31)):
        done = _train(tmp_path, "--seed", seed)
        assert done.returncode != 0 and "--seed must be in [0, 2147483647]" in done.stderr


def _obs_count(path: Path) -> float:
    import pickle

    with open(path, "rb") as fh:  # a run's own VecNormalize file
        return float(pickle.load(fh).obs_rms.count)


def test_a_training_run_killed_at_any_moment_resumes_from_its_last_complete_checkpoint(tmp_path):
    import os
    import signal
    import time

    from stable_baselines3 import SAC

    sys.path.insert(0, str(ROOT / "agents"))
    try:
        from train_residual import latest_checkpoint
    finally:
        sys.path.remove(str(ROOT / "agents"))
    folder = tmp_path / "agent"
    args = [sys.executable, str(ROOT / "agents" / "train_residual.py"), "--out", str(folder)]
    args += ["--timesteps", "600", "--eval-freq", "100", "--eval-episodes", "1", "--no-progress-bar"]
    args += ["--checkpoint-freq", "100", "--set", "learning_starts=50", "--seed", "5"]
    run = subprocess.Popen(args, cwd=ROOT, start_new_session=True, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while (
            latest_checkpoint(folder / "checkpoints") is None
            or (latest_checkpoint(folder / "checkpoints") or {})["num_timesteps"] < 200
        ):
            assert run.poll() is None, run.stderr.read() if run.stderr else ""
            assert time.monotonic() < deadline, "no checkpoint in 300 s"
            time.sleep(0.05)
        time.sleep(0.7)  # somewhere in the next steps, a checkpoint's files perhaps half written
    finally:
        os.killpg(run.pid, signal.SIGKILL)
        run.wait()
    assert not (folder / "train.json").exists()  # it was cut off, not finished
    last = latest_checkpoint(folder / "checkpoints")
    assert last is not None and 200 <= last["num_timesteps"] < 600
    at = last["num_timesteps"]
    counted = _obs_count(last["files"]["vecnormalize"])  # before the resume prunes it
    again = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode != 0 and f"checkpointed at step {at}: --resume continues it" in again.stderr
    for changed, named in (
        ([*args[:-1], "6"], "differs in seed"),
        ([*args, "--set", "gamma=0.9"], "overrides"),
    ):
        other = subprocess.run([*changed, "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert other.returncode != 0 and named in other.stderr, other.stderr[-2000:]
    fewer = [*args, "--resume"]
    fewer[fewer.index("600")] = "100"
    short = subprocess.run(fewer, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert short.returncode != 0 and "below the checkpoint's step" in short.stderr
    saved = SAC.load(str(last["files"]["model"]), device="cpu")
    weights = {k: v.clone() for k, v in saved.policy.actor.state_dict().items()}
    assert saved.num_timesteps == at and getattr(saved, "zoe_started_at_base", False)  # not zeroed again
    assert any(float(v.abs().sum()) > 0 for k, v in weights.items() if k.startswith("mu."))  # it learnt
    from zoe_env.sb3_callbacks import StartAtBase

    start = StartAtBase()
    start.init_callback(saved)
    start.on_training_start({}, {})  # what the resumed run's file callback does first
    for key, value in saved.policy.actor.state_dict().items():
        assert value.equal(weights[key]), key  # a resumed agent is not zeroed back to its base

    done = subprocess.run([*args, "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads((folder / "train.json").read_text())
    assert record["resumed_at"] == at and record["timesteps"] == 600
    final = SAC.load(str(folder / "model.zip"), device="cpu")
    assert final.num_timesteps == 600
    final.load_replay_buffer(str(latest_checkpoint(folder / "checkpoints")["files"]["replay_buffer"]))
    # the steps before the cut and after it, less one vector step a checkpoint: SB3 calls its
    # callbacks before it stores the step's transition (so the resume lost one, the last holds one less)
    assert final.replay_buffer.size() * final.n_envs == 600 - 2 * final.n_envs
    with np.load(folder / "evaluations.npz") as curve:
        steps = list(curve["timesteps"])
    assert steps == list(range(100, 601, 100))  # one curve: no point lost, none twice
    # the normalisation went on from the checkpoint's statistics (fresh ones would count 600 - at)
    assert counted >= at and _obs_count(folder / "vecnormalize.pkl") >= 600
    finished = subprocess.run([*args, "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert finished.returncode != 0 and "already finished" in finished.stderr
    assert len(list((folder / "checkpoints").glob("*_steps.json"))) == 2  # the last two kept


def test_a_residual_policy_drives_the_rover_over_the_link():
    from zoe_env.hardware import ZoeHardwareEnv
    from zoe_env.hardware.emulator import RoverEmulator

    config = ResidualConfig(scale=0.2)
    size = interface.obs_size("feedforward") + 4
    emu = RoverEmulator(env_id="ZoeFlat-v1")
    threading.Thread(target=emu.serve, kwargs={"duration": 60}, daemon=True).start()
    # slow enough that the base reaches its speed at once, corrections small enough that no
    # command meets the link's acceleration limit: the link then passes every action as it is
    command, episode = {"speed": 0.01}, {"length": 1.0}
    env = ZoeHardwareEnv(
        f"udp://127.0.0.1:{emu.address[1]}",
        track="feedforward",
        link_timeout=2.0,
        command=command,
        episode=episode,
    )
    sim = gym.make("ZoeFlat-v1", track="feedforward", command=command, episode=episode)
    try:
        policies = [ResidualPolicy(config, _Linear(size, 4, spread=1e-3)) for _ in range(2)]
        _, steps = lockstep((env, sim), policies, 0, 15)
        assert steps == 15
    finally:
        env.close()
        emu.shutdown()


@pytest.mark.slow
def test_rl_baselines3_zoo_trains_the_residual_from_the_same_file(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "rl_zoo3.train",
            "--algo",
            "sac",
            "--gym-packages",
            "zoe_env",
            "--env",
            "ZoeRough-v1",
            "--conf-file",
            str(ROOT / "agents" / "hyperparams" / "sac.yml"),
            "-n",
            "300",
            "--eval-freq",
            "-1",
            "-f",
            str(tmp_path),
            "--seed",
            "1",
            "-params",
            "learning_starts:100",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert list(tmp_path.rglob("ZoeRough-v1.zip")), sorted(str(p) for p in tmp_path.rglob("*"))


@pytest.mark.parametrize("conf", ["sac", "sac_path_following", "sac_asymmetric"])
def test_an_untrained_agent_is_its_base_bit_for_bit_on_every_stratum_kind(tmp_path, conf):
    """``zoe train --timesteps 0`` saves the agent as training starts it: on a ramp, a step, a side
    slope and randomised rough ground (tuning seeds, the reference runs too) its every action, and
    so its episode, is its base's. SB3's default initialisation gave a biased correction."""
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.rollout import run_episode

    done = _train(tmp_path, "--conf", conf, "--timesteps", "0")
    assert done.returncode == 0, done.stderr[-3000:]
    agent = ResidualPolicy.load(tmp_path / "agent")
    track = agent.config.track
    base = _base(agent.config.base, track)
    suite = load_suite()
    for k, stratum in enumerate(("ramp", "step", "cross_slope", "rough_randomised")):
        case = suite.strata[stratum].cases[-1]
        kwargs = {**case.kwargs, "episode": {**case.kwargs.get("episode", {}), "length": 2.0}}
        for reference in (False, True):
            runs = []
            for policy in (agent, base):
                env = gym.make(case.env_id, track=track, **kwargs)
                actions: list[bytes] = []
                summary = run_episode(
                    env,
                    policy,
                    150_000 + k,
                    reference,
                    on_step=lambda i, o, a, seen=actions: seen.append(a.tobytes()),
                )
                env.close()
                runs.append((actions, summary.as_dict()))
            assert len(runs[0][0]) > 10 and runs[0][0] == runs[1][0], (stratum, reference)
            assert runs[0][1] == runs[1][1], (stratum, reference)


def test_the_start_at_base_callback_zeroes_a_fresh_actor_only_and_uniform_warm_up_is_refused(tmp_path):
    """The hyperparameter files' StartAtBase callback (the zoo passes it to learn) zeroes a fresh
    actor when learn starts, and leaves a started one as it is (the zoo's -i continues training);
    a warm-up of uniform random corrections is refused in one line, SB3's default included."""
    from stable_baselines3 import SAC

    from zoe_env.sb3_callbacks import StartAtBase

    env = ResidualAction(gym.make("ZoeFlat-v1", track="feedforward"), scale=0.25, mode="turn")
    model = SAC("MlpPolicy", env, learning_starts=100, use_sde=True, use_sde_at_warmup=True, seed=0)
    probe = np.random.default_rng(0).normal(size=(32, env.observation_space.shape[0]))
    assert np.abs(model.predict(probe, deterministic=True)[0]).max() > 1e-3  # SB3's own start
    model.learn(1, callback=StartAtBase())
    assert np.all(model.predict(probe, deterministic=True)[0] == 0.0)
    model.save(tmp_path / "started.zip")
    again = SAC.load(tmp_path / "started.zip", env=env)
    import torch

    head = [m for m in again.policy.actor.mu.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():  # as if trained since: a callback must not wipe it
        head.bias.fill_(0.3)
    moved = again.predict(probe, deterministic=True)[0]
    again.learn(1, callback=StartAtBase(), reset_num_timesteps=True)
    assert np.abs(moved).max() > 0.1 and np.array_equal(again.predict(probe, deterministic=True)[0], moved)
    done = _train(tmp_path, "--set", "use_sde_at_warmup=false", "--timesteps", "0")
    assert done.returncode == 1 and "uniform random corrections" in done.stderr, done.stderr[-2000:]


class _Constant:
    def __init__(self, value: float):
        self.value = np.array([value], dtype=np.float32)

    def predict(self, obs, deterministic=True):
        return self.value, None


@pytest.mark.parametrize(
    ("base", "track", "correction"),
    [
        ("kinematic_3d", "feedforward", 0.0),
        ("kinematic_3d", "feedforward", 0.4),
        ("heading_pi", "path_following", 0.0),
    ],
)
def test_the_score_rewards_return_is_the_points_the_leaderboard_takes_off(base, track, correction):
    """reward='score': an episode's undiscounted return is 100 x (its leaderboard score - 1), the
    score taken as the board takes it (the corrected controller's run against its own reference
    run). A constant correction turns the rover as much on flat ground and costs no score: the
    env's own reward charged it (its heading term is against the commanded path)."""
    import math

    from zoe_env.leaderboard.scoring import score_episode
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.rollout import run_episode

    kwargs = {"track": track, "episode": {"length": 3.0}}
    config = {"base": base, "mode": "turn", "scale": 0.25}
    env = ResidualAction(gym.make("ZoeRough-v1", **kwargs), **config, reward="score")
    seed = 150_321
    env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(np.full(1, correction, dtype=np.float32))
        total += float(reward)
        steps += 1
        assert math.isfinite(info["reward_env"])  # the env's own, kept beside it
        if terminated or truncated:
            break
    plain = gym.make("ZoeRough-v1", **kwargs)
    policy = ResidualPolicy(ResidualConfig(**config, track=track), _Constant(correction))
    run = run_episode(plain, policy, seed)
    ref = run_episode(plain, policy, seed, reference=True)
    score = score_episode(load_suite().rule, track, run.as_dict(), ref.as_dict()).score
    assert steps > 20 and score < 1.0
    assert total == pytest.approx(100.0 * (score - 1.0), abs=1e-9)
    with pytest.raises(ValueError, match="reference runs itself"):
        env.reset(seed=seed, options={"reference": True})
    with pytest.raises(ValueError, match="reward must be one of"):
        ResidualConfig(reward="progress")


class _Feedback:
    """A closed-loop correction: tanh of a fixed linear map of what the agent sees."""

    def __init__(self, size: int, seed: int):
        self.gain = np.random.default_rng(seed).normal(0.0, 0.3, (1, size))

    def predict(self, obs, deterministic=True):
        return np.tanh(self.gain @ np.asarray(obs, dtype=np.float64).reshape(-1)).astype(np.float32), None


def test_the_board_rewards_return_is_the_boards_score_of_a_closed_loop_agent_and_the_replay_s_is_not():
    """reward='board': a training episode is the run and then its reference run, the agent acting in
    both, and its undiscounted return is 100 x (the board's score - 1) for any policy, closed loop
    included; reward='score' (its corrections replayed over the base) misses a closed-loop agent's."""
    from zoe_env.leaderboard.scoring import score_episode
    from zoe_env.leaderboard.suite import load_suite
    from zoe_env.rollout import run_episode

    kwargs = {"track": "feedforward", "episode": {"length": 3.0}}
    config = {"base": "kinematic_3d", "mode": "turn", "scale": 0.25}
    seed, totals, lengths = 150_322, {}, {}
    for reward in ("board", "score"):
        env = ResidualAction(gym.make("ZoeRough-v1", **kwargs), **config, reward=reward)
        agent = _Feedback(env.observation_space.shape[0], 7)
        obs, _ = env.reset(seed=seed)
        total, steps, switched = 0.0, 0, 0
        while True:
            obs, r, terminated, truncated, info = env.step(agent.predict(obs)[0])
            total, steps, switched = total + float(r), steps + 1, switched + ("reference_run" in info)
            if terminated or truncated:
                break
        totals[reward], lengths[reward] = total, (steps, switched)
    plain = gym.make("ZoeRough-v1", **kwargs)
    agent = _Feedback(env.observation_space.shape[0], 7)  # the same map, on the board
    policy = ResidualPolicy(ResidualConfig(**config, track="feedforward"), agent)
    run = run_episode(plain, policy, seed)
    ref = run_episode(plain, policy, seed, reference=True)
    board = score_episode(load_suite().rule, "feedforward", run.as_dict(), ref.as_dict()).score
    assert lengths["board"] == (run.steps + ref.steps, 1) and lengths["score"] == (run.steps, 0)
    assert board < 0.95  # the feedback turns the rover: a score to get right
    assert totals["board"] == pytest.approx(100.0 * (board - 1.0), abs=1e-9)
    assert abs(totals["score"] - 100.0 * (board - 1.0)) > 1.0  # the replay is not the agent's own reference
    with pytest.raises(ValueError, match="the wrapper TimeLimit under it would not see"):
        limited = gym.wrappers.TimeLimit(gym.make("ZoeRough-v1", **kwargs), 500)
        ResidualAction(limited, **config, reward="board")
    with pytest.raises(ValueError, match="reward='board' runs its reference runs itself"):
        ResidualAction(gym.make("ZoeRough-v1", **kwargs), **config, reward="board").reset(
            seed=seed, options={"reference": True}
        )


def test_the_suite_mix_runs_each_episode_as_the_leaderboard_runs_its_case_and_weighs_as_the_board():
    """ZoeSuite-v1 on a seed is the drawn case's env on that seed, bit for bit; the seed decides the
    draw; consecutive seeds (the validation episodes) meet every stratum; a stratum's cases come
    in proportion to their scored seeds, as the board pools them; unseeded, the training range."""
    from collections import Counter

    from zoe_env.leaderboard.suite import load_suite

    sys.path.insert(0, str(ROOT / "agents"))
    try:
        from train_residual import VALIDATION_SEEDS
    finally:
        sys.path.remove(str(ROOT / "agents"))

    suite = load_suite()
    mix = gym.make("ZoeSuite-v1", track="feedforward")
    met = {mix.reset(seed=seed)[1]["stratum"] for seed in VALIDATION_SEEDS}
    assert met == set(suite.strata)
    ramp = suite.strata["ramp"]
    h = list(suite.strata).index("ramp")
    drawn = Counter(mix.reset(seed=h + len(suite.strata) * k)[1]["case"] for k in range(300))
    total = sum(len(c.seeds) for c in ramp.cases)
    assert len(ramp.cases) > 1 and len({len(c.seeds) for c in ramp.cases}) > 1  # unequal, so it tells
    for case in ramp.cases:
        expected = 300 * len(case.seeds) / total
        assert abs(drawn[case.name] - expected) < 4 * np.sqrt(expected) + 1, (case.name, drawn, expected)
    for seed in (3, 4, 5):
        obs, info = mix.reset(seed=seed)
        case = suite.case(info["stratum"], info["case"])
        again, again_info = mix.reset(seed=seed)
        assert (again_info["stratum"], again_info["case"]) == (info["stratum"], info["case"])
        own = gym.make(case.env_id, track="feedforward", **case.kwargs)
        ref, _ = own.reset(seed=seed)
        assert obs.tobytes() == again.tobytes() == ref.tobytes()
        rng = np.random.default_rng(seed)
        for _ in range(30):
            action = rng.uniform(-1, 1, 4).astype(np.float32)
            a, *_ = mix.step(action)
            b, *_ = own.step(action)
            assert a.tobytes() == b.tobytes()
        own.close()
    mix.reset(seed=7)
    for _ in range(20):
        mix.reset()
        assert 0 <= mix.unwrapped.active.episode_seed < 100_000
    check_env(mix.unwrapped, skip_render_check=True)
    mix.close()


def test_the_score_reward_on_the_suite_mix_runs_each_reference_in_its_own_cases_env():
    env = ResidualAction(
        TrainingSeeds(gym.make("ZoeSuite-v1", track="feedforward")),
        base="kinematic_3d",
        mode="turn",
        reward="score",
    )
    seen = set()
    for seed in range(6):
        _, info = env.reset(seed=seed)
        active = env.unwrapped.active
        assert env.shaping.reference_env is not active
        assert env.shaping.reference_env.config == active.config  # the same case, on flat ground
        assert 0 <= active.episode_seed <= 99_999  # TrainingSeeds' range
        seen.add(info["stratum"])
        for _ in range(5):
            _, reward, *_ = env.step(np.zeros(1, dtype=np.float32))
            assert np.isfinite(reward)
    assert len(seen) >= 3
