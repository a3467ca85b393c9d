"""The residual wrapper and the training script (smoke)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import zoe_env  # noqa: F401
from zoe_env import interface
from zoe_env.controllers import Kinematic2D, Kinematic3D
from zoe_env.wrappers import ResidualAction

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cls", [Kinematic2D, Kinematic3D])
def test_zero_residual_is_the_base_policy_bitwise(cls):
    plain = gym.make("ZoeRough-v0")
    wrapped = ResidualAction(gym.make("ZoeRough-v0"), cls(dt=0.05), scale=0.2)
    base = cls(dt=0.05)
    obs, _ = plain.reset(seed=7)
    wobs, _ = wrapped.reset(seed=7)
    assert wobs.shape == (interface.OBS_SIZE + 4,) and wrapped.observation_space.contains(wobs)
    for k in range(120):
        action, _ = base.predict(obs, episode_start=np.array([k == 0]))
        np.testing.assert_array_equal(wobs[-4:], action)  # the base action is appended
        obs, r1, t1, u1, _ = plain.step(action)
        wobs, r2, t2, u2, _ = wrapped.step(np.zeros(4, dtype=np.float32))
        assert obs.tobytes() == wobs[:-4].tobytes() and (r1, t1, u1) == (r2, t2, u2)


def test_residual_adds_the_scaled_correction_and_clips():
    wrapped = ResidualAction(
        gym.make("ZoeFlat-v0"), Kinematic3D(dt=0.05), scale=0.5, append_base_action=False
    )
    obs, _ = wrapped.reset(seed=0)
    assert obs.shape == (interface.OBS_SIZE,)
    base = wrapped._base.copy()
    _, _, _, _, info = wrapped.step(np.full(4, 1.0, dtype=np.float32))
    np.testing.assert_array_equal(info["base_action"], base)
    applied = wrapped.unwrapped.data.ctrl / 4.0
    np.testing.assert_allclose(applied, np.clip(base + 0.5, -1, 1), atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        wrapped.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        wrapped.step(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="scale"):
        ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), scale=0.0)


def test_correction_cost_charges_the_residual_only():
    plain = ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), scale=0.2)
    charged = ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), scale=0.2, correction_cost=3.0)
    plain.reset(seed=0)
    charged.reset(seed=0)
    for correction in (np.zeros(4), np.array([0.5, -0.5, -0.5, 0.5]), np.array([1.0, 0.0, 0.0, -1.0])):
        action = correction.astype(np.float32)
        _, r0, *_, info0 = plain.step(action)
        _, r1, *_, info1 = charged.step(action)
        expected = -3.0 * float(np.sum((0.2 * correction) ** 2))
        assert r1 - r0 == pytest.approx(expected, abs=1e-12)
        assert info1["reward_correction"] == pytest.approx(expected) and "reward_correction" not in info0
    with pytest.raises(ValueError, match="correction_cost"):
        ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), correction_cost=-1.0)


def test_training_smoke_produces_a_loadable_model(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "zoe_env.cli",
        "train",
        "--algo",
        "sac",
        "--timesteps",
        "200",
        "--eval-freq",
        "100",
        "--eval-episodes",
        "1",
        "--checkpoint-freq",
        "100",
        "--out",
        str(tmp_path),
        "--name",
        "smoke",
        "--no-progress-bar",
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    model_path = tmp_path / "smoke" / "model.zip"
    assert model_path.exists() and list((tmp_path / "smoke" / "checkpoints").glob("*.zip"))
    import yaml
    from stable_baselines3 import SAC

    from zoe_env.wrappers import action_size

    config = yaml.safe_load((tmp_path / "smoke" / "config.yml").read_text())
    model = SAC.load(model_path, device="cpu")
    assert model.observation_space.shape == (interface.OBS_SIZE + 4,)
    action, _ = model.predict(np.zeros(interface.OBS_SIZE + 4), deterministic=True)
    assert action.shape == (action_size(config["residual_mode"]),) and np.all(np.abs(action) <= 1)
    # trained on normalised observations: the statistics lie beside the final and the best model,
    # and the leaderboard's loader applies them
    for folder in (tmp_path / "smoke", tmp_path / "smoke" / "best"):
        assert (folder / "vecnormalize.pkl").is_file()
    from zoe_env.leaderboard.submission import NormalizedModel, _load_policy

    options = f"{config['residual_scale']}:{config['residual_mode']}:0.0:{config['residual_gate']}"
    policy = _load_policy(f"residual:kinematic3d:SAC:{model_path}:{options}")
    assert isinstance(policy.model, NormalizedModel)
    obs, _ = gym.make("ZoeRough-v0").reset(seed=0)
    act, _ = policy.predict(obs, episode_start=np.array([True]))
    assert act.shape == (4,) and np.all(np.isfinite(act))
    resumed = subprocess.run(
        [*cmd[:-1], "--resume", "--no-progress-bar", "--timesteps", "100"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    # resumed from the latest checkpoint, its step count carried on (a multiple of n_envs)
    assert re.search(r"resuming from \S*rl_model_(\d+)_steps\.zip at \1 steps", resumed.stdout), (
        resumed.stdout
    )


def _train_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_residual", ROOT / "agents" / "train_residual.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["train_residual"] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_axle_heading_reward_swaps_only_the_heading_term():
    train = _train_module()
    kwargs = {"terrain": "ramp_left"}
    body = train.make_env("ZoeRamp-v0", kwargs, 0.25, 5.0, "mul", heading_reference="body")
    axles = train.make_env("ZoeRamp-v0", kwargs, 0.25, 5.0, "mul", heading_reference="axles")
    o1, _ = body.reset(seed=0)
    o2, _ = axles.reset(seed=0)
    weight = axles.unwrapped.reward_weights.heading
    swings = []
    for _ in range(500):  # onto the ramp: the axles steer, the body's yaw swings
        correction = np.zeros(4, dtype=np.float32)
        o1, r1, *_, i1 = body.step(correction)
        o2, r2, *_, i2 = axles.step(correction)
        assert o1.tobytes() == o2.tobytes()  # the same drive: only the reward differs
        state = axles.unwrapped.sim.read_state(update=False)
        heading = i2["heading_error"] + 0.5 * (state.steer_front + state.steer_rear)
        assert i2["reward_heading"] == pytest.approx(-weight * abs(heading), abs=1e-12)
        assert r2 - r1 == pytest.approx(i2["reward_heading"] - i1["reward_heading"], abs=1e-9)
        swings.append((abs(i1["heading_error"]), abs(heading)))
    body_swing, axle_swing = np.max(swings, axis=0)
    assert body_swing > np.radians(2.0) and axle_swing < 0.5 * body_swing
    with pytest.raises(ValueError, match="heading_reference"):
        train.make_env("ZoeRamp-v0", kwargs, 0.25, heading_reference="wheels")


def test_select_checkpoint_pairs_each_model_with_its_statistics(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "select_checkpoint", ROOT / "agents" / "select_checkpoint.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "best").mkdir()
    for steps in (5000, 10000):
        (run / "checkpoints" / f"rl_model_{steps}_steps.zip").write_bytes(b"z")
    (run / "checkpoints" / "rl_model_vecnormalize_10000_steps.pkl").write_bytes(b"s")
    (run / "checkpoints" / "rl_model_replay_buffer_10000_steps.pkl").write_bytes(b"b")
    (run / "best" / "best_model.zip").write_bytes(b"z")
    (run / "best" / "vecnormalize.pkl").write_bytes(b"s")
    found = module.candidates(run)
    assert list(found) == ["   5000 steps", "  10000 steps", "best (EvalCallback)"]
    assert found["   5000 steps"][1] is None
    assert found["  10000 steps"][1].name == "rl_model_vecnormalize_10000_steps.pkl"
    assert found["best (EvalCallback)"][1] == run / "best" / "vecnormalize.pkl"
    with pytest.raises(SystemExit, match="tuning range"):
        module.main([str(run), "--seeds", "1000000-1000003"])


def test_multiplicative_residual_scales_each_wheel_and_keeps_a_zero_base_at_rest():
    from zoe_env.wrappers import residual_action

    base = np.array([0.4, 0.4, -0.2, 0.0], dtype=np.float32)
    correction = np.array([1.0, -1.0, 0.5, 1.0], dtype=np.float32)
    out = residual_action(base, correction, 0.25, "mul")
    np.testing.assert_allclose(out, base * (1 + 0.25 * correction), rtol=1e-6)
    assert out[3] == 0.0  # a wheel the base holds still stays still
    assert residual_action(base, np.zeros(4), 0.25, "mul").tobytes() == base.tobytes()
    np.testing.assert_allclose(
        residual_action(base, correction, 0.25), np.clip(base + 0.25 * correction, -1, 1)
    )
    with pytest.raises(ValueError, match="mode"):
        residual_action(base, correction, 0.25, "pow")
    with pytest.raises(ValueError, match="mode"):
        ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), mode="pow")


def test_deadband_leaves_the_base_alone_bitwise_and_stretches_the_rest():
    from zoe_env.wrappers import dead_zone, residual_action

    c = np.array([0.19, -0.2, 0.6, -1.0], dtype=np.float32)
    np.testing.assert_allclose(dead_zone(c, 0.2), [0.0, 0.0, 0.5, -1.0], atol=1e-7)
    assert dead_zone(c, 0.0).tobytes() == c.tobytes()
    base = np.array([0.4, -0.3, 0.2, 0.1], dtype=np.float32)
    inside = np.array([0.19, -0.19, 0.05, -0.2], dtype=np.float32)
    for mode in ("add", "mul"):
        assert residual_action(base, inside, 0.25, mode, 0.2).tobytes() == base.tobytes()
    np.testing.assert_allclose(
        residual_action(base, c, 0.25, "mul", 0.2), base * (1 + 0.25 * dead_zone(c, 0.2)), rtol=1e-6
    )
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="deadband"):
            residual_action(base, c, 0.25, "mul", bad)
        with pytest.raises(ValueError, match="deadband"):
            ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), deadband=bad)


def test_a_correction_within_the_deadband_drives_as_the_base_and_costs_nothing():
    plain = gym.make("ZoeRough-v0")
    wrapped = ResidualAction(
        gym.make("ZoeRough-v0"), Kinematic3D(), scale=0.25, mode="mul", deadband=0.2, correction_cost=5.0
    )
    base = Kinematic3D()
    obs, _ = plain.reset(seed=3)
    wrapped.reset(seed=3)
    rng = np.random.default_rng(0)
    for k in range(60):
        action, _ = base.predict(obs, episode_start=np.array([k == 0]))
        obs, r1, *_ = plain.step(action)
        small = rng.uniform(-0.2, 0.2, 4).astype(np.float32)
        wobs, r2, *_, info = wrapped.step(small)
        assert obs.tobytes() == wobs[:-4].tobytes() and r1 == r2 and info["reward_correction"] == 0.0
    _, _, *_, info = wrapped.step(np.array([0.6, 0, 0, 0], dtype=np.float32))
    assert info["reward_correction"] == pytest.approx(-5.0 * (0.25 * 0.5) ** 2, rel=1e-6)


def test_residual_specs_name_a_bad_scale_mode_deadband_or_gate(tmp_path):
    from zoe_env.leaderboard.submission import parse_submission

    model = tmp_path / "m.zip"
    model.write_bytes(b"not read here")
    parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:mul")
    with pytest.raises(ValueError, match="MODE"):
        parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:pow")
    with pytest.raises(ValueError, match="SCALE"):
        parse_submission(f"residual:kinematic3d:SAC:{model}:big")
    with pytest.raises(ValueError, match="SCALE"):
        parse_submission(f"residual:kinematic3d:SAC:{model}:-1")
    parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:mul:0.2")
    for bad in ("wide", "1.0", "-0.1"):
        with pytest.raises(ValueError, match="DEADBAND"):
            parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:mul:{bad}")
    parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:turn:0.0:0.07")
    for bad in ("open", "-0.07", "nan"):
        with pytest.raises(ValueError, match="GATE"):
            parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:turn:0.0:{bad}")
    parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:turn:0.0:0.07:0.035")
    for bad in ("low", "-0.01", "0.08", "inf"):  # a release above the gate's threshold is no release
        with pytest.raises(ValueError, match="RELEASE"):
            parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:turn:0.0:0.07:{bad}")
    with pytest.raises(ValueError, match="RELEASE"):  # the usage names the field
        parse_submission(f"residual:kinematic3d:SAC:{model}:0.25:mul:0.2:0.07:0.03:extra")


def test_the_shipped_agent_loads_and_acts_on_the_current_observation_layout():
    """agents/entries.txt's residual agent: loaded as the leaderboard loads it, driven a few steps."""
    from zoe_env.leaderboard.submission import NormalizedModel, _load_policy, parse_submission

    specs = [
        line.strip()
        for line in (ROOT / "agents" / "entries.txt").read_text().splitlines()
        if line.strip().startswith("residual:")
    ]
    assert specs, "agents/entries.txt lists no residual agent"
    for spec in specs:
        local = spec.replace("agents/", str(ROOT / "agents") + "/", 1)
        parse_submission(local)  # the file exists, scale and mode parse
        policy = _load_policy(local)
        assert isinstance(policy.model, NormalizedModel)
        # trained on this contract: the env's observation plus the base action
        assert policy.model.observation_space.shape == (interface.OBS_SIZE + 4,)
        env = gym.make("ZoeRough-v0", sensor_noise=1.0)
        obs, _ = env.reset(seed=0)
        base = Kinematic3D(dt=0.05)  # the base alone, fed the same observations
        corrected = 0
        for k in range(200):
            start = np.array([k == 0])
            action, _ = policy.predict(obs, episode_start=start)
            assert action.shape == (4,) and np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1)
            base_action, _ = base.predict(obs, episode_start=start)
            corrected += not np.array_equal(action, base_action)
            obs, *_ = env.step(action)
        # on rough ground the correction is not zero (a terrain gate opens within a few seconds):
        # the agent acts, not only its base
        assert corrected > 20


