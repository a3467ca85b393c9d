"""The observation/action contract shared by the simulator and the hardware link.

Pure numpy (and gymnasium's ``Box``); no MuJoCo. The observation holds only what Zoë's
own sensors give, so a policy trained in simulation runs on the rover unchanged; truth
that a real rover does not have (true slip, terrain under the wheels, contact forces)
goes to ``info``. Angles are in the paper's frame (``shared/spec/CONTROLLER.md`` §1):
γ roll (right side down), β pitch (nose up), α yaw (CCW from the path's start
direction).

Sim and hardware build observations with :func:`observation` and read actions with
:func:`action_to_wheel_rates`; nothing else may build them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from zoe_env.geometry import ZOE, RoverGeometry
from zoe_env.task import wrap_angle

__all__ = [
    "OBS_FIELDS",
    "OBS_SIZE",
    "ObsField",
    "RoverState",
    "TaskSignals",
    "action_space",
    "action_to_wheel_rates",
    "observation",
    "observation_space",
    "read_observation",
    "wheel_rates_to_action",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ObsField:
    """One named slice of the observation vector."""

    name: str
    size: int
    low: float
    high: float
    unit: str
    doc: str


# Bounds are physical envelopes; values beyond them are clipped (angles are wrapped first).
OBS_FIELDS: tuple[ObsField, ...] = (
    ObsField("roll", 1, -math.pi, math.pi, "rad", "IMU body roll γ, right side down"),
    ObsField("pitch", 1, -math.pi / 2, math.pi / 2, "rad", "IMU body pitch β, nose up"),
    ObsField("yaw", 1, -math.pi, math.pi, "rad", "IMU body yaw α, CCW from the path's start direction"),
    ObsField("body_rates", 3, -20.0, 20.0, "rad/s", "gyro about the body's right, forward, up axes"),
    ObsField("steer", 2, -math.pi / 2, math.pi / 2, "rad", "steer encoders θ (front, rear), CCW"),
    ObsField("axle_roll", 1, -1.0, 1.0, "rad", "front axle roll φ (rear = -φ)"),
    ObsField("wheel_rates", 4, -20.0, 20.0, "rad/s", "encoder rates over the last control step, FL FR RL RR"),
    ObsField("command_speed", 1, -2.0, 2.0, "m/s", "commanded body-centre speed Ṽ"),
    ObsField("command_curvature", 1, -2.0, 2.0, "1/m", "commanded curvature 1/R̃ (0 = straight, > 0 = left)"),
    ObsField("heading_error", 1, -math.pi, math.pi, "rad", "yaw minus the path tangent's direction"),
    ObsField("cross_track_error", 1, -50.0, 50.0, "m", "signed distance from the path, > 0 = left of it"),
    ObsField("dh_robot", 1, -1.0, 1.0, "m", "rise of the robot origin over the last control step"),
)
OBS_SIZE = sum(f.size for f in OBS_FIELDS)
_SLICES: dict[str, slice] = {}
_start = 0
for _f in OBS_FIELDS:
    _SLICES[_f.name] = slice(_start, _start + _f.size)
    _start += _f.size
_LOW = np.concatenate([np.full(f.size, f.low) for f in OBS_FIELDS])
_HIGH = np.concatenate([np.full(f.size, f.high) for f in OBS_FIELDS])
_ANGLES = ("roll", "yaw", "heading_error")
_ANGLE_INDICES = tuple(_SLICES[name].start for name in _ANGLES)  # each a size-1 field
# the order observation() writes its values in; it must be OBS_FIELDS' order
_FAST_ORDER = (
    "roll", "pitch", "yaw", "body_rates", "steer", "axle_roll", "wheel_rates",
    "command_speed", "command_curvature", "heading_error", "cross_track_error", "dh_robot",
)  # fmt: skip
if tuple(f.name for f in OBS_FIELDS) != _FAST_ORDER:  # pragma: no cover - a contract edit
    raise ImportError("interface.observation() writes fields in _FAST_ORDER: update it with OBS_FIELDS")


@dataclass(frozen=True)
class RoverState:
    """What Zoë's sensors read at one instant (paper frame, SI units)."""

    roll: float  # γ, rad
    pitch: float  # β, rad
    yaw: float  # α, rad
    body_rates: tuple[float, float, float]  # rad/s about right, forward, up
    steer_front: float  # θ_front, rad
    steer_rear: float  # θ_rear, rad
    axle_roll: float  # φ_front, rad
    wheel_rates: tuple[float, float, float, float]  # rad/s, FL FR RL RR
    dh_robot: float  # m over the last control step


@dataclass(frozen=True)
class TaskSignals:
    """The task's part of the observation: the command and the errors against its path."""

    speed: float  # m/s
    curvature: float  # 1/m
    heading_error: float  # rad
    cross_track_error: float  # m


def observation_space() -> spaces.Box:
    """Return the flat observation ``Box`` (float64, shape (OBS_SIZE,))."""
    return spaces.Box(low=_LOW.copy(), high=_HIGH.copy(), dtype=np.float64)


