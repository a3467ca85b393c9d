"""The Gymnasium envs: API conformance, determinism, resets, bad input, physics errors, rendering."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import zoe_env
from zoe_env import interface
from zoe_env.controllers import Kinematic2D
from zoe_env.env import TERRAIN_PRESETS, ZoeEnv

sys.path.insert(0, str(Path(__file__).parent))
from _rollout import rollout_digest

# Warnings that the checkers may raise and that we accept (none so far).
WARNING_ALLOW_LIST: tuple[str, ...] = ()


def _checked(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in WARNING_ALLOW_LIST)]
    assert unexpected == []


@pytest.mark.parametrize("env_id", sorted(zoe_env.ENV_IDS))
def test_check_env_on_every_id(env_id):
    env = gym.make(env_id)
    assert env.spec.id == env_id
    _checked(env.unwrapped)
    env.close()
    env.close()  # closing twice is fine


@pytest.mark.parametrize("preset", sorted(TERRAIN_PRESETS))
def test_check_env_on_every_terrain_preset(preset):
    _checked(ZoeEnv(terrain=preset))


def test_mujoco_env_conventions():
    env = gym.make("ZoeRough-v0").unwrapped
    assert env.frame_skip == 25 and env.dt == pytest.approx(0.05)
    assert env.model.opt.timestep == 0.002 and env.data.time == 0.0
    assert env.observation_space.shape == (interface.OBS_SIZE,)
    assert env.action_space.shape == (4,)
    fast = ZoeEnv(terrain="flat", control_rate=50.0)
    assert fast.frame_skip == 10 and fast.dt == pytest.approx(0.02)


def test_two_envs_same_seed_are_bitwise_equal():
    a = rollout_digest("ZoeRough-v0", 3, 1000)
    b = rollout_digest("ZoeRough-v0", 3, 1000)
    assert a == b
    assert rollout_digest("ZoeRough-v0", 4, 50) != rollout_digest("ZoeRough-v0", 3, 50)


def test_spawned_process_gives_the_same_bits():
    here = rollout_digest("ZoeRough-v0", 3, 1000)
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
        "from _rollout import rollout_digest; print(rollout_digest('ZoeRough-v0', 3, 1000))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == here


def test_reset_after_an_episode_equals_a_fresh_reset():
    used = ZoeEnv(terrain="rough", episode_length=1.5)
    policy = Kinematic2D.for_env(used)
    obs, _ = used.reset(seed=11)
    done, first = False, True
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([first]))
        first = False
        obs, _, terminated, truncated, _ = used.step(action)
        done = terminated or truncated
    assert truncated and not terminated
    obs_used, _info_used = used.reset(seed=5)
    fresh = ZoeEnv(terrain="rough", episode_length=1.5)
    obs_fresh, _info_fresh = fresh.reset(seed=5)
    assert obs_used.tobytes() == obs_fresh.tobytes()
    for name in ("qpos", "qvel", "qacc_warmstart", "act", "ctrl"):
        assert getattr(used.data, name).tobytes() == getattr(fresh.data, name).tobytes(), name
    assert used.model.hfield_data.tobytes() == fresh.model.hfield_data.tobytes()
    rng = np.random.default_rng(0)
    for _ in range(40):
        act = rng.uniform(-1, 1, 4).astype(np.float32)
        a, b = used.step(act), fresh.step(act)
        assert a[0].tobytes() == b[0].tobytes() and a[1:4] == b[1:4]


def test_reward_terms_sum_to_the_reward():
    env = gym.make("ZoeRough-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(30):
        _, reward, _, _, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        terms = [v for k, v in info.items() if k.startswith("reward_")]
        assert len(terms) == 5
        assert reward == pytest.approx(sum(terms), abs=1e-12)


def test_bad_actions():
    env = gym.make("ZoeFlat-v0").unwrapped
    env.reset(seed=0)
    for bad in (np.zeros(3), np.zeros((2, 2)), np.zeros(5), "go"):
        with pytest.raises(ValueError, match=r"shape \(4,\)"):
            env.step(bad)
    for bad in (np.array([np.nan, 0, 0, 0]), np.array([0, np.inf, 0, 0])):
        with pytest.raises(ValueError, match="finite"):
            env.step(bad)


def test_out_of_range_actions_are_clipped_before_the_reward():
    a, b = ZoeEnv(terrain="flat"), ZoeEnv(terrain="flat")
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(5):
        ra = a.step(np.full(4, 7.0, dtype=np.float32))
        rb = b.step(np.full(4, 1.0, dtype=np.float32))
        assert ra[0].tobytes() == rb[0].tobytes() and ra[1] == rb[1]
        assert ra[4]["action_clipped"] and not rb[4]["action_clipped"]
        assert math.isfinite(ra[1])


def test_invalid_actions_can_be_rejected_and_reported():
    env = ZoeEnv(terrain="flat", reject_invalid_actions=True)
    env.reset(seed=0)
    env.step(np.full(4, 0.3, dtype=np.float32))
    ctrl = env.data.ctrl.copy()
    _, reward, _, _, info = env.step(np.array([np.nan, 0, 0, 0], dtype=np.float32))
    assert "finite" in info["action_rejected"] and math.isfinite(reward)
    np.testing.assert_array_equal(env.data.ctrl, ctrl)  # the last valid command is held
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))  # a wrong shape is a programming error: it always raises


def test_physics_error_truncates_instead_of_teleporting():
    env = gym.make("ZoeRough-v0").unwrapped
    obs, _ = env.reset(seed=0)
    env.data.qvel[0] = np.nan  # what a diverging simulation would produce
    obs2, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert truncated and not terminated
    assert "BADQVEL" in info["physics_error"]
    assert obs2.tobytes() == obs.tobytes() and reward == 0.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32))
    obs3, _ = env.reset(seed=0)
    assert obs3.tobytes() == obs.tobytes()


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        ZoeEnv(terrain="flat").step(np.zeros(4, dtype=np.float32))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"terrain": "moon"}, "terrain"),
        ({"speed": math.nan}, "speed"),
        ({"speed": 5.0}, "speed"),
        ({"turn_radius": 0.0}, "turn_radius"),
        ({"turn_radius": 0.5}, "turn_radius"),
        ({"episode_length": -1.0}, "episode_length"),
        ({"control_rate": 0.0}, "control_rate"),
        ({"latency_steps": 1.5}, "latency_steps"),
        ({"friction_range": (1.2, 0.8)}, "friction_range"),
        ({"speed_range": (0.2, 3.0)}, "speed_range"),
        ({"speed_range": (0.0, 0.5)}, "speed_range"),
        ({"curvature_range": (-0.1, 5.0)}, "curvature_range"),
        ({"curvature_range": (0.1, -0.1)}, "curvature_range"),
        ({"sensor_noise": -1.0}, "sensor_noise"),
        ({"render_mode": "window"}, "render_mode"),
    ],
)
def test_bad_kwargs_raise_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ZoeEnv(**kwargs)


def test_observation_reads_back_by_name():
    env = gym.make("ZoeRough-v0", turn_radius=5.0).unwrapped
    obs, _ = env.reset(seed=0)
    fields = interface.read_observation(obs)
    assert fields["command_speed"] == 0.5
    assert fields["command_curvature"] == pytest.approx(0.2)
    assert fields["steer"].shape == (2,) and fields["wheel_rates"].shape == (4,)
    assert abs(fields["roll"]) < 0.01 and abs(fields["pitch"]) < 0.01  # flat start pad


def test_truth_stays_out_of_the_observation_and_is_opt_in():
    env = gym.make("ZoeRough-v0", info_truth=True).unwrapped
    _, info = env.reset(seed=0)
    names = {f.name for f in interface.OBS_FIELDS}
    for key in ("wheel_slip", "terrain_under_wheels", "contact_normal_force", "position"):
        assert key in info and key not in names
    _, lean = gym.make("ZoeRough-v0").reset(seed=0)  # the default info: no privileged truth
    assert "wheel_slip" not in lean and "position" not in lean and "heading_error" in lean


def test_noise_latency_and_randomisation_are_seeded():
    kwargs = {"sensor_noise": 1.0, "latency_steps": 2, "friction_range": (0.8, 1.2), "mass_range": (0.9, 1.1)}
    a = rollout_digest("ZoeRough-v0", 2, 60, **kwargs)
    assert a == rollout_digest("ZoeRough-v0", 2, 60, **kwargs)
    assert a != rollout_digest("ZoeRough-v0", 2, 60)


def test_command_ranges_draw_a_command_per_reset_without_changing_the_terrain():
    plain = ZoeEnv(terrain="rough_arc")
    varied = ZoeEnv(terrain="rough_arc", speed_range=(0.15, 1.0), curvature_range=(-0.1, 0.1))
    commands = set()
    for seed in range(4):
        plain.reset(seed=seed)
        obs, _ = varied.reset(seed=seed)
        fields = interface.read_observation(obs)
        speed, curvature = float(fields["command_speed"]), float(fields["command_curvature"])
        assert 0.15 <= speed <= 1.0 and -0.1 <= curvature <= 0.1
        assert varied.speed == speed and varied.max_time == pytest.approx(2 * 20.0 / speed + 10.0)
        commands.add((speed, curvature))
        # the command draws come after the terrain's: a seed's terrain is the same either way
        assert np.array_equal(plain.model.hfield_data, varied.model.hfield_data)
        # the path turns with the drawn curvature
        assert varied._path.curvature == pytest.approx(curvature)
    assert len(commands) == 4
    again = ZoeEnv(terrain="rough_arc", speed_range=(0.15, 1.0), curvature_range=(-0.1, 0.1))
    first = interface.read_observation(again.reset(seed=3)[0])
    assert float(first["command_speed"]) == speed and float(first["command_curvature"]) == curvature


def _same(a, b) -> bool:
    """Bitwise equality of two info dicts' values (arrays, floats, flags)."""
    return a.keys() == b.keys() and all(np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes() for k in a)


