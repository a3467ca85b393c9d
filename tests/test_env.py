"""The Gymnasium envs: API conformance, determinism, resets, endings, bad input, physics errors, rendering."""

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
from zoe_env import interface, terrain
from zoe_env.config import PRESETS
from zoe_env.controllers import Kinematic2D, Kinematic3D
from zoe_env.env import TERRAIN_PRESETS, ZoeEnv

sys.path.insert(0, str(Path(__file__).parent))
from _rollout import lockstep, rollout_digest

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
    assert env.spec.id == env_id and env_id.endswith("-v1")
    _checked(env.unwrapped)
    env.close()
    env.close()  # closing twice is fine


@pytest.mark.parametrize("preset", sorted(TERRAIN_PRESETS))
def test_check_env_on_every_terrain_preset(preset):
    _checked(ZoeEnv(terrain=preset))


@pytest.mark.parametrize("track", interface.TRACKS)
@pytest.mark.parametrize("sensing", ["ideal", "rover"])
def test_check_env_on_both_tracks_and_profiles(track, sensing):
    env = gym.make("ZoeRough-v1", track=track, sensing=sensing).unwrapped
    assert env.observation_space.shape == (interface.obs_size(track),)
    _checked(env)


def test_the_v0_ids_are_retired():
    assert not any(env_id.endswith("-v0") for env_id in zoe_env.ENV_IDS)
    with pytest.raises(gym.error.Error):
        gym.make("ZoeRough-v0")


def test_mujoco_env_conventions():
    env = gym.make("ZoeRough-v1").unwrapped
    assert env.frame_skip == 25 and env.dt == pytest.approx(0.05)
    assert env.model.opt.timestep == 0.002 and env.data.time == 0.0
    assert env.observation_space.shape == (interface.OBS_SIZE,)
    assert env.action_space.shape == (4,)
    fast = ZoeEnv(terrain="flat", episode={"control_rate": 50.0})
    assert fast.frame_skip == 10 and fast.dt == pytest.approx(0.02)


def test_the_ids_run_their_presets():
    ramp = gym.make("ZoeRamp-v1").unwrapped
    assert ramp.command.speed == 0.15 and ramp.config.episode.length == 9.0
    assert isinstance(ramp.terrain_config, terrain.RampConfig) and ramp.terrain_config.side == "left"
    # a dict merges over the id's preset; another field keeps the preset's value
    arc = gym.make("ZoeRamp-v1", command={"turn_radius": 20.0}).unwrapped
    assert arc.command.speed == 0.15 and arc.command.turn_radius == 20.0
    assert set(PRESETS) == {"rough", "ramp", "flat", "step", "cross_slope"}


def test_two_envs_same_seed_are_bitwise_equal():
    a = rollout_digest("ZoeRough-v1", 3, 1000)
    b = rollout_digest("ZoeRough-v1", 3, 1000)
    assert a == b
    assert rollout_digest("ZoeRough-v1", 4, 50) != rollout_digest("ZoeRough-v1", 3, 50)


def test_spawned_process_gives_the_same_bits():
    here = rollout_digest("ZoeRough-v1", 3, 1000)
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
        "from _rollout import rollout_digest; print(rollout_digest('ZoeRough-v1', 3, 1000))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == here


def test_reset_after_an_episode_equals_a_fresh_reset():
    used = ZoeEnv(terrain="rough", episode={"length": 1.5})
    policy = Kinematic2D.for_env(used)
    obs, _ = used.reset(seed=11)
    done, first = False, True
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([first]))
        first = False
        obs, _, terminated, truncated, info = used.step(action)
        done = terminated or truncated
    assert truncated and not terminated and info["failure"] is None and info["metrics"]["completed"]
    obs_used, _info_used = used.reset(seed=5)
    fresh = ZoeEnv(terrain="rough", episode={"length": 1.5})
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


