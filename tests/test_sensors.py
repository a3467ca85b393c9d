"""The sensing models against their configs, on synthetic truth traces: pure numpy, no MuJoCo.

Each statistic is measured over many seeds of the sensing stream and compared with what the
config implies, within a stated tolerance (the sampling error of that many seeds).
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from zoe_env.geometry import ZOE
from zoe_env.interface import RoverState
from zoe_env.kinematics import roll_inferred_height
from zoe_env.sensors import (
    PROFILES,
    RawReading,
    SensingConfig,
    SensorModel,
    sensing_config,
)

pytestmark = pytest.mark.core  # no MuJoCo, no SB3: make test-core

DT = 0.05
ROVER = PROFILES["rover"]
NONE = SensingConfig(pose="estimate")  # every error off, the estimators on


def _rotz(angle: float) -> tuple[float, ...]:
    c, s = math.cos(angle), math.sin(angle)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


def _trace(steps: int, speed: float = 0.0, yaw_rate: float = 0.0, steer: float = 0.0, roll: float = 0.0):
    """Return a truth trace: the rover on flat ground at ``speed`` (m/s), turning at ``yaw_rate``."""
    raws = []
    x = y = yaw = 0.0
    angle = 0.0
    for _ in range(steps + 1):
        raws.append(
            RawReading(
                roll=roll,
                pitch=0.0,
                yaw=yaw,
                gyro=(0.0, 0.0, yaw_rate),
                rotation_step=_rotz(yaw_rate * DT),
                steer=(steer, -steer),
                axle_roll=0.0,
                wheel_angles=(angle, angle, angle, angle),
                dh_robot=0.0,
                x=x,
                y=y,
            )
        )
        x += speed * DT * math.cos(yaw)
        y += speed * DT * math.sin(yaw)
        yaw += yaw_rate * DT
        angle += speed / ZOE.wheel_radius * DT
    return raws


def _run(config: SensingConfig, raws, seed: int):
    model = SensorModel(config, DT)
    states = [model.reset(raws[0], np.random.default_rng(seed))]
    states += [model.read(r) for r in raws[1:]]
    return model, states


def test_ideal_reports_the_truth_exactly():
    raws = _trace(200, speed=0.5, yaw_rate=0.05, steer=0.02)
    _, states = _run(PROFILES["ideal"], raws, seed=0)
    for raw, st in zip(raws, states, strict=True):
        assert st.roll == raw.roll and st.pitch == raw.pitch and st.steer == raw.steer
        assert st.roll_rate == raw.gyro[1] and st.yaw_rate == raw.gyro[2]
        assert st.x == pytest.approx(raw.x, abs=1e-12) and st.yaw == pytest.approx(raw.yaw, abs=1e-12)
    rates = [st.wheel_rates[0] for st in states[1:]]
    assert rates == pytest.approx([0.5 / ZOE.wheel_radius] * len(rates), rel=1e-9)


def test_the_levelled_start_attitude_has_the_true_tilt_and_no_heading():
    from zoe_env.kinematics import body_rotation
    from zoe_env.sensors import level_attitude

    c = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # paper <- MuJoCo axes
    for gamma, beta in ((0.2, -0.13), (-0.4, 0.3), (0.0, 0.0)):
        expected = c.T @ body_rotation(gamma, beta, 0.0) @ c
        np.testing.assert_allclose(np.array(level_attitude(gamma, beta)).reshape(3, 3), expected, atol=1e-15)


def test_heading_drift_of_a_rover_at_rest_matches_its_gyro():
    """Var(yaw error at T) = b² T² + N² T + q² T³ / 3: the per-episode bias b, the rate noise
    density N, the bias walk q (each per axis; the rover is level, so yaw is the z gyro's)."""
    steps = 400  # 20 s
    raws = _trace(steps)
    finals = np.array([_run(ROVER, raws, seed)[1][-1].yaw for seed in range(600)])
    t = steps * DT
    var = ROVER.gyro_bias**2 * t**2 + ROVER.gyro_noise_density**2 * t + ROVER.gyro_bias_walk**2 * t**3 / 3
    # 600 samples: the sample variance is within ±15 % of the truth at about 2.6 sigma
    assert np.var(finals) == pytest.approx(var, rel=0.15)
    assert abs(np.mean(finals)) < 4.0 * math.sqrt(var / 600)


def test_gyro_white_noise_and_bias_walk_match_the_config():
    steps = 2000
    raws = _trace(steps)
    white = replace(NONE, gyro_noise_density=ROVER.gyro_noise_density * 100)
    _, states = _run(white, raws, seed=1)
    rates = np.array([s.yaw_rate for s in states])
    assert np.std(rates) == pytest.approx(white.gyro_noise_density / math.sqrt(DT), rel=0.06)
    walk = replace(NONE, gyro_bias_walk=1e-3)
    ends = np.array([_run(walk, raws, seed)[1][-1].yaw_rate for seed in range(400)])
    # the bias after T s of walk has variance q² T (it starts at 0 here)
    assert np.var(ends) == pytest.approx(walk.gyro_bias_walk**2 * steps * DT, rel=0.18)


def test_encoder_offsets_hold_for_an_episode_and_spread_as_configured():
    raws = _trace(50, steer=0.1)
    offsets = []
    for seed in range(800):
        _, states = _run(replace(NONE, steer_offset=ROVER.steer_offset), raws, seed)
        errors = {round(s.steer[0] - raw.steer[0], 15) for s, raw in zip(states, raws, strict=True)}
        assert len(errors) == 1  # one offset for the whole episode
        offsets.append(errors.pop())
    assert np.std(offsets) == pytest.approx(ROVER.steer_offset, rel=0.08)


def test_encoders_are_quantised_to_their_resolution():
    _, states = _run(ROVER, _trace(100, speed=0.5, steer=0.1234), seed=3)
    for s in states:
        for value, step in ((s.steer[0], ROVER.steer_resolution), (s.axle_roll, ROVER.roll_resolution)):
            assert value / step == pytest.approx(round(value / step), abs=1e-9)
    # a wheel rate is a whole number of counts per control step
    count_rate = 2 * math.pi / ROVER.wheel_counts / DT
    for rate in states[10].wheel_rates:
        assert rate / count_rate == pytest.approx(round(rate / count_rate), abs=1e-6)


def test_odometry_drifts_by_its_scale_error_per_metre():
    steps = 400  # 20 m at 1 m/s
    raws = _trace(steps, speed=1.0)
    config = replace(NONE, odometry_scale=ROVER.odometry_scale)
    along = np.array([_run(config, raws, seed)[1][-1].x - raws[-1].x for seed in range(500)])
    distance = raws[-1].x
    assert np.std(along / distance) == pytest.approx(ROVER.odometry_scale, rel=0.1)


def test_steer_offsets_make_the_dead_reckoning_drift_sideways():
    """With both axles' encoders off by δ_f and δ_r, each axle is believed to roll along yaw + δ:
    the lateral error after d metres is d (δ_f + δ_r) / 2, of spread d σ / √2."""
    raws = _trace(400, speed=1.0)
    config = replace(NONE, steer_offset=ROVER.steer_offset)
    lateral = np.array([_run(config, raws, seed)[1][-1].y for seed in range(600)])
    assert np.std(lateral) == pytest.approx(raws[-1].x * ROVER.steer_offset / math.sqrt(2), rel=0.1)


def test_a_position_fix_replaces_the_drifted_estimate():
    raws = _trace(400, speed=1.0)
    fixes = replace(ROVER, position_fix_period=5.0, heading_fix_period=5.0)
    errors_free, errors_fixed = [], []
    for seed in range(200):
        errors_free.append(_run(ROVER, raws, seed)[1][-1].y)
        _, states = _run(fixes, raws, seed)
        errors_fixed.append(states[-1].y)  # the last step is a fix time (20 s)
    assert np.std(errors_fixed) == pytest.approx(fixes.position_fix_noise, rel=0.15)
    # the fix replaced the estimate: what the dead reckoning had drifted to is gone
    assert abs(np.corrcoef(errors_free, errors_fixed)[0, 1]) < 0.3


def test_the_roll_inferred_height_is_that_of_the_lower_wheels():
    flat = roll_inferred_height(0.0, 0.0)
    assert flat == pytest.approx(ZOE.joint_to_contact)
    # one side up by φ on both axles (body level): the joints rise by B/2 sin φ
    phi = math.radians(7.0)
    up = roll_inferred_height(0.0, phi) - flat
    expected = 0.5 * ZOE.axle_width * math.sin(phi) + ZOE.joint_to_contact * (math.cos(phi) - 1.0)
    assert up == pytest.approx(expected)


def test_a_generator_gives_the_same_draws_whatever_the_truth():
    """The sensing stream's draws do not depend on the terrain: a reference run (the terrain
    removed) meets the same offsets, bias and noise."""
    a, _ = _run(ROVER, _trace(100, speed=0.5, roll=0.05), seed=9)
    b, _ = _run(ROVER, _trace(100, speed=0.3), seed=9)
    assert a._steer_offset == b._steer_offset and a._roll_offset == b._roll_offset
    assert a._odometry_scale == b._odometry_scale
    assert a._bias == b._bias  # the bias walked the same way too


class _Compass(SensorModel):
    """A sensor model with one more noise, a compass-like error on the yaw, drawn from ``draw``."""

    def __init__(self, config: SensingConfig, dt: float, own: bool) -> None:
        super().__init__(config, dt)
        self.own = own

    def _reading(self, raw, wheel_rates, first):
        z = self.own_stream("compass").standard_normal() if self.own else self._rng.standard_normal()
        state = super()._reading(raw, wheel_rates, first)
        return replace(state, yaw=state.yaw + 0.01 * float(z))


def _compass_run(own: bool, seed: int):
    model = _Compass(ROVER, DT, own)
    raws = _trace(150, speed=0.5, yaw_rate=0.05, steer=0.02)
    return [model.reset(raws[0], np.random.default_rng(seed)), *(model.read(r) for r in raws[1:])]


def test_a_noise_on_its_own_stream_moves_no_other_draw():
    _, plain = _run(ROVER, _trace(150, speed=0.5, yaw_rate=0.05, steer=0.02), seed=4)
    own = _compass_run(own=True, seed=4)
    shared = _compass_run(own=False, seed=4)
    rest = [f for f in RoverState.__dataclass_fields__ if f != "yaw"]
    # every other field, bit for bit, and the new noise is there
    assert all(getattr(a, f) == getattr(b, f) for a, b in zip(plain, own, strict=True) for f in rest)
    assert any(a.yaw != b.yaw for a, b in zip(plain, own, strict=True))
    # drawn from the shared stream instead, the same noise moves the others' draws
    assert any(getattr(a, f) != getattr(b, f) for a, b in zip(plain, shared, strict=True) for f in rest)
    # the same seed gives the same draws; another seed, or another name, others
    assert [s.yaw for s in own] == [s.yaw for s in _compass_run(own=True, seed=4)]
    assert [s.yaw for s in own] != [s.yaw for s in _compass_run(own=True, seed=5)]
    # the stream goes on from step to step, not back to its first draw
    noise = [b.yaw - a.yaw for a, b in zip(plain, own, strict=True)]
    assert len(set(noise)) == len(noise)
    # an episode's own streams are its own: a model reused after another episode draws as a fresh one,
    # and a generator reused for a second episode gives other draws
    model = _Compass(ROVER, DT, own=True)
    raws = _trace(150, speed=0.5, yaw_rate=0.05, steer=0.02)
    model.reset(raws[0], np.random.default_rng(9))
    [model.read(r) for r in raws[1:40]]
    again = [model.reset(raws[0], np.random.default_rng(4)), *(model.read(r) for r in raws[1:])]
    assert [s.yaw for s in again] == [s.yaw for s in own]
    rng = np.random.default_rng(4)
    first = _Compass(ROVER, DT, own=True)
    first.reset(raws[0], rng)
    second = _Compass(ROVER, DT, own=True)
    second.reset(raws[0], rng)
    assert first.own_stream("compass").standard_normal() != second.own_stream("compass").standard_normal()
    model = SensorModel(ROVER, DT)
    model.reset(_trace(1)[0], np.random.default_rng(4))
    assert model.own_stream("compass").standard_normal() != model.own_stream("sun").standard_normal()
    # names whose CRC-32s collide still get streams of their own
    model.reset(_trace(1)[0], np.random.default_rng(4))
    assert model.own_stream("plumless").standard_normal() != model.own_stream("buckeroo").standard_normal()
    with pytest.raises(ValueError, match="non-empty string"):
        model.own_stream("")
    with pytest.raises(RuntimeError, match="before reset"):
        SensorModel(ROVER, DT).own_stream("compass")


def test_the_sensing_module_does_not_import_mujoco():
    code = "import sys, zoe_env.sensors; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("perfect", "no profile"),
        ({"profile": "rover", "gyro_bias": -1.0}, "sensing.gyro_bias"),
        ({"profile": "rover", "gyro_bias": math.nan}, "sensing.gyro_bias"),
        ({"steer_offsett": 0.0}, "unknown field"),
        ({"wheel_counts": 2.5}, "wheel_counts"),
        ({"pose": "gps"}, "sensing.pose"),
        (42, "sensing must be"),
    ],
)
def test_bad_sensing_configs_name_the_field(value, match):
    with pytest.raises(ValueError, match=match):
        sensing_config(value)


def test_a_noise_scale_multiplies_every_random_error_and_nothing_else():
    from dataclasses import fields

    random_errors = {
        "attitude_noise", "gyro_noise_density", "gyro_bias", "gyro_bias_walk", "steer_offset",
        "roll_offset", "odometry_scale", "heading_fix_noise", "position_fix_noise",
    }  # fmt: skip
    kept = {
        "steer_resolution", "roll_resolution", "wheel_counts", "dh_robot", "pose",
        "heading_fix_period", "position_fix_period",
    }  # fmt: skip
    names = {f.name for f in fields(SensingConfig)}
    assert names == random_errors | kept  # a new field is classified here, one way or the other
    every = SensingConfig(**{n: 0.3 for n in random_errors | kept - {"wheel_counts", "dh_robot", "pose"}})
    for profile in (ROVER, every):
        doubled = profile.scaled(2.0)
        for name in random_errors:
            assert getattr(doubled, name) == 2 * getattr(profile, name), name
        for name in kept:
            assert getattr(doubled, name) == getattr(profile, name), name
    assert all(getattr(every, n) > 0 for n in random_errors)  # so that each doubling shows
    with pytest.raises(ValueError, match="noise scale"):
        ROVER.scaled(-1.0)