def test_the_leaderboards_residual_policy_applies_the_specs_deadband():
    from zoe_env.leaderboard.submission import ResidualPolicy

    class Constant:
        observation_space = gym.spaces.Box(-np.inf, np.inf, (interface.OBS_SIZE + 4,))

        def __init__(self, value):
            self.value = value

        def predict(self, obs, deterministic=True):
            assert obs.shape == (interface.OBS_SIZE + 4,)  # the base action is appended
            return np.full(4, self.value, dtype=np.float32), None

    env = gym.make("ZoeRough-v0")
    obs, _ = env.reset(seed=1)
    base, _ = Kinematic3D().predict(obs, episode_start=np.array([True]))
    quiet = ResidualPolicy(Kinematic3D(), Constant(0.15), 0.25, "mul", 0.2)
    loud = ResidualPolicy(Kinematic3D(), Constant(0.6), 0.25, "mul", 0.2)
    start = np.array([True])
    assert quiet.predict(obs, episode_start=start)[0].tobytes() == base.tobytes()
    np.testing.assert_allclose(loud.predict(obs, episode_start=start)[0], base * (1 + 0.25 * 0.5), rtol=1e-6)


def _obs_with(axle_roll: float, pitch: float) -> np.ndarray:
    obs = np.zeros(interface.OBS_SIZE)
    obs[interface.field_slice("axle_roll")] = axle_roll
    obs[interface.field_slice("pitch")] = pitch
    return obs