def test_each_reward_term_is_its_weight_times_its_error_and_they_sum_to_the_reward():
    weights = {"progress": 7.0, "heading": 3.0, "cross_track": 2.0, "action_rate": 0.25, "fall": 5.0}
    env = gym.make("ZoeRough-v1", episode={"reward": weights}).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    last, progress = np.zeros(4), 0.0
    for _ in range(30):
        action = rng.uniform(-1, 1, 4).astype(np.float32)
        _, reward, terminated, _, info = env.step(action)
        assert info["reward_progress"] == pytest.approx(7.0 * (info["progress"] - progress), abs=1e-12)
        assert info["reward_heading"] == pytest.approx(-3.0 * abs(info["heading_error"]), abs=1e-12)
        assert info["reward_cross_track"] == pytest.approx(-2.0 * abs(info["cross_track_error"]), abs=1e-12)
        change = float(np.sum((action.astype(float) - last) ** 2))
        assert info["reward_action_rate"] == pytest.approx(-0.25 * change, rel=1e-6)
        assert info["reward_fall"] == (-5.0 if terminated else 0.0)
        assert info["reward_action_rate"] < 0 and info["reward_heading"] < 0  # each term checked, not zero
        terms = [v for k, v in info.items() if k.startswith("reward_")]
        assert len(terms) == 5 and reward == pytest.approx(sum(terms), abs=1e-12)
        last, progress = action.astype(float), info["progress"]
    from zoe_env.task import RewardWeights, reward_terms

    fell = reward_terms(RewardWeights(fall=5.0), 0.0, 0.0, 0.0, 0.0, fell=True)
    assert fell["reward_fall"] == -5.0 and sum(fell.values()) == -5.0  # the ending's term, once


def test_bad_actions():
    env = gym.make("ZoeFlat-v1").unwrapped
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


def test_the_task_gets_the_policys_clipped_action_and_the_backend_its_rates():
    from zoe_env.geometry import ZOE

    env = ZoeEnv(terrain="flat")
    env.reset(seed=0)
    action = [0.1, -0.3, 0.7, 5.0]
    env.step(np.array(action))
    assert env._last_action == [0.1, -0.3, 0.7, 1.0]  # the task's action: the policy's, clipped
    np.testing.assert_array_equal(env.data.ctrl, np.array([0.1, -0.3, 0.7, 1.0]) * ZOE.wheel_rate_limit)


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
    env = gym.make("ZoeRough-v1").unwrapped
    obs, _ = env.reset(seed=0)
    env.data.qvel[0] = np.nan  # what a diverging simulation would produce
    obs2, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert truncated and not terminated
    assert info["failure"] == "physics_error" and "BADQVEL" in info["physics_error"]
    assert info["metrics"]["failure"] == "physics_error" and not info["metrics"]["completed"]
    assert obs2.tobytes() == obs.tobytes() and reward == 0.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, dtype=np.float32))
    obs3, _ = env.reset(seed=0)
    assert obs3.tobytes() == obs.tobytes()


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        ZoeEnv(terrain="flat").step(np.zeros(4, dtype=np.float32))


def test_a_rover_commanded_zero_rates_ends_stuck_within_fifteen_seconds():
    env = gym.make("ZoeFlat-v1").unwrapped
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and info["failure"] == "stuck"
    assert info["time"] <= 15.0 + env.dt + 1e-9 and steps == round(15.0 / env.dt)
    assert info["metrics"]["failure"] == "stuck" and not info["metrics"]["completed"]
    # well before the 90 s time limit of a 20 m path at 0.5 m/s
    assert env.task.max_time == pytest.approx(2 * 20.0 / 0.5 + 10.0)


def test_a_short_time_limit_ends_as_timeout_and_a_steep_slope_as_rollover():
    env = ZoeEnv(terrain="flat", episode={"max_time": 1.0})
    env.reset(seed=0)
    info: dict = {}
    for _ in range(40):
        *_, terminated, truncated, info = env.step(np.full(4, 0.5, dtype=np.float32))
        if terminated or truncated:
            break
    assert truncated and info["failure"] == "timeout" and info["time"] == pytest.approx(1.0)
    steep = ZoeEnv(
        terrain=terrain.CrossSlopeConfig(angle_deg=40.0, width=6.0, min_height=-2.6, max_height=2.6)
    )
    steep.reset(seed=0)
    for _ in range(600):
        *_, terminated, truncated, info = steep.step(np.full(4, 0.6, dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and info["failure"] in ("rollover", "left_map")


def test_every_step_names_its_ending_or_none():
    env = gym.make("ZoeRough-v1").unwrapped
    env.reset(seed=1)
    for _ in range(50):
        _, _, terminated, truncated, info = env.step(np.full(4, 0.4, dtype=np.float32))
        assert "failure" in info and (info["failure"] is None) == (not terminated and not truncated)
        assert ("metrics" in info) == (terminated or truncated)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"terrain": "moon"}, "terrain"),
        ({"command": {"speed": math.nan}}, "command.speed"),
        ({"command": {"speed": 5.0}}, "command.speed"),
        ({"command": {"turn_radius": 0.0}}, "command.turn_radius"),
        ({"command": {"turn_radius": 0.5}}, "command.turn_radius"),
        ({"command": {"sped": 0.5}}, "unknown field"),
        ({"episode": {"length": -1.0}}, "episode.length"),
        ({"episode": {"control_rate": 0.0}}, "episode.control_rate"),
        ({"episode": {"reward": {"speed": 1.0}}}, "episode.reward"),
        ({"randomisation": {"latency_steps": 1.5}}, "latency_steps"),
        ({"randomisation": {"friction_range": (1.2, 0.8)}}, "friction_range"),
        ({"command": {"speed_range": (0.2, 3.0)}}, "speed_range"),
        ({"command": {"speed_range": (0.0, 0.5)}}, "speed_range"),
        ({"command": {"curvature_range": (-0.1, 5.0)}}, "curvature_range"),
        ({"command": {"curvature_range": (0.1, -0.1)}}, "curvature_range"),
        ({"sensing": "perfect"}, "profile"),
        ({"sensing": {"gyro_bias": -1.0}}, "sensing.gyro_bias"),
        ({"sensing": {"dh_robot": "sonar"}}, "sensing.dh_robot"),
        ({"track": "racing"}, "track"),
        ({"render_mode": "window"}, "render_mode"),
        ({"width": 0}, "width"),
        ({"height": 100_000}, "height"),
        ({"preset": "moon"}, "preset"),
    ],
)
def test_bad_kwargs_raise_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ZoeEnv(**kwargs)