def test_a_reset_reuses_an_earlier_settle_bit_for_bit():
    """The settled start state is kept; a later reset on the same pad copies it instead of
    stepping 0.5 s of physics, and the episode is bit for bit the one a fresh settle gives."""
    cached, fresh = ZoeEnv(terrain="rough", info_truth=True), ZoeEnv(terrain="rough", info_truth=True)
    actions = np.random.default_rng(7).uniform(-0.2, 0.6, size=(40, 4)).astype(np.float32)
    for seed in (0, 1, 2):
        fresh.sim.clear_settle_cache()  # every reset of this one settles anew
        a, info_a = cached.reset(seed=seed)
        b, info_b = fresh.reset(seed=seed)
        assert a.tobytes() == b.tobytes() and _same(info_a, info_b)
        for action in actions:
            a, ra, ta, ua, info_a = cached.step(action)
            b, rb, tb, ub, info_b = fresh.step(action)
            assert a.tobytes() == b.tobytes() and (ra, ta, ua) == (rb, tb, ub) and _same(info_a, info_b)
    assert cached.sim.settle_cache_hits == 2 and fresh.sim.settle_cache_hits == 0
    # another friction is another settle: never served from the cache
    varied = ZoeEnv(terrain="rough", friction_range=(0.7, 1.3))
    for seed in (0, 1, 2):
        varied.reset(seed=seed)
    assert varied.sim.settle_cache_hits == 0


