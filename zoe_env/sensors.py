"""Sensing models: what Zoë's own sensors and estimators report, from the simulator's truth.

Pure Python and numpy; no MuJoCo. A :class:`SensorModel` turns each :class:`RawReading` (the
exact quantities the sensors sense: the simulator's truth) into a
:class:`zoe_env.interface.RoverState` (the readings and estimates the observation is built
from). Two profiles ship (:data:`PROFILES`):

* ``ideal``, the paper's simulation: every sensor exact, Δh_robot the simulator's truth, the
  pose estimate the true pose.
* ``rover``, what Zoë would read: IMU roll and pitch with white noise; a gyro with white noise
  and a per-episode bias that random-walks; yaw integrated from the gyro (it drifts); a position
  estimate dead-reckoned from the wheel encoders, the steer encoders and that yaw (it drifts with
  slip); Δh_robot inferred from roll; steer and axle-roll encoders with a per-episode calibration
  offset and quantisation; quantised wheel encoders; optional absolute heading and position fixes.

Every number's source is in ``docs/sensing.md``. Frames: the estimates are in the *odometry
frame*, the rover's pose at reset (origin there, x along its heading then); the absolute fixes
measure in the *world frame*, in which the map lies at ``map_pose``. Each episode's draws come
from the generator passed to :meth:`SensorModel.reset` (and from own streams seeded by its
state there) and from nothing else.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, Literal

import numpy as np

from zoe_env.geometry import ZOE, RoverGeometry
from zoe_env.interface import RoverState
from zoe_env.kinematics import into_frame, out_of_frame, roll_inferred_height, wrap_angle

__all__ = [
    "PROFILES",
    "RawReading",
    "SensingConfig",
    "SensorModel",
    "level_attitude",
    "sensing_config",
]

_DEG = math.pi / 180.0
_HOUR = 3600.0


@dataclass(frozen=True)
class SensingConfig:
    """The sensing model's numbers (SI units; 1σ for every noise and offset). See ``docs/sensing.md``.

    ``pose`` ``"truth"`` reports the true pose (in the odometry frame) instead of the estimate;
    ``dh_robot`` ``"truth"`` reports the simulator's rise of the robot origin, ``"roll"`` infers it
    from roll as on the real Zoë. A fix period of 0 turns that fix off.
    """

    attitude_noise: float = 0.0  # rad, white noise on the IMU's roll and pitch
    gyro_noise_density: float = 0.0  # rad/s/√Hz, the gyro's rate noise density (angle random walk)
    gyro_bias: float = 0.0  # rad/s, the per-episode bias left after the rover's calibration at rest
    gyro_bias_walk: float = 0.0  # rad/s/√s, the random walk of that bias
    steer_offset: float = 0.0  # rad, per-episode calibration offset of each steer encoder
    steer_resolution: float = 0.0  # rad, quantisation step of the steer encoders (0: exact)
    roll_offset: float = 0.0  # rad, per-episode calibration offset of the axle-roll encoder
    roll_resolution: float = 0.0  # rad, quantisation step of the axle-roll encoder (0: exact)
    wheel_counts: int = 0  # encoder counts per wheel revolution (0: exact)
    odometry_scale: float = 0.0  # per-episode relative error of the rolling radius odometry assumes
    dh_robot: Literal["truth", "roll"] = "truth"
    pose: Literal["truth", "estimate"] = "truth"
    heading_fix_period: float = 0.0  # s between absolute heading fixes (0: none)
    heading_fix_noise: float = 0.0  # rad
    position_fix_period: float = 0.0  # s between absolute position fixes (0: none)
    position_fix_noise: float = 0.0  # m, per horizontal axis

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("dh_robot", "pose"):
                continue
            if f.name == "wheel_counts":
                if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                    raise ValueError(f"sensing.wheel_counts must be an integer >= 0, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
                raise ValueError(f"sensing.{f.name} must be a number >= 0, got {value!r}")
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"sensing.{f.name} must be a finite number >= 0, got {value!r}")
        if self.dh_robot not in ("truth", "roll"):
            raise ValueError(f"sensing.dh_robot must be 'truth' or 'roll', got {self.dh_robot!r}")
        if self.pose not in ("truth", "estimate"):
            raise ValueError(f"sensing.pose must be 'truth' or 'estimate', got {self.pose!r}")

    def scaled(self, factor: float) -> SensingConfig:
        """Return the config with every noise, bias, offset and drift multiplied by ``factor``."""
        if not (math.isfinite(factor) and factor >= 0.0):
            raise ValueError(f"a noise scale must be a finite number >= 0, got {factor!r}")
        return replace(self, **{name: getattr(self, name) * factor for name in NOISE_FIELDS})


# the fields a noise scale multiplies: every random error, not the quantisation or the fix periods
NOISE_FIELDS = (
    "attitude_noise",
    "gyro_noise_density",
    "gyro_bias",
    "gyro_bias_walk",
    "steer_offset",
    "roll_offset",
    "odometry_scale",
    "heading_fix_noise",
    "position_fix_noise",
)

# Sources: docs/sensing.md, one row per number.
PROFILES: dict[str, SensingConfig] = {
    "ideal": SensingConfig(),
    "rover": SensingConfig(
        attitude_noise=0.1 * _DEG,  # assumed: an accelerometer-levelled IMU's roll and pitch
        gyro_noise_density=0.008 * _DEG,  # ADIS16470 datasheet: 0.008 °/s/√Hz
        gyro_bias=8.0 * _DEG / _HOUR,  # ADIS16470 datasheet: 8 °/h in-run bias stability
        gyro_bias_walk=8.0 * _DEG / _HOUR / 10.0,  # assumed: the bias wanders by 8 °/h in 100 s
        steer_offset=0.2 * _DEG,  # assumed; the paper blames the real rover's asymmetry on calibration
        steer_resolution=2.0 * math.pi / 4096,  # assumed: a 12-bit absolute encoder
        roll_offset=0.2 * _DEG,  # assumed, as the steer encoders
        roll_resolution=2.0 * math.pi / 4096,  # assumed: a 12-bit absolute encoder
        wheel_counts=160_000,  # 80:1 harmonic drive (CMU field report) x 2000 counts/motor rev (assumed)
        odometry_scale=0.01,  # assumed: 1 % rolling-radius calibration error
        dh_robot="roll",  # the paper's experiments
        pose="estimate",
        heading_fix_noise=3.0 * _DEG,  # FIDO's sun sensor, ±3° (NASA Tech Briefs, 2002); off by default
        position_fix_noise=0.1,  # assumed: visual-localisation class; off by default
    ),
}


def sensing_config(value: SensingConfig | Mapping[str, Any] | str | None) -> SensingConfig:
    """Return a :class:`SensingConfig` from a config, a profile name, or a dict.

    A dict may name a ``"profile"`` (default ``"rover"``) and override any of its fields.
    """
    if value is None:
        return PROFILES["rover"]
    if isinstance(value, SensingConfig):
        return value
    if isinstance(value, str):
        try:
            return PROFILES[value]
        except KeyError:
            raise ValueError(f"sensing: no profile {value!r}; profiles are {sorted(PROFILES)}") from None
    if not isinstance(value, Mapping):
        raise ValueError(
            f"sensing must be a SensingConfig, a profile name {sorted(PROFILES)} or a dict, got {value!r}"
        )
    overrides = dict(value)
    base = sensing_config(str(overrides.pop("profile", "rover")))
    known = {f.name for f in fields(SensingConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"sensing: unknown field(s) {unknown}; fields are {sorted(known)} and 'profile'")
    if "wheel_counts" in overrides and isinstance(overrides["wheel_counts"], float):
        if not overrides["wheel_counts"].is_integer():
            raise ValueError(
                f"sensing.wheel_counts must be an integer >= 0, got {overrides['wheel_counts']!r}"
            )
        overrides["wheel_counts"] = int(overrides["wheel_counts"])
    return replace(base, **overrides)


@dataclass(frozen=True, slots=True)
class RawReading:
    """The exact values the rover's sensors sense at one instant: the simulator's truth.

    Angles in the paper's frame (``docs/controller.md`` §1), SI units. ``x``, ``y`` and
    ``yaw`` are in the map's frame (the physics' own); ``rotation_step`` is the chassis' rotation
    over the last control step in its own axes (MuJoCo's body axes: x forward, y left, z up),
    ``R_prev^T R_now`` row-major: what a strapdown gyro integrates.
    """

    roll: float
    pitch: float
    yaw: float
    gyro: tuple[float, float, float]  # rad/s about the body's right, forward, up axes
    rotation_step: tuple[float, ...]
    steer: tuple[float, float]
    axle_roll: float
    wheel_angles: tuple[float, float, float, float]  # rad, accumulated, FL FR RL RR
    dh_robot: float  # m: rise of the robot origin over the last control step
    x: float
    y: float


_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """Return the 3x3 product a b of two row-major matrices (plain floats: nine at a time)."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


def _rotvec(x: float, y: float, z: float) -> tuple[float, ...]:
    """Return the rotation matrix of the rotation vector (x, y, z) (Rodrigues), row-major."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return (1.0, -z, y, z, 1.0, -x, -y, x, 1.0)
    s, c = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    return (
        1.0 - c * (y * y + z * z),
        c * x * y - s * z,
        c * x * z + s * y,
        c * x * y + s * z,
        1.0 - c * (x * x + z * z),
        c * y * z - s * x,
        c * x * z - s * y,
        c * y * z + s * x,
        1.0 - c * (x * x + y * y),
    )


def _level(yaw: float, rotation: tuple[float, ...]) -> tuple[float, ...]:
    """Return Rz(-yaw) R: the attitude with its heading taken out (MuJoCo world axes)."""
    c, s = math.cos(yaw), math.sin(yaw)
    r = rotation
    return (
        c * r[0] + s * r[3],
        c * r[1] + s * r[4],
        c * r[2] + s * r[5],
        -s * r[0] + c * r[3],
        -s * r[1] + c * r[4],
        -s * r[2] + c * r[5],
        r[6],
        r[7],
        r[8],
    )


def level_attitude(gamma: float, beta: float) -> tuple[float, ...]:
    """Return the attitude of roll γ and pitch β at zero yaw, MuJoCo axes (world <- body), row-major.

    The paper's Rx(β) Ry(γ) (eq. 7 at α = 0) seen through C_PAPER_FROM_MUJOCO: Cᵀ Rx(β) Ry(γ) C.
    """
    cg, sg, cb, sb = math.cos(gamma), math.sin(gamma), math.cos(beta), math.sin(beta)
    return (cb, -sb * sg, -sb * cg, 0.0, cg, -sg, sb, sg * cb, cb * cg)


def _state_bytes(state: Any) -> bytes:
    """Return a bit generator's state (a dict of ints, strings and arrays) as canonical bytes."""

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, np.ndarray):
            return value.tolist()
        return value.item() if isinstance(value, np.generic) else value

    return json.dumps(plain(state), sort_keys=True).encode("utf-8")