def action_space() -> spaces.Box:
    """Return the action ``Box``: four wheel rates FL, FR, RL, RR scaled to [-1, 1]."""
    return spaces.Box(low=-1.0, high=1.0, shape=(4,), dtype=np.float32)


def observation(state: RoverState, task: TaskSignals) -> FloatArray:
    """Return the observation vector of ``state`` and ``task``, wrapped and clipped to its bounds."""
    # plain floats in OBS_FIELDS order (_FAST_ORDER pins it), one array at the end: on 18 values
    # numpy's per-call cost would dominate the env step
    flat = [
        state.roll,
        state.pitch,
        state.yaw,
        *state.body_rates,
        state.steer_front,
        state.steer_rear,
        state.axle_roll,
        *state.wheel_rates,
        task.speed,
        task.curvature,
        task.heading_error,
        task.cross_track_error,
        state.dh_robot,
    ]
    if len(flat) != OBS_SIZE or not math.isfinite(sum(flat)):
        _check_fields(state, task)  # raises, naming the field, unless a finite sum overflowed
    for i in _ANGLE_INDICES:  # wrapped to [-π, π)
        flat[i] = wrap_angle(flat[i])
    obs = np.array(flat, dtype=np.float64)
    return np.clip(obs, _LOW, _HIGH, out=obs)


def _check_fields(state: RoverState, task: TaskSignals) -> None:
    values = {
        "roll": (state.roll,),
        "pitch": (state.pitch,),
        "yaw": (state.yaw,),
        "body_rates": tuple(state.body_rates),
        "steer": (state.steer_front, state.steer_rear),
        "axle_roll": (state.axle_roll,),
        "wheel_rates": tuple(state.wheel_rates),
        "command_speed": (task.speed,),
        "command_curvature": (task.curvature,),
        "heading_error": (task.heading_error,),
        "cross_track_error": (task.cross_track_error,),
        "dh_robot": (state.dh_robot,),
    }
    for f in OBS_FIELDS:
        if len(values[f.name]) != f.size:
            raise ValueError(f"observation field {f.name} needs {f.size} values, got {len(values[f.name])}")
    bad = [f.name for f in OBS_FIELDS if not all(math.isfinite(float(x)) for x in values[f.name])]
    if bad:
        raise ValueError(f"non-finite sensor values in observation fields {bad}")


def read_observation(obs: ArrayLike) -> dict[str, Any]:
    """Return the observation's fields by name: floats for size-1 fields, arrays otherwise.

    Accepts one observation (OBS_SIZE,) or a batch (n, OBS_SIZE); a batch gives arrays of
    shape (n,) or (n, size).
    """
    arr = np.asarray(obs, dtype=np.float64)
    if arr.shape[-1:] != (OBS_SIZE,) or arr.ndim > 2:
        raise ValueError(f"observation must have shape ({OBS_SIZE},) or (n, {OBS_SIZE}), got {arr.shape}")
    out: dict[str, Any] = {}
    for f in OBS_FIELDS:
        part = arr[..., _SLICES[f.name]]
        if f.size == 1:
            out[f.name] = float(part[0]) if arr.ndim == 1 else part[:, 0].copy()
        else:
            out[f.name] = part.copy()
    return out


def field_slice(name: str) -> slice:
    """Return the slice of the observation vector that holds field ``name``."""
    try:
        return _SLICES[name]
    except KeyError:
        raise KeyError(f"no observation field {name!r}; fields are {list(_SLICES)}") from None


def action_to_wheel_rates(action: ArrayLike, geometry: RoverGeometry = ZOE) -> tuple[FloatArray, bool]:
    """Return (wheel rates (rad/s), clipped) for an action in [-1, 1]^4.

    Raises ValueError for a wrong shape or a non-finite value; out-of-range values are
    clipped to [-1, 1] (``clipped`` tells whether any was).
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
    return np.array(clipped) * geometry.wheel_rate_limit, clipped != values


def wheel_rates_to_action(rates: ArrayLike, geometry: RoverGeometry = ZOE) -> FloatArray:
    """Return the action in [-1, 1]^4 for wheel rates (rad/s), clipping at the rate limit."""
    arr = np.asarray(rates, dtype=np.float64)
    if arr.shape[-1:] != (4,):
        raise ValueError(f"rates must end in a dimension of 4 (FL, FR, RL, RR), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"rates must be finite, got {arr.tolist()}")
    scaled = arr / geometry.wheel_rate_limit
    return np.clip(scaled, -1.0, 1.0, out=scaled)


def _wheel_rates_to_action(rates: Sequence[float], geometry: RoverGeometry = ZOE) -> list[float]:
    """Return :func:`wheel_rates_to_action` of four finite floats, as floats: the controllers' fast path."""
    limit = geometry.wheel_rate_limit
    return [min(max(r / limit, -1.0), 1.0) for r in rates]