def test_terrain_gate_averages_the_tilt_rate_and_opens_at_its_threshold():
    from zoe_env.wrappers import TerrainGate

    gate = TerrainGate(0.07, dt=0.05, time_constant=5.0)
    for _ in range(200):  # a rover standing still on a slope: no tilt rate, shut
        assert not gate.update(_obs_with(0.2, -0.1))
    assert gate.level == 0.0
    gate.reset()
    # the axle rocking by 0.002 rad a step and the pitch by 0.001: 0.06 rad/s, under the threshold
    levels = []
    for k in range(400):
        opened = gate.update(_obs_with(0.002 * (k % 2), 0.001 * (k % 2)))
        levels.append(gate.level)
        assert not opened
    alpha = 0.05 / 5.0
    np.testing.assert_allclose(levels[-1], 0.06 * (1 - (1 - alpha) ** 399), rtol=1e-9)
    gate.reset()  # twice that rate: the level passes 0.07 after 5 s x ln(0.12 / 0.05) = 4.4 s
    opened_at = next(k for k in range(400) if gate.update(_obs_with(0.004 * (k % 2), 0.002 * (k % 2))))
    assert opened_at == int(np.ceil(np.log(0.05 / 0.12) / np.log(1 - alpha)))  # the 88th rate
    level = gate.level  # observe(): no flag goes on with the episode, a true flag starts anew
    assert gate.observe(_obs_with(0.004, 0.002), None) and gate.level != level
    assert not gate.observe(_obs_with(0.0, 0.0), np.array([True])) and gate.level == 0.0
    assert TerrainGate(0.0, dt=0.05).update(_obs_with(0.0, 0.0))  # threshold 0: always open
    for kwargs, match in (
        ({"threshold": -0.1}, "threshold"),
        ({"threshold": float("nan")}, "threshold"),
        ({"threshold": 0.07, "time_constant": 0.0}, "time constant"),
        ({"threshold": 0.07, "dt": -1.0}, "dt"),
    ):
        with pytest.raises(ValueError, match=match):
            TerrainGate(**{"dt": 0.05, **kwargs})
    with pytest.raises(ValueError, match="one observation"):
        gate.update(np.zeros(5))