def _quantise(value: float, step: float) -> float:
    return value if step == 0.0 else round(value / step) * step


class SensorModel:
    """One rover's sensors and estimators over an episode: :meth:`reset`, then :meth:`read` each step.

    ``dt`` (s) is the control period: one :meth:`read` per period. ``map_pose`` (x, y, yaw) is the
    map's pose in the world frame in which the absolute fixes measure.
    """

    def __init__(
        self,
        config: SensingConfig,
        dt: float,
        geometry: RoverGeometry = ZOE,
        map_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite control period > 0 s, got {dt!r}")
        self.config = config
        self.dt = float(dt)
        self.geometry = geometry
        mx, my, myaw = (float(v) for v in map_pose)
        if not all(math.isfinite(v) for v in (mx, my, myaw)):
            raise ValueError(f"map_pose must be three finite numbers (x, y, yaw), got {map_pose!r}")
        self.map_pose = (mx, my, myaw)
        self._rng: np.random.Generator | None = None
        self._last: tuple[RawReading, RoverState] | None = None

    # -- the episode ---------------------------------------------------------------

    def reset(self, raw: RawReading, rng: np.random.Generator) -> RoverState:
        """Start an episode at ``raw`` and return its reading.

        Draws the episode's offsets and bias from ``rng``; every later draw comes from it too, a
        fixed number per :meth:`read`, so that one generator gives the same draws whatever the
        terrain.
        """
        cfg = self.config
        self._rng = rng
        # own_stream's root: the generator's state before this episode's first draw
        self._stream_root = hashlib.sha256(_state_bytes(rng.bit_generator.state)).digest()
        self._own_streams: dict[str, np.random.Generator] = {}
        offsets = rng.standard_normal(7)
        self._steer_offset = (cfg.steer_offset * offsets[0], cfg.steer_offset * offsets[1])
        self._roll_offset = cfg.roll_offset * offsets[2]
        self._bias = [cfg.gyro_bias * float(b) for b in offsets[3:6]]  # MuJoCo body axes
        self._odometry_scale = 1.0 + cfg.odometry_scale * float(offsets[6])
        # the odometry frame: the true pose at reset
        self._origin = (raw.x, raw.y, raw.yaw)
        self._attitude = level_attitude(raw.roll, raw.pitch)  # levelled at rest: tilt known, heading zero
        self._x = self._y = 0.0
        self._wheel_counts = [self._encoder_count(a) for a in raw.wheel_angles]
        self._height: float | None = None
        self._time = 0.0
        # the rover starts where it knows it is: the first fix comes one period later
        self._next_heading_fix = cfg.heading_fix_period if cfg.heading_fix_period > 0.0 else math.inf
        self._next_position_fix = cfg.position_fix_period if cfg.position_fix_period > 0.0 else math.inf
        return self._reading(raw, (0.0, 0.0, 0.0, 0.0), first=True)

    def own_stream(self, name: str) -> np.random.Generator:
        """Return the episode's own generator for the noise ``name``, the same one all episode.

        Seeded by a SHA-256 of the sensing generator's state at :meth:`reset` and the name: a noise
        that draws from it shifts no other draw, the shared stream's included; the same generator
        state gives it the same draws whatever the other noises draw, and a generator reused for
        the next episode (its state moved on) other ones. The nine errors of :data:`NOISE_FIELDS`
        predate it and keep the shared stream, so their draws stay the published ones.
        """
        if self._rng is None:
            raise RuntimeError("SensorModel.own_stream() before reset()")
        if not isinstance(name, str) or not name:
            raise ValueError(f"a noise's stream is named by a non-empty string, got {name!r}")
        stream = self._own_streams.get(name)
        if stream is None:
            digest = hashlib.sha256(self._stream_root + name.encode("utf-8")).digest()
            stream = np.random.default_rng(np.random.SeedSequence(int.from_bytes(digest, "little")))
            self._own_streams[name] = stream
        return stream

    def read(self, raw: RawReading) -> RoverState:
        """Return the rover's reading after one more control step, ending at ``raw``."""
        if self._rng is None:
            raise RuntimeError("SensorModel.read() before reset()")
        counts = [self._encoder_count(a) for a in raw.wheel_angles]
        step = 2.0 * math.pi / self.config.wheel_counts if self.config.wheel_counts else 1.0
        c, p = counts, self._wheel_counts
        rates = tuple((c[i] - p[i]) * step / self.dt for i in range(4))
        self._wheel_counts = counts
        self._time += self.dt
        return self._reading(raw, rates, first=False)

    # -- the parts -------------------------------------------------------------------

    def _encoder_count(self, angle: float) -> float:
        # an incremental encoder counts whole steps; "exact" keeps the angle itself
        n = self.config.wheel_counts
        return angle if n == 0 else float(math.floor(angle * n / (2.0 * math.pi)))

    def _reading(self, raw: RawReading, wheel_rates: tuple[float, ...], first: bool) -> RoverState:
        cfg, rng, dt = self.config, self._rng, self.dt
        assert rng is not None
        # a fixed number of draws per reading, whatever the config: attitude 2, gyro 3, bias 3, fixes 3
        z = rng.standard_normal(11).tolist()
        roll = raw.roll + cfg.attitude_noise * z[0]
        pitch = raw.pitch + cfg.attitude_noise * z[1]
        # the gyro: the true rate + bias + white noise of density N (σ = N/√dt for a dt-long sample)
        sigma = cfg.gyro_noise_density / math.sqrt(dt)
        b = self._bias
        noise = (sigma * z[2], sigma * z[3], sigma * z[4])  # MuJoCo body axes: forward, left, up
        # body rates in the paper's axes: right = -left, forward, up
        gx, gy, gz = raw.gyro
        rates = (
            gx - (b[1] + noise[1]),
            gy + (b[0] + noise[0]),
            gz + (b[2] + noise[2]),
        )
        steer = (
            _quantise(raw.steer[0] + self._steer_offset[0], cfg.steer_resolution),
            _quantise(raw.steer[1] + self._steer_offset[1], cfg.steer_resolution),
        )
        axle_roll = _quantise(raw.axle_roll + self._roll_offset, cfg.roll_resolution)
        if not first:
            # strapdown: compose the step's rotation with the gyro's error over the step
            error = _rotvec((b[0] + noise[0]) * dt, (b[1] + noise[1]) * dt, (b[2] + noise[2]) * dt)
            self._attitude = _mul(_mul(self._attitude, raw.rotation_step), error)
            walk = cfg.gyro_bias_walk * math.sqrt(dt)
            self._bias = [b[0] + walk * z[5], b[1] + walk * z[6], b[2] + walk * z[7]]
        a = self._attitude
        yaw_est = math.atan2(a[3], a[0])
        if cfg.pose == "truth":
            x, y, yaw = self._true_odometry_pose(raw)
        else:
            if not first:
                self._dead_reckon(yaw_est, pitch, steer, wheel_rates)
            x, y, yaw = self._x, self._y, yaw_est
            x, y, yaw = self._fixes(raw, x, y, yaw, z[8:11])
        if cfg.dh_robot == "roll":
            height = roll_inferred_height(roll, axle_roll, self.geometry)
            dh = 0.0 if self._height is None else height - self._height
            self._height = height
        else:
            dh = 0.0 if first else raw.dh_robot
        state = RoverState(
            roll=roll,
            pitch=pitch,
            yaw=yaw,
            roll_rate=rates[1],
            pitch_rate=rates[0],
            yaw_rate=rates[2],
            steer=steer,
            axle_roll=axle_roll,
            wheel_rates=wheel_rates,  # type: ignore[arg-type]
            dh_robot=dh,
            x=x,
            y=y,
        )
        self._last = (raw, state)
        return state

    def _true_odometry_pose(self, raw: RawReading) -> tuple[float, float, float]:
        """Return the true pose in the odometry frame (the true pose at reset)."""
        x, y = into_frame(self._origin, raw.x, raw.y)
        return x, y, wrap_angle(raw.yaw - self._origin[2])

    def _dead_reckon(
        self, yaw: float, pitch: float, steer: tuple[float, float], wheel_rates: tuple[float, ...]
    ) -> None:
        """Advance the position estimate: each axle's centre rolls along its own heading.

        The body centre moves at the mean of the two axle centres' velocities; each axle centre at
        its wheels' mean rim speed along the body's yaw plus the axle's steer angle, projected on
        the ground by the pitch.
        """
        radius = self.geometry.wheel_radius * self._odometry_scale
        front = 0.5 * radius * (wheel_rates[0] + wheel_rates[1])
        rear = 0.5 * radius * (wheel_rates[2] + wheel_rates[3])
        ground = math.cos(pitch) * 0.5 * self.dt
        self._x += ground * (front * math.cos(yaw + steer[0]) + rear * math.cos(yaw + steer[1]))
        self._y += ground * (front * math.sin(yaw + steer[0]) + rear * math.sin(yaw + steer[1]))

    def _fixes(
        self, raw: RawReading, x: float, y: float, yaw: float, z: list[float]
    ) -> tuple[float, float, float]:
        """Replace the estimate by an absolute fix when one is due (no filter blends them)."""
        cfg = self.config
        if self._time + 1e-9 < min(self._next_heading_fix, self._next_position_fix):
            return x, y, yaw
        x0, y0, yaw0 = self._origin
        # the true pose and the odometry frame's origin in the world frame
        wx, wy = out_of_frame(self.map_pose, raw.x, raw.y)
        ox, oy = out_of_frame(self.map_pose, x0, y0)
        oyaw = self.map_pose[2] + yaw0
        if self._time + 1e-9 >= self._next_heading_fix:
            measured = self.map_pose[2] + raw.yaw + cfg.heading_fix_noise * z[0]
            yaw = wrap_angle(measured - oyaw)
            # the strapdown attitude takes the fix's heading
            a = self._attitude
            self._attitude = _level(math.atan2(a[3], a[0]) - yaw, a)
            self._next_heading_fix += cfg.heading_fix_period
        if self._time + 1e-9 >= self._next_position_fix:
            fx, fy = wx + cfg.position_fix_noise * z[1], wy + cfg.position_fix_noise * z[2]
            self._x, self._y = into_frame((ox, oy, oyaw), fx, fy)
            x, y = self._x, self._y
            self._next_position_fix += cfg.position_fix_period
        return x, y, yaw

    def truth(self) -> dict[str, Any]:
        """Return the last reading's true values (odometry frame) and each estimate's error."""
        if self._last is None:
            raise RuntimeError("SensorModel.truth() before reset()")
        raw, state = self._last
        tx, ty, tyaw = self._true_odometry_pose(raw)
        return {
            "x": tx,
            "y": ty,
            "yaw": tyaw,
            "roll": raw.roll,
            "pitch": raw.pitch,
            "steer": raw.steer,
            "axle_roll": raw.axle_roll,
            "dh_robot": raw.dh_robot,
            "error": {
                "x": state.x - tx,
                "y": state.y - ty,
                "yaw": wrap_angle(state.yaw - tyaw),
                "roll": state.roll - raw.roll,
                "pitch": state.pitch - raw.pitch,
                "steer": (state.steer[0] - raw.steer[0], state.steer[1] - raw.steer[1]),
                "axle_roll": state.axle_roll - raw.axle_roll,
                "dh_robot": state.dh_robot - raw.dh_robot,
            },
        }

    def world_pose(self, raw: RawReading) -> tuple[float, float, float]:
        """Return the true pose (x, y, yaw) of ``raw`` in the world frame."""
        wx, wy = out_of_frame(self.map_pose, raw.x, raw.y)
        return wx, wy, wrap_angle(self.map_pose[2] + raw.yaw)
