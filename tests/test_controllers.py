"""The paper's controllers as policies: observation-only, SB3-compatible, finite and within limits."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import zoe_env  # noqa: F401
from zoe_env import interface, kinematics
from zoe_env.controllers import HeadingPI, Kinematic2D, Kinematic3D, PurePursuit, Stanley
from zoe_env.geometry import ZOE
from zoe_env.interface import RoverState, TaskSignals
from zoe_env.kinematics import roll_inferred_height

HELD_OUT_SEEDS = range(10_000, 10_050)  # never used for tuning anything here


def _obs(
    steer=(0.0, 0.0),
    roll=0.0,
    pitch=0.0,
    axle_roll=0.0,
    wheel_rates=(0.0,) * 4,
    speed=0.5,
    curv=0.0,
    dh=0.0,
    track="path_following",
):
    state = RoverState(
        roll, pitch, 0.0, 0.0, 0.0, 0.0, tuple(steer), axle_roll, tuple(wheel_rates), dh, 0.0, 0.0
    )
    return interface.observation(state, TaskSignals(speed, curv, 0.0, 0.0), track)


def test_2d_policy_is_eq1_in_action_units():
    obs = _obs(steer=(0.05, -0.02), curv=0.2, wheel_rates=(1.5,) * 4)
    action, state = Kinematic2D(accel_limit=None).predict(obs)
    assert state is None and action.dtype == np.float32 and action.shape == (4,)
    expected = kinematics.wheel_velocities_2d(0.5, 5.0, 0.05, -0.02) / ZOE.wheel_radius / ZOE.wheel_rate_limit
    np.testing.assert_allclose(action, expected, rtol=1e-6)


def test_3d_policy_without_compensation_is_the_2d_policy():
    obs = _obs(steer=(0.05, -0.02), roll=0.1, pitch=0.05, axle_roll=0.08, curv=-0.1, wheel_rates=(1.5,) * 4)
    a2, _ = Kinematic2D().predict(obs)
    a3, _ = Kinematic3D(use_theta_comp=False, use_s_comp=False).predict(obs)
    np.testing.assert_array_equal(a2, a3)
    a3c, _ = Kinematic3D(use_s_comp=False, accel_limit=None).predict(obs)
    sol = kinematics.compensated_steer_angles(kinematics.nominal_steer_angle(-10.0), 0.08, 0.1, 0.05)
    v = kinematics.wheel_velocities_3d(0.5, -10.0, 0.05, -0.02, sol.front, sol.rear, np.ones(4))
    np.testing.assert_allclose(a3c, v / ZOE.wheel_radius / ZOE.wheel_rate_limit, rtol=1e-6)


def test_3d_policy_is_the_public_kinematics_bit_for_bit():
    # predict runs the kinematics' unchecked cores on plain floats; they must give the very bits of
    # the checked public functions (eq. 3 from Algorithm 1 and 2, then the acceleration limit)
    rng = np.random.default_rng(7)
    policy = Kinematic3D(dt=0.05)
    scaler = kinematics.FeedforwardScaler()
    prev = None
    for k in range(12):
        steer, rates = rng.normal(0.0, 0.1, 2), rng.uniform(1.0, 3.0, 4)
        roll, pitch, axle_roll, dh = rng.normal(0.0, 0.1, 4) * [1, 1, 1, 0.01]
        obs = _obs(tuple(steer), roll, pitch, axle_roll, tuple(rates), 0.4, 0.1, dh)
        action, _ = policy.predict(obs)
        f = interface.read_observation(obs)
        tf, tr = f["steer"]
        sol = kinematics.compensated_steer_angles(
            kinematics.nominal_steer_angle(10.0), f["axle_roll"], f["roll"], f["pitch"]
        )
        s = scaler.update(
            tf, tr, f["axle_roll"], f["roll"], f["pitch"], f["dh_robot"], f["wheel_rates"], 0.05
        )
        v = kinematics.wheel_velocities_3d(0.4, 10.0, tf, tr, sol.front, sol.rear, s)
        prev = f["wheel_rates"] * ZOE.wheel_radius if prev is None else prev
        v = np.clip(
            prev + np.clip(v - prev, -0.5 * 0.05, 0.5 * 0.05), -ZOE.wheel_speed_limit, ZOE.wheel_speed_limit
        )
        prev = v
        expected = np.array(interface.wheel_rates_to_action(v / ZOE.wheel_radius), dtype=np.float32)
        assert k == 0 or not np.array_equal(s, np.ones(4))  # Algorithm 2 is in play
        np.testing.assert_array_equal(action, expected)


def test_wheel_rates_to_action_clips_at_the_rate_limit_and_refuses_bad_input():
    rates = np.random.default_rng(3).normal(0.0, 1.5 * ZOE.wheel_rate_limit, (200, 4))  # a third clip
    actions = np.array([interface.wheel_rates_to_action(r) for r in rates])
    np.testing.assert_array_equal(actions, np.clip(rates / ZOE.wheel_rate_limit, -1.0, 1.0))
    assert 0.1 < np.mean(np.abs(actions) == 1.0) < 0.9
    with pytest.raises(ValueError, match="four values"):
        interface.wheel_rates_to_action([1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        interface.wheel_rates_to_action([1.0, math.nan, 0.0, 0.0])


def test_the_same_feedforward_fields_give_the_same_action_on_either_track():
    rng = np.random.default_rng(11)
    for cls in (Kinematic2D, Kinematic3D):
        ff, pf = cls(dt=0.05), cls(dt=0.05)
        for k in range(10):
            steer, rates = tuple(rng.normal(0.0, 0.1, 2)), tuple(rng.uniform(1.0, 3.0, 4))
            roll, pitch, axle_roll, dh = rng.normal(0.0, 0.1, 4) * [1, 1, 1, 0.01]
            args = (steer, roll, pitch, axle_roll, rates, 0.4, 0.1, dh)
            a, _ = ff.predict(_obs(*args, track="feedforward"), episode_start=np.array([k == 0]))
            b, _ = pf.predict(_obs(*args, track="path_following"), episode_start=np.array([k == 0]))
            assert a.tobytes() == b.tobytes()


def test_non_finite_observations_are_named():
    obs = _obs(roll=0.1)
    obs[interface.field_slice("roll")] = np.nan
    for policy in (Kinematic2D(), Kinematic3D()):
        with pytest.raises(ValueError, match=r"non-finite values in fields \['roll'\]"):
            policy.predict(obs)
        with pytest.raises(ValueError, match=r"non-finite values in fields \['roll'\]"):
            policy.predict(np.stack([_obs(), obs]))
    with pytest.raises(ValueError, match="kp must be"):
        Kinematic3D(kp=math.nan)


def test_acceleration_limit_bounds_each_step():
    policy = Kinematic2D(accel_limit=0.5, dt=0.05)
    step = 0.5 * 0.05 / ZOE.wheel_radius / ZOE.wheel_rate_limit
    obs = _obs(speed=1.0)
    prev, _ = policy.predict(obs, episode_start=np.array([True]))
    assert np.all(np.abs(prev) <= step + 1e-7)  # from rest
    for _ in range(10):
        act, _ = policy.predict(obs, episode_start=np.array([False]))
        assert np.all(np.abs(act - prev) <= step + 1e-7)
        prev = act
    # episode_start forgets the last command
    again, _ = policy.predict(obs, episode_start=np.array([True]))
    assert np.all(np.abs(again) <= step + 1e-7)


def test_s_comp_state_resets_on_episode_start():
    policy = Kinematic3D(accel_limit=None)
    rates = (1.5,) * 4
    first, _ = policy.predict(_obs(wheel_rates=rates), episode_start=np.array([True]))
    climb, _ = policy.predict(_obs(wheel_rates=rates, dh=0.02), episode_start=np.array([False]))
    assert np.all(climb > first)  # a rising robot scales every wheel's feedforward up
    restart, _ = policy.predict(_obs(wheel_rates=rates, dh=0.02), episode_start=np.array([True]))
    np.testing.assert_array_equal(restart, first)


def test_roll_inferred_height():
    assert roll_inferred_height(0.0, 0.0) == pytest.approx(ZOE.joint_to_contact)
    # FL wheel on the 0.41 m ramp top: the front joint rises about 0.205 m, the origin half that
    rise = roll_inferred_height(math.radians(7.28), math.radians(7.28)) - ZOE.joint_to_contact
    assert rise == pytest.approx(0.096, abs=0.005)
    policy = Kinematic3D(dh_source="roll", accel_limit=None)
    a, _ = policy.predict(_obs(wheel_rates=(1.5,) * 4, dh=0.5))  # the observation's Δh is ignored
    b, _ = Kinematic3D(accel_limit=None).predict(_obs(wheel_rates=(1.5,) * 4))
    np.testing.assert_array_equal(a, b)


def test_bad_observations_and_options():
    with pytest.raises(ValueError, match="belongs to no track"):
        Kinematic2D().predict(np.zeros(5))
    with pytest.raises(ValueError, match="dh_source"):
        Kinematic3D(dh_source="lidar")
    with pytest.raises(ValueError, match="accel_limit"):
        Kinematic2D(accel_limit=-1.0)
    with pytest.raises(ValueError, match="slope_smoothing"):
        Kinematic3D(slope_smoothing=1.0)


@pytest.mark.parametrize(
    ("cls", "track"),
    [
        (Kinematic2D, "feedforward"),
        (Kinematic3D, "feedforward"),
        (PurePursuit, "path_following"),
        (Stanley, "path_following"),
        (HeadingPI, "path_following"),
    ],
)
def test_controllers_command_finite_rates_within_limits_on_held_out_seeds(cls, track):
    env = gym.make("ZoeRough-v1", track=track).unwrapped
    policy = cls.for_env(env)
    for seed in HELD_OUT_SEEDS:
        obs, _ = env.reset(seed=seed)
        for k in range(40):
            action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
            assert action.shape == (4,) and np.all(np.isfinite(action))
            assert np.all(np.abs(action) <= 1.0)
            obs, _, terminated, truncated, info = env.step(action)
            assert not info["action_clipped"]
            if terminated or truncated:
                break


def test_sb3_evaluate_policy_runs_the_controllers_unchanged():
    venv = make_vec_env("ZoeRough-v1", n_envs=2, seed=0, env_kwargs={"episode": {"length": 2.0}})
    for policy in (Kinematic2D.for_env(venv), Kinematic3D.for_env(venv)):
        rewards, lengths = evaluate_policy(policy, venv, n_eval_episodes=2, return_episode_rewards=True)
        assert len(rewards) == 2 and all(np.isfinite(rewards)) and all(n > 10 for n in lengths)
    venv.close()