def test_configs_come_as_dataclasses_dicts_or_profile_names():
    from zoe_env.config import CommandConfig, EpisodeConfig
    from zoe_env.sensors import PROFILES

    a = ZoeEnv(command=CommandConfig(speed=0.3), episode=EpisodeConfig(length=5.0), sensing="ideal")
    b = ZoeEnv(command={"speed": 0.3}, episode={"length": 5.0}, sensing={"profile": "ideal"})
    assert a.config == b.config and a.config.sensing == PROFILES["ideal"]
    c = gym.make("ZoeRough-v1", sensing={"profile": "rover", "steer_offset": 0.0}).unwrapped
    assert c.config.sensing.steer_offset == 0.0 and c.config.sensing.gyro_bias == PROFILES["rover"].gyro_bias
    assert gym.make("ZoeRough-v1").unwrapped.config.sensing == PROFILES["rover"]  # the v1 default


def test_observation_reads_back_by_name_on_either_track():
    for track in interface.TRACKS:
        env = gym.make("ZoeRough-v1", command={"turn_radius": 5.0}, track=track).unwrapped
        obs, _ = env.reset(seed=0)
        fields = interface.read_observation(obs, track)
        assert set(fields) == {f.name for f in interface.OBS_FIELDS if track in f.tracks}
        assert fields["command_speed"] == 0.5
        assert fields["command_curvature"] == pytest.approx(0.2)
        assert fields["steer"].shape == (2,) and fields["wheel_rates"].shape == (4,)
        assert abs(fields["roll"]) < 0.01 and abs(fields["pitch"]) < 0.01  # flat start pad
    hidden = {"yaw", "yaw_rate", "heading_error", "cross_track_error"}
    assert hidden.isdisjoint(interface.read_observation(np.zeros(interface.obs_size("feedforward"))))


def test_the_feedforward_track_is_the_path_following_one_less_its_heading_fields():
    """Both tracks of one seed drive the same episode: a feedforward observation is the matching
    fields of the path-following one, bit for bit."""
    ff = gym.make("ZoeRough-v1", track="feedforward").unwrapped
    pf = gym.make("ZoeRough-v1", track="path_following").unwrapped
    a, _ = ff.reset(seed=2)
    b, _ = pf.reset(seed=2)
    actions = np.random.default_rng(0).uniform(0.0, 0.8, size=(60, 4)).astype(np.float32)
    for action in (None, *actions):
        if action is not None:
            a, ra, *_ = ff.step(action)
            b, rb, *_ = pf.step(action)
            assert ra == rb
        fa, fb = interface.read_observation(a, "feedforward"), interface.read_observation(b, "path_following")
        for name, value in fa.items():
            assert np.asarray(value).tobytes() == np.asarray(fb[name]).tobytes(), name


def test_the_controllers_act_the_same_on_either_track():
    ff = gym.make("ZoeRough-v1", track="feedforward").unwrapped
    pf = gym.make("ZoeRough-v1", track="path_following").unwrapped
    for cls in (Kinematic2D, Kinematic3D):
        _, steps = lockstep((ff, pf), (cls.for_env(ff), cls.for_env(pf)), 3, 80, same_obs=False)
        assert steps == 80