def _rocking(rate: float, k: int) -> np.ndarray:
    """The k-th observation of an axle rocking at ``rate`` rad/s (dt 0.05 s), the pitch still."""
    return _obs_with(rate * 0.05 * (k % 2), 0.0)


def test_a_gate_with_a_release_stays_open_until_the_level_falls_below_it():
    from zoe_env.wrappers import TerrainGate

    schmitt = TerrainGate(0.07, dt=0.05, release=0.035)
    plain = TerrainGate(0.07, dt=0.05)  # release = threshold: no hysteresis
    assert plain.release == 0.07
    k = 0
    for k in range(400):  # 0.12 rad/s: both open once the level reaches 0.07
        both = schmitt.update(_rocking(0.12, k)), plain.update(_rocking(0.12, k))
    assert both == (True, True) and schmitt.level == plain.level > 0.07
    states = []
    for j in range(k + 1, k + 1200):  # 0.05 rad/s, between the release and the threshold
        states.append((schmitt.update(_rocking(0.05, j)), plain.update(_rocking(0.05, j))))
    assert 0.035 < schmitt.level < 0.07
    assert all(s for s, _ in states)  # the release holds it open
    assert not states[-1][1] and any(p for _, p in states)  # the plain gate shut on the way down
    k = j
    for j in range(k + 1, k + 400):  # still ground: the level falls below the release, shut
        opened = schmitt.update(_rocking(0.0, j))
    assert not opened and schmitt.level < 0.035
    k = j
    for j in range(k + 1, k + 1200):  # back at 0.05: under the threshold, it stays shut
        assert not schmitt.update(_rocking(0.05, j))
    schmitt.reset()
    assert not schmitt.open and schmitt.level == 0.0
    for bad in (0.08, -0.01, float("nan")):
        with pytest.raises(ValueError, match="release"):
            TerrainGate(0.07, dt=0.05, release=bad)
    with pytest.raises(ValueError, match="release"):
        ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), mode="turn", gate=0.07, gate_release=0.1)


