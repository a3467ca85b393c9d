"""The observation/action contract shared by the simulator and the hardware link.

Pure numpy (and gymnasium's ``Box``); no MuJoCo. :data:`OBS_FIELDS` lays the observation out
once: every field's name, size, bounds, unit, where its value comes from, which tracks carry it,
and what it is. Everything else derives from it: the observation builder, the spaces of the two
tracks, :func:`read_observation`, and the sensor part of the wire protocol's STATE message
(:data:`STATE_FIELDS`, the sensor fields plus the pose estimate).

What each field is on the rover (the ``rover`` sensing profile, the v1 ids' default) and in the
paper's simulation (``ideal``): ``docs/observation.md``, generated from this table. In short:
roll, pitch and the three rates come from the IMU (noisy, the gyro biased); yaw is integrated from
the gyro since reset and drifts; steer and axle roll are encoder readings with a calibration
offset; wheel rates come from quantised wheel encoders; Δh_robot is inferred from roll; the
heading and cross-track errors are computed from the dead-reckoned pose estimate, never from the
simulator's truth. Under ``ideal`` every sensor is exact, Δh_robot is the simulator's and the pose
is the true one. The truth itself (pose, slip, contacts, each estimate's error) goes to ``info``.

Two tracks (:data:`TRACKS`): ``feedforward`` carries no yaw, yaw rate, heading error or
cross-track error (the paper's question: how well a controller's kinematics predict the motion);
``path_following`` carries every field. Angles are in the paper's frame
(``docs/controller.md`` §1): γ roll (right side down), β pitch (nose up), α yaw (CCW).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from zoe_env.geometry import ZOE, RoverGeometry
from zoe_env.kinematics import wrap_angle

__all__ = [
    "CONTROL_PERIOD",
    "CONTROL_RATE",
    "DEFAULT_TRACK",
    "OBS_FIELDS",
    "OBS_SIZE",
    "POSE_FIELDS",
    "STATE_FIELDS",
    "TRACKS",
    "ObsField",
    "RoverState",
    "TaskSignals",
    "action_space",
    "action_to_wheel_rates",
    "checked_action",
    "field_slice",
    "obs_size",
    "observation",
    "observation_space",
    "read_observation",
    "track_of",
    "wheel_rates_to_action",
]

FloatArray = NDArray[np.float64]
Track = Literal["feedforward", "path_following"]
TRACKS: tuple[Track, ...] = ("feedforward", "path_following")
DEFAULT_TRACK: Track = "path_following"
# The default control rate: a policy is called once a control period (an env's own is its
# episode.control_rate; env.unwrapped.dt). Assumed, not from the paper.
CONTROL_RATE = 20.0  # Hz
CONTROL_PERIOD = 1.0 / CONTROL_RATE  # s
_BOTH = TRACKS
_PF: tuple[Track, ...] = ("path_following",)


@dataclass(frozen=True)
class ObsField:
    """One named slice of the observation vector.

    ``source`` is ``"sensor"`` (the rover's readings and estimates, :class:`RoverState`) or
    ``"task"`` (the command and the errors against its path, :class:`TaskSignals`). ``rover`` and
    ``ideal`` say what the value is under each sensing profile.
    """

    name: str
    size: int
    low: float
    high: float
    unit: str
    source: Literal["sensor", "task"]
    tracks: tuple[Track, ...]
    doc: str
    rover: str
    ideal: str


_EXACT = "exact"
# Bounds are physical envelopes; values beyond them are clipped (angles are wrapped first).
OBS_FIELDS: tuple[ObsField, ...] = (
    ObsField(
        "roll", 1, -math.pi, math.pi, "rad", "sensor", _BOTH, "body roll γ, right side down",
        "IMU, white noise", _EXACT,
    ),
    ObsField(
        "pitch", 1, -math.pi / 2, math.pi / 2, "rad", "sensor", _BOTH, "body pitch β, nose up",
        "IMU, white noise", _EXACT,
    ),
    ObsField(
        "yaw", 1, -math.pi, math.pi, "rad", "sensor", _PF, "body yaw α, CCW from the heading at reset",
        "integrated from the biased, noisy gyro since reset: drifts; an absolute heading fix, when on, "
        "replaces it", "the true yaw change since reset",
    ),
    ObsField(
        "roll_rate", 1, -20.0, 20.0, "rad/s", "sensor", _BOTH, "gyro about the body's forward axis",
        "gyro: bias (random walk) and white noise", _EXACT,
    ),
    ObsField(
        "pitch_rate", 1, -20.0, 20.0, "rad/s", "sensor", _BOTH, "gyro about the body's right axis",
        "gyro: bias (random walk) and white noise", _EXACT,
    ),
    ObsField(
        "yaw_rate", 1, -20.0, 20.0, "rad/s", "sensor", _PF, "gyro about the body's up axis",
        "gyro: bias (random walk) and white noise", _EXACT,
    ),
    ObsField(
        "steer", 2, -math.pi / 2, math.pi / 2, "rad", "sensor", _BOTH, "steer encoders θ (front, rear), CCW",
        "encoders: a per-episode calibration offset each, quantised", _EXACT,
    ),
    ObsField(
        "axle_roll", 1, -1.0, 1.0, "rad", "sensor", _BOTH, "front axle roll φ (rear = -φ)",
        "encoder: a per-episode calibration offset, quantised", _EXACT,
    ),
    ObsField(
        "wheel_rates", 4, -20.0, 20.0, "rad/s", "sensor", _BOTH,
        "wheel encoder rates over the last control step, FL FR RL RR",
        "counts of quantised encoders over the step", "the wheel angles' change over the step",
    ),
    ObsField(
        "dh_robot", 1, -1.0, 1.0, "m", "sensor", _BOTH, "rise of the robot origin over the last control step",
        "inferred from roll and axle roll, assuming only positive obstacles (as on the real Zoë)",
        "the simulator's true rise",
    ),
    ObsField(
        "command_speed", 1, -2.0, 2.0, "m/s", "task", _BOTH, "commanded body-centre speed Ṽ",
        _EXACT, _EXACT,
    ),
    ObsField(
        "command_curvature", 1, -2.0, 2.0, "1/m", "task", _BOTH,
        "commanded curvature 1/R̃ (0 = straight, > 0 = left)", _EXACT, _EXACT,
    ),
    ObsField(
        "heading_error", 1, -math.pi, math.pi, "rad", "task", _PF,
        "yaw minus the path tangent's direction",
        "from the pose estimate (the gyro's yaw, the dead-reckoned position)", "from the true pose",
    ),
    ObsField(
        "cross_track_error", 1, -50.0, 50.0, "m", "task", _PF, "signed distance from the path, > 0 = left",
        "from the dead-reckoned position estimate: drifts with slip; an absolute position fix, when "
        "on, replaces it", "from the true position",
    ),
)  # fmt: skip

# The pose estimate the rover sends beside its sensor fields (the wire's STATE): the
# odometry-frame position, from which the path errors are computed.
POSE_FIELDS = (
    ObsField(
        "x", 1, -math.inf, math.inf, "m", "sensor", (), "position estimate, odometry frame: ahead at reset",
        "dead-reckoned from the wheel and steer encoders and the gyro's yaw", "the true position",
    ),
    ObsField(
        "y", 1, -math.inf, math.inf, "m", "sensor", (), "position estimate, odometry frame: left at reset",
        "dead-reckoned from the wheel and steer encoders and the gyro's yaw", "the true position",
    ),
)  # fmt: skip
STATE_FIELDS: tuple[ObsField, ...] = tuple(f for f in OBS_FIELDS if f.source == "sensor") + POSE_FIELDS
_ANGLES = frozenset(("roll", "yaw", "heading_error"))


@dataclass(frozen=True, slots=True)
class RoverState:
    """What the rover reports at one instant: its sensor readings and estimates (paper frame, SI).

    One attribute per field of :data:`STATE_FIELDS`, of that field's size.
    """

    roll: float
    pitch: float
    yaw: float
    roll_rate: float
    pitch_rate: float
    yaw_rate: float
    steer: tuple[float, float]
    axle_roll: float
    wheel_rates: tuple[float, float, float, float]
    dh_robot: float
    x: float
    y: float

    def values(self) -> list[float]:
        """Return the state's values, flat, in :data:`STATE_FIELDS` order."""
        return [
            self.roll,
            self.pitch,
            self.yaw,
            self.roll_rate,
            self.pitch_rate,
            self.yaw_rate,
            *self.steer,
            self.axle_roll,
            *self.wheel_rates,
            self.dh_robot,
            self.x,
            self.y,
        ]

    @classmethod
    def from_values(cls, values: Sequence[float]) -> RoverState:
        """Return the state of flat values in :data:`STATE_FIELDS` order."""
        v = [float(x) for x in values]
        if len(v) != STATE_SIZE:
            raise ValueError(f"a rover state has {STATE_SIZE} values, got {len(v)}")
        return cls(
            v[0],
            v[1],
            v[2],
            v[3],
            v[4],
            v[5],
            (v[6], v[7]),
            v[8],
            (v[9], v[10], v[11], v[12]),
            v[13],
            v[14],
            v[15],
        )


@dataclass(frozen=True, slots=True)
class TaskSignals:
    """The task's part of the observation: the command and the errors against its path."""

    command_speed: float  # m/s
    command_curvature: float  # 1/m
    heading_error: float  # rad
    cross_track_error: float  # m


STATE_SIZE = sum(f.size for f in STATE_FIELDS)
_STATE_NAMES = tuple(RoverState.__dataclass_fields__)
_TASK_NAMES = tuple(TaskSignals.__dataclass_fields__)
if tuple(f.name for f in STATE_FIELDS) != _STATE_NAMES:  # pragma: no cover - a contract edit
    raise ImportError("RoverState's attributes must be STATE_FIELDS' names, in order")
if tuple(f.name for f in OBS_FIELDS if f.source == "task") != _TASK_NAMES:  # pragma: no cover
    raise ImportError("TaskSignals' attributes must be the task fields of OBS_FIELDS, in order")


@dataclass(frozen=True)
class _Layout:
    fields: tuple[ObsField, ...]
    slices: dict[str, slice]
    low: FloatArray
    high: FloatArray
    angle_indices: tuple[int, ...]
    # (name, size, from the task) in order: what the builder reads
    order: tuple[tuple[str, int, bool], ...]
    size: int


def _layout(track: Track) -> _Layout:
    chosen = tuple(f for f in OBS_FIELDS if track in f.tracks)
    slices: dict[str, slice] = {}
    start = 0
    for f in chosen:
        slices[f.name] = slice(start, start + f.size)
        start += f.size
    return _Layout(
        chosen,
        slices,
        np.concatenate([np.full(f.size, f.low) for f in chosen]),
        np.concatenate([np.full(f.size, f.high) for f in chosen]),
        tuple(slices[f.name].start for f in chosen if f.name in _ANGLES),
        tuple((f.name, f.size, f.source == "task") for f in chosen),
        start,
    )


_LAYOUTS: dict[str, _Layout] = {track: _layout(track) for track in TRACKS}
_TRACK_OF_SIZE = {layout.size: track for track, layout in _LAYOUTS.items()}
if len(_TRACK_OF_SIZE) != len(TRACKS):  # pragma: no cover - a contract edit
    raise ImportError("the tracks' observations must differ in size: a policy tells them apart by it")
OBS_SIZE = _LAYOUTS[DEFAULT_TRACK].size


def _get(track: str) -> _Layout:
    try:
        return _LAYOUTS[track]
    except (KeyError, TypeError):
        raise ValueError(f"track must be one of {list(TRACKS)}, got {track!r}") from None


def obs_size(track: str = DEFAULT_TRACK) -> int:
    """Return the length of ``track``'s observation vector."""
    return _get(track).size


def track_of(size: int) -> Track:
    """Return the track whose observation has ``size`` values; raise ValueError for no track."""
    try:
        return _TRACK_OF_SIZE[int(size)]  # type: ignore[return-value]
    except KeyError:
        sizes = {t: lay.size for t, lay in _LAYOUTS.items()}
        raise ValueError(f"an observation of {size} values belongs to no track; sizes are {sizes}") from None


def check_track(track: str) -> Track:
    """Return ``track`` if it names a track; raise ValueError naming the tracks otherwise."""
    _get(track)
    return track  # type: ignore[return-value]


def observation_space(track: str = DEFAULT_TRACK) -> spaces.Box:
    """Return ``track``'s flat observation ``Box`` (float64)."""
    layout = _get(track)
    return spaces.Box(low=layout.low.copy(), high=layout.high.copy(), dtype=np.float64)


def action_space() -> spaces.Box:
    """Return the action ``Box``: four wheel rates FL, FR, RL, RR scaled to [-1, 1]."""
    return spaces.Box(low=-1.0, high=1.0, shape=(4,), dtype=np.float32)


def observation(state: RoverState, task: TaskSignals, track: str = DEFAULT_TRACK) -> FloatArray:
    """Return ``track``'s observation of ``state`` and ``task``, wrapped and clipped to its bounds.

    Raises ValueError naming the fields that hold a non-finite value.
    """
    layout = _get(track)
    flat: list[float] = []
    for name, size, from_task in layout.order:
        value = getattr(task if from_task else state, name)
        if size == 1:
            flat.append(value)
        else:
            flat.extend(value)
    if len(flat) != layout.size or not math.isfinite(math.fsum(flat)):
        _check_fields(layout, flat)
    for i in layout.angle_indices:  # wrapped to [-π, π)
        flat[i] = wrap_angle(flat[i])
    obs = np.array(flat, dtype=np.float64)
    return np.clip(obs, layout.low, layout.high, out=obs)


def _check_fields(layout: _Layout, flat: list[float]) -> None:
    if len(flat) != layout.size:
        raise ValueError(f"the observation needs {layout.size} values, got {len(flat)}")
    bad = [
        f.name for f in layout.fields if not all(math.isfinite(float(x)) for x in flat[layout.slices[f.name]])
    ]
    if bad:
        raise ValueError(f"non-finite sensor values in observation fields {bad}")


def read_observation(obs: ArrayLike, track: str | None = None) -> dict[str, Any]:
    """Return the observation's fields by name: floats for size-1 fields, arrays otherwise.

    Accepts one observation or a batch (n, size) of ``track`` (None: the track its size names);
    a batch gives arrays of shape (n,) or (n, field size).
    """
    arr = np.asarray(obs, dtype=np.float64)
    if arr.ndim not in (1, 2):
        raise ValueError(f"an observation must have shape (size,) or (n, size), got {arr.shape}")
    layout = _get(track if track is not None else track_of(arr.shape[-1]))
    if arr.shape[-1] != layout.size:
        raise ValueError(
            f"a {track} observation must have shape ({layout.size},) or (n, {layout.size}), got {arr.shape}"
        )
    out: dict[str, Any] = {}
    for f in layout.fields:
        part = arr[..., layout.slices[f.name]]
        if f.size == 1:
            out[f.name] = float(part[0]) if arr.ndim == 1 else part[:, 0].copy()
        else:
            out[f.name] = part.copy()
    return out


def field_slice(name: str, track: str = DEFAULT_TRACK) -> slice:
    """Return the slice of ``track``'s observation vector that holds field ``name``."""
    layout = _get(track)
    try:
        return layout.slices[name]
    except KeyError:
        raise KeyError(
            f"the {track} track has no observation field {name!r}; it has {list(layout.slices)}"
        ) from None


def action_to_wheel_rates(action: ArrayLike, geometry: RoverGeometry = ZOE) -> tuple[FloatArray, bool]:
    """Return (wheel rates (rad/s), clipped) for an action in [-1, 1]^4, checked by :func:`checked_action`."""
    values, clipped = checked_action(action)
    return np.array(values) * geometry.wheel_rate_limit, clipped


def checked_action(action: ArrayLike) -> tuple[list[float], bool]:
    """Return (the action clipped to [-1, 1]^4 as four floats, whether any value was clipped).

    Raises ValueError for a wrong shape or a non-finite value.
    """
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a numeric array of shape (4,), got {action!r}") from None
    if arr.shape != (4,):
        raise ValueError(
            f"action must have shape (4,) (wheel rates FL, FR, RL, RR in [-1, 1]), got {arr.shape}"
        )
    values = arr.tolist()  # plain floats: cheaper than numpy calls on four values
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"action must be finite, got {values}")
    clipped = [min(max(v, -1.0), 1.0) for v in values]
    return clipped, clipped != values


def wheel_rates_to_action(rates: Sequence[float] | ArrayLike, geometry: RoverGeometry = ZOE) -> list[float]:
    """Return the action in [-1, 1]^4 for four finite wheel rates (rad/s), clipping at the rate limit."""
    values = np.asarray(rates, dtype=np.float64).tolist()
    if not isinstance(values, list) or len(values) != 4:
        raise ValueError(f"rates must be four values (FL, FR, RL, RR), got {rates!r}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"rates must be finite, got {values}")
    limit = geometry.wheel_rate_limit
    return [min(max(r / limit, -1.0), 1.0) for r in values]