def test_truth_stays_out_of_the_observation_and_is_opt_in():
    env = gym.make("ZoeRough-v1", info_truth=True).unwrapped
    _, info = env.reset(seed=0)
    names = {f.name for f in interface.OBS_FIELDS}
    for key in ("wheel_slip", "terrain_under_wheels", "contact_normal_force", "position", "estimate"):
        assert key in info and key not in names
    assert set(info["estimate"]["error"]) >= {"x", "y", "yaw", "dh_robot", "steer", "axle_roll"}
    _, lean = gym.make("ZoeRough-v1").reset(seed=0)  # the default info: no privileged truth
    assert "wheel_slip" not in lean and "position" not in lean and "heading_error" in lean


def test_one_seed_gives_the_same_terrain_under_every_profile_track_and_command():
    envs = [
        ZoeEnv("rough"),
        ZoeEnv("rough", sensing="ideal"),
        ZoeEnv("rough", track="feedforward"),
        ZoeEnv("rough", command={"speed_range": (0.3, 0.9)}),
        ZoeEnv("rough", randomisation={"friction_range": (0.7, 1.3), "latency_steps": (0, 2)}),
    ]
    for seed in (0, 7):
        fields = []
        for env in envs:
            env.reset(seed=seed)
            fields.append(env.model.hfield_data.tobytes())
        assert len(set(fields)) == 1
    other = ZoeEnv("rough")
    other.reset(seed=1)
    assert other.model.hfield_data.tobytes() != fields[0]


def test_a_reference_run_keeps_the_seeds_sensing_draws_and_removes_the_terrain():
    env = ZoeEnv("rough", info_truth=True)
    obs, _ = env.reset(seed=4)
    rough_offsets = env.backend.sensors._steer_offset
    assert np.ptp(env.model.hfield_data) > 0.0
    ref, _ = env.reset(seed=4, options={"reference": True})
    from zoe_env.sim import REFERENCE_GROUND

    assert env.backend.sensors._steer_offset == rough_offsets  # the same sensing draws
    assert np.ptp(env.model.hfield_data) == 0.0 and env.sim.terrain_config == REFERENCE_GROUND  # flat ground
    # on the start pad nothing differs yet but the settle on another grid's cells
    np.testing.assert_allclose(obs, ref, atol=1e-3)  # rad, rad/s: residual motion of the settle
    again, _ = env.reset(seed=4)  # back on the terrain, bit for bit the first run's start
    assert again.tobytes() == obs.tobytes() and np.ptp(env.model.hfield_data) > 0.0
    with pytest.raises(ValueError, match="reset options"):
        env.reset(seed=4, options={"referenze": True})


def test_noise_latency_and_randomisation_are_seeded():
    kwargs = {
        "randomisation": {
            "latency_steps": (1, 2),
            "friction_range": (0.8, 1.2),
            "mass_range": (0.9, 1.1),
            "sensor_noise_scale": (0.5, 2.0),
        }
    }
    a = rollout_digest("ZoeRough-v1", 2, 60, **kwargs)
    assert a == rollout_digest("ZoeRough-v1", 2, 60, **kwargs)
    assert a != rollout_digest("ZoeRough-v1", 2, 60)


def test_command_ranges_draw_a_command_per_reset_without_changing_the_terrain():
    plain = ZoeEnv(terrain="rough_arc")
    varied = ZoeEnv(
        terrain="rough_arc",
        command={"speed_range": (0.15, 1.0), "curvature_range": (0.05, 0.1), "both_ways": True},
    )
    commands, signs = set(), set()
    for seed in range(6):
        plain.reset(seed=seed)
        obs, _ = varied.reset(seed=seed)
        fields = interface.read_observation(obs)
        speed, curvature = float(fields["command_speed"]), float(fields["command_curvature"])
        assert 0.15 <= speed <= 1.0 and 0.05 <= abs(curvature) <= 0.1
        assert varied.speed == speed and varied.task.max_time == pytest.approx(2 * 20.0 / speed + 10.0)
        commands.add((speed, curvature))
        signs.add(math.copysign(1.0, curvature))
        assert np.array_equal(plain.model.hfield_data, varied.model.hfield_data)  # the same terrain
        assert varied.task.curvature == pytest.approx(curvature)  # the path turns with the draw
    assert len(commands) == 6 and signs == {-1.0, 1.0}
    again = ZoeEnv(
        terrain="rough_arc",
        command={"speed_range": (0.15, 1.0), "curvature_range": (0.05, 0.1), "both_ways": True},
    )
    first = interface.read_observation(again.reset(seed=5)[0])
    assert float(first["command_speed"]) == speed and float(first["command_curvature"]) == curvature