def test_turn_mode_is_one_value_on_the_turn_pattern_and_turns_zoe_clockwise():
    from zoe_env.wrappers import TURN_PATTERN, residual_action

    base = np.array([0.4, 0.4, 0.4, 0.4], dtype=np.float32)
    out = residual_action(base, np.array([0.5], dtype=np.float32), 0.2, "turn")
    np.testing.assert_allclose(out, base * (1 + 0.2 * 0.5 * np.array(TURN_PATTERN)), rtol=1e-6)
    assert residual_action(base, np.zeros(1), 0.2, "turn").tobytes() == base.tobytes()
    with pytest.raises(ValueError, match="one value"):
        residual_action(base, np.ones(4), 0.2, "turn")
    for mode in ("add", "mul"):  # a turn model scored in another mode: an error, not a broadcast
        with pytest.raises(ValueError, match="of four values"):
            residual_action(base, np.ones(1), 0.2, mode)
    wrapped = ResidualAction(
        gym.make("ZoeFlat-v0"), Kinematic3D(), scale=0.25, mode="turn", correction_cost=2.0
    )
    assert wrapped.action_space.shape == (1,)
    wrapped.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        wrapped.step(np.zeros(4, dtype=np.float32))
    for _ in range(100):  # 5 s of a positive turn on flat ground: Zoë yaws clockwise (right)
        obs, _, _, _, info = wrapped.step(np.ones(1, dtype=np.float32))
    assert info["reward_correction"] == pytest.approx(-2.0 * 4 * 0.25**2)  # charged on each wheel
    assert interface.read_observation(obs[: interface.OBS_SIZE])["yaw"] < -0.05