def test_info_truth_adds_the_truth_and_changes_nothing_else():
    full, slim = ZoeEnv(terrain="rough", info_truth=True), ZoeEnv(terrain="rough")
    a, info_a = full.reset(seed=4)
    b, info_b = slim.reset(seed=4)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(30, 4)).astype(np.float32)
    for action in actions:
        a, ra, *_, info_a = full.step(action)
        b, rb, *_, info_b = slim.step(action)
        assert a.tobytes() == b.tobytes() and ra == rb
    assert "wheel_slip" in info_a and "contact_normal_force" in info_a
    assert set(info_b) == set(info_a) - {
        "position", "yaw", "wheel_slip", "slip_valid", "terrain_under_wheels", "wheel_centres",
        "wheel_power", "contact_normal_force", "body_contact",
    }  # fmt: skip
    assert info_b["heading_error"] == info_a["heading_error"] and "reward_heading" in info_b


def test_latency_delays_the_observation():
    plain, late = ZoeEnv(terrain="flat"), ZoeEnv(terrain="flat", latency_steps=3)
    plain.reset(seed=0)
    late.reset(seed=0)
    history = []
    for k in range(8):
        act = np.full(4, 0.1 * (k % 3), dtype=np.float32)
        history.append(plain.step(act)[0])
        delayed = late.step(act)[0]
        if k >= 3:
            assert delayed.tobytes() == history[k - 3].tobytes()


def test_rgb_array_rendering_follows_the_terrain():
    env = ZoeEnv(terrain="rough", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # not a blank image
    env.reset(seed=1)  # new heights are uploaded to the renderer
    assert np.abs(env.render().astype(int) - frame).mean() > 0.1
    env.close()
    env.close()


def test_reward_weights_from_a_dict():
    env = ZoeEnv(terrain="flat", reward_weights={"heading": 20.0})
    assert env.reward_weights.heading == 20.0 and env.reward_weights.progress == 10.0
    with pytest.raises(ValueError, match="reward_weights"):
        ZoeEnv(terrain="flat", reward_weights={"speed": 1.0})