def test_varied_terrain_draws_its_fields_from_the_terrain_stream():
    spec = {"preset": "ramp_left", "vary": {"height": [0.25, 0.45], "side": ["left", "right"]}}
    env = ZoeEnv("ramp", terrain=spec)
    peaks, seen = set(), set()
    for seed in range(8):
        env.reset(seed=seed)
        heights = env.sim.heightfield.heights
        peaks.add(round(float(heights.max()), 6))
        left_half = heights[heights.shape[0] // 2 :].max() > 0.0
        seen.add(left_half)
        assert 0.25 - 1e-9 <= heights.max() <= 0.45 + 1e-9
    assert len(peaks) == 8 and seen == {True, False}
    with pytest.raises(ValueError, match="no variable field"):
        ZoeEnv("ramp", terrain={"preset": "ramp_left", "vary": {"resolution": [0.1, 0.2]}})


def _same(a, b) -> bool:
    """Bitwise equality of two info dicts' values (arrays, floats, flags, nested dicts)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if a is None or isinstance(a, str):
        return a == b
    return np.asarray(a).tobytes() == np.asarray(b).tobytes()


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
    varied = ZoeEnv(terrain="rough", randomisation={"friction_range": (0.7, 1.3)})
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
        "position", "yaw", "world_pose", "wheel_slip", "slip_valid", "terrain_under_wheels", "wheel_centres",
        "wheel_power", "contact_normal_force", "body_contact", "estimate",
    }  # fmt: skip
    assert info_b["heading_error"] == info_a["heading_error"] and "reward_heading" in info_b


def test_latency_delays_the_readings():
    plain = ZoeEnv(terrain="flat", sensing="ideal")
    late = ZoeEnv(terrain="flat", sensing="ideal", randomisation={"latency_steps": 3})
    plain.reset(seed=0)
    late.reset(seed=0)
    history = []
    for k in range(8):
        act = np.full(4, 0.1 * (k % 3), dtype=np.float32)
        history.append(plain.step(act)[0])
        delayed = late.step(act)[0]
        if k >= 3:  # the whole observation, errors included, is the plain one's of three steps before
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


def test_frames_wider_than_the_default_buffer_render():
    env = gym.make("ZoeRough-v1", width=1280, height=720, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (720, 1280, 3) and frame.std() > 5.0
    env.close()


def test_gymnasiums_record_video_writes_a_video(tmp_path):
    env = gym.wrappers.RecordVideo(
        gym.make("ZoeFlat-v1", render_mode="rgb_array", width=160, height=120),
        str(tmp_path / "videos"),
        episode_trigger=lambda e: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.full(4, 0.3, dtype=np.float32))
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_reward_weights_from_a_dict():
    env = ZoeEnv(terrain="flat", episode={"reward": {"heading": 20.0}})
    assert env.task.weights.heading == 20.0 and env.task.weights.progress == 10.0


def test_spawned_vector_workers_find_the_ids_by_their_module():
    """``zoe_env:ZoeRough-v1`` imports zoe_env in each worker: the form for SB3's and Gymnasium's
    vector envs, whose spawned workers never ran the test's own ``import zoe_env``."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(
        "zoe_env:ZoeRough-v1",
        n_envs=2,
        seed=0,
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": "spawn"},
    )
    try:
        obs = venv.reset()
        obs, *_ = venv.step(np.zeros((2, 4), dtype=np.float32))
        assert obs.shape == (2, interface.OBS_SIZE)
    finally:
        venv.close()
    genv = gym.make_vec("zoe_env:ZoeFlat-v1", num_envs=2, vectorization_mode="async")
    try:
        obs, _ = genv.reset(seed=1)
        assert obs.shape == (2, interface.OBS_SIZE)
    finally:
        genv.close()


def test_an_env_pickles_as_its_constructor_arguments_and_comes_back_the_same():
    """Like Gymnasium's EzPickle envs: a few hundred bytes, not the MuJoCo state; unpickled, the
    same seed gives the same trajectory, bitwise."""
    import pickle

    env = gym.make("ZoeRough-v1", track="feedforward", sensing="ideal")
    env.reset(seed=5)
    env.step(np.full(4, 0.3, dtype=np.float32))  # mid-episode: the pickle does not carry it
    data = pickle.dumps(env)
    assert len(data) < 4096, len(data)
    clone = pickle.loads(data)
    runs = []
    for e in (env, clone):
        obs, _ = e.reset(seed=7)
        steps = [obs.tobytes()] + [e.step(np.full(4, 0.4, dtype=np.float32))[0].tobytes() for _ in range(20)]
        runs.append(steps)
    assert runs[0] == runs[1]
    assert clone.unwrapped.track == "feedforward" and clone.unwrapped.config == env.unwrapped.config
    env.close()
    clone.close()