def test_a_shut_gate_drives_the_paper_ramp_as_the_base_bitwise_whatever_the_agent():
    """Over the paper's ramp on flat ground the shipped agent's gate (0.07 rad/s) never opens."""
    plain = gym.make("ZoeRamp-v0", terrain="ramp_left")
    wrapped = ResidualAction(
        gym.make("ZoeRamp-v0", terrain="ramp_left"),
        Kinematic3D(),
        scale=0.25,
        mode="turn",
        gate=0.07,
        gate_release=0.035,
        correction_cost=1.0,
    )
    base = Kinematic3D()
    obs, _ = plain.reset(seed=100000)
    wrapped.reset(seed=100000)
    rng = np.random.default_rng(1)
    done, k, peak = False, 0, 0.0
    while not done:
        action, _ = base.predict(obs, episode_start=np.array([k == 0]))
        obs, r1, t1, u1, _ = plain.step(action)
        wobs, r2, t2, u2, info = wrapped.step(rng.uniform(-1, 1, 1).astype(np.float32))
        assert obs.tobytes() == wobs[:-4].tobytes() and (r1, t1, u1) == (r2, t2, u2)
        assert not info["gate_open"] and info["reward_correction"] == 0.0
        peak = max(peak, info["gate_level"])
        done, k = t1 or u1, k + 1
    assert k > 1000 and peak > 0.03  # the whole ramp was driven, and the ramp did tilt the rover


class _ConstantModel:
    """An SB3-like model that always answers ``value``."""

    def __init__(self, value: np.ndarray, width: int) -> None:
        self.value = value
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (width,))

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.value.copy(), None


@pytest.mark.parametrize("release", [None, 0.035])
def test_the_leaderboard_residual_gates_as_training_did_on_rough_terrain(release):
    """ResidualPolicy (the leaderboard's) and ResidualAction (training's) drive the same trajectory."""
    from zoe_env.leaderboard.submission import ResidualPolicy

    u = np.array([0.8], dtype=np.float32)
    model = _ConstantModel(u, interface.OBS_SIZE + 4)
    policy = ResidualPolicy(Kinematic3D(), model, 0.25, "turn", gate=0.07, release=release)
    env = gym.make("ZoeRough-v0")
    wrapped = ResidualAction(
        gym.make("ZoeRough-v0"), Kinematic3D(), scale=0.25, mode="turn", gate=0.07, gate_release=release
    )
    plain = gym.make("ZoeRough-v0")
    base = Kinematic3D()
    obs, _ = env.reset(seed=5)
    wrapped.reset(seed=5)
    pobs, _ = plain.reset(seed=5)
    opened = []
    for k in range(300):
        start = np.array([k == 0])
        # after the first step, no flag: the episode goes on (as the controllers read None)
        action, _ = policy.predict(obs, episode_start=start if k == 0 else None)
        obs, *_ = env.step(action)
        wobs, *_, info = wrapped.step(u)
        assert obs.tobytes() == wobs[:-4].tobytes()
        opened.append(info["gate_open"])
        base_action, _ = base.predict(pobs, episode_start=start)
        pobs, *_ = plain.step(base_action)
    # shut at the start (its level starts at 0), then open on the rough ground
    assert not opened[0] and sum(opened) > 100
    assert obs.tobytes() != pobs.tobytes()  # the open gate let the correction act


def test_correction_rate_cost_charges_the_change_of_the_correction_from_the_last_step():
    wrapped = ResidualAction(
        gym.make("ZoeFlat-v0"), Kinematic3D(), scale=0.25, mode="turn", correction_rate_cost=2.0
    )
    wrapped.reset(seed=0)
    turn = np.array([1.0, -1.0, -1.0, 1.0])
    last = np.zeros(4)
    for u in (0.5, 0.5, -1.0, 0.0):
        _, _, _, _, info = wrapped.step(np.array([u], dtype=np.float32))
        now = 0.25 * u * turn
        assert info["reward_correction_rate"] == pytest.approx(-2.0 * float(np.sum((now - last) ** 2)))
        last = now
    wrapped.reset(seed=0)  # a new episode starts from no correction
    _, _, _, _, info = wrapped.step(np.array([0.5], dtype=np.float32))
    assert info["reward_correction_rate"] == pytest.approx(-2.0 * 4 * 0.125**2)
    with pytest.raises(ValueError, match="correction_rate_cost"):
        ResidualAction(gym.make("ZoeFlat-v0"), Kinematic3D(), correction_rate_cost=float("nan"))


def test_the_gated_heading_loop_reference_holds_the_heading_on_rough_ground_and_is_the_base_elsewhere():
    """agents/heading_loop.py: the base bitwise on flat ground, a lower heading error on rough ground."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("heading_loop", ROOT / "agents" / "heading_loop.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    env = gym.make("ZoeFlat-v0")
    loop, base = module.make_policy(None, None), Kinematic3D()
    obs, _ = env.reset(seed=0)
    for k in range(100):
        start = np.array([k == 0])
        action, _ = loop.predict(obs, episode_start=start)
        assert action.tobytes() == base.predict(obs, episode_start=start)[0].tobytes()
        obs, *_ = env.step(action)
    drift = {}
    for name, policy in (("loop", module.make_policy(None, None)), ("base", Kinematic3D())):
        env = gym.make("ZoeRough-v0")
        obs, _ = env.reset(seed=100005)
        errors, done, k = [], False, 0
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            obs, _, terminated, truncated, info = env.step(action)
            errors.append(info["heading_error"])
            done, k = terminated or truncated, k + 1
        drift[name] = abs(float(np.mean(errors[-200:])))  # the last 10 s, the terrain's swings averaged
    # the loop takes out the slow drift, not the terrain's swings (their RMS is about the same):
    # here 0.04 deg against the base's 0.66 (seeds 100003 and 100004: 0.36 vs 0.60, 0.15 vs 0.52)
    assert drift["loop"] < 0.5 * drift["base"]
