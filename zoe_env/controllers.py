"""The paper's 2-D and 3-D controllers as policies on the observation/action contract.

They read only the observation (never ``info`` or the simulator), by field name on either
track (they use feedforward fields only, so both tracks give them the same action), are built on
:mod:`zoe_env.kinematics`, and follow stable-baselines3's policy interface
``predict(observation, state=None, episode_start=None, deterministic=True)``, so
``stable_baselines3.common.evaluation.evaluate_policy`` runs them unchanged, on a single
env or a VecEnv (one controller state per env).

Defaults, and why (figures in ``assets/zoe/README.md``):

* ``accel_limit = 0.5`` m/s² on each wheel's rim speed: the paper's simulation modelled
  acceleration limits without giving them; without one, Algorithm 2 is a delayed feedback
  loop that chatters between 1 and the 1.5 cap once a wheel slides, and the step from rest
  to cruise makes the wheels spin. 0.5 m/s² reproduced the paper here.
* ``slope_smoothing = 0.0``: the paper as written; with the acceleration limit none is needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from zoe_env import interface, kinematics
from zoe_env.geometry import RIM_ACCEL_LIMIT, ZOE, RoverGeometry
from zoe_env.kinematics import roll_inferred_height

__all__ = ["HeadingPI", "Kinematic2D", "Kinematic3D", "PurePursuit", "Stanley"]

FloatArray = NDArray[np.float64]


@dataclass
class _State:
    """Per-env controller memory: Algorithm 2's history and the last command."""

    scaler: kinematics.FeedforwardScaler
    last_speeds: list[float] | None = None
    last_height: float | None = None
    fallbacks: int = 0
    integral: float = 0.0  # a path tracker's integral of the heading error (rad s)
    # diagnostics of the last step (for plots of the paper's figures)
    theta_comp: tuple[float, float] = (0.0, 0.0)
    s_comp: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0])


@dataclass
class _Base:
    geometry: RoverGeometry = ZOE
    kp: float | None = None
    accel_limit: float | None = RIM_ACCEL_LIMIT  # m/s² per wheel; None: no limit
    dt: float = interface.CONTROL_PERIOD  # s, the env's control period (env.unwrapped.dt)
    _states: list[_State] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite control period > 0 s, got {self.dt!r}")
        if self.accel_limit is not None and not (math.isfinite(self.accel_limit) and self.accel_limit > 0):
            raise ValueError(f"accel_limit must be None or > 0 m/s², got {self.accel_limit!r}")
        if self.kp is not None and not math.isfinite(self.kp):
            raise ValueError(f"kp must be None (the geometry's gain) or finite, got {self.kp!r}")

    @classmethod
    def for_env(cls, env: Any, **kwargs: Any) -> Any:
        """Return a controller whose ``dt`` is ``env``'s control period (env or VecEnv)."""
        unwrapped = env.unwrapped if hasattr(env, "unwrapped") else env
        # a VecEnv answers get_attr; a single env carries dt itself
        dt = float(env.get_attr("dt")[0]) if hasattr(env, "get_attr") else float(unwrapped.dt)
        return cls(dt=dt, **kwargs)

    def reset(self) -> None:
        """Forget every env's state (start of new episodes)."""
        self._states = []

    def _new_state(self) -> _State:
        return _State(kinematics.FeedforwardScaler(self.geometry, getattr(self, "slope_smoothing", 0.0)))

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]:
        """Return (action, None) for one observation or a batch (n, size) of either track.

        The track is the one whose observation has that size. ``episode_start`` (bool per env)
        resets that env's memory; the first call after construction or :meth:`reset` starts fresh
        too. Raises ValueError for a shape of no track or a non-finite value, naming the
        observation fields that hold one.
        """
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None, :] if single else obs
        if batch.ndim != 2:
            raise ValueError(f"observation must have shape (size,) or (n, size), got {obs.shape}")
        track = interface.track_of(batch.shape[1])
        if not np.isfinite(batch).all():  # checked once here: the kinematics below trust their input
            bad = [
                name
                for name in interface.read_observation(batch[0], track)
                if not np.isfinite(batch[:, interface.field_slice(name, track)]).all()
            ]
            raise ValueError(f"observation must be finite; non-finite values in fields {bad}")
        n = batch.shape[0]
        if episode_start is None:
            starts = [False] * n
        else:
            flags = np.asarray(episode_start, dtype=bool).reshape(-1).tolist()
            if len(flags) not in (1, n):
                raise ValueError(f"episode_start must hold 1 or {n} flags, got {len(flags)}")
            starts = flags * n if len(flags) == 1 else flags
        if len(self._states) != n:
            self._states = [self._new_state() for _ in range(n)]
            starts = [True] * n
        actions = np.empty((n, 4), dtype=np.float32)
        for i in range(n):
            if starts[i]:
                self._states[i] = self._new_state()
            actions[i] = self._act(interface.read_observation(batch[i], track), self._states[i])
        return (actions[0] if single else actions), None

    def _act(self, fields: dict[str, Any], st: _State) -> list[float]:
        # four plain floats: numpy's per-call cost is most of the work on arrays this small
        speeds = self._rim_speeds(fields, st)
        if self.accel_limit is not None:
            step = self.accel_limit * self.dt
            prev = st.last_speeds if st.last_speeds is not None else self._rest_speeds(fields)
            speeds = [p + min(max(v - p, -step), step) for v, p in zip(speeds, prev, strict=True)]
        limit = self.geometry.wheel_speed_limit
        speeds = [min(max(v, -limit), limit) for v in speeds]
        st.last_speeds = speeds
        radius = self.geometry.wheel_radius
        return interface.wheel_rates_to_action([v / radius for v in speeds], self.geometry)

    def _rest_speeds(self, fields: dict[str, Any]) -> list[float]:
        """Return the rim speeds the wheels turn at now (the acceleration limit's starting point)."""
        radius = self.geometry.wheel_radius
        return [w * radius for w in fields["wheel_rates"].tolist()]

    def _gain(self) -> float:
        return self.geometry.kp if self.kp is None else self.kp

    def _command(self, fields: dict[str, Any], st: _State) -> tuple[float, float]:
        """Return the (speed, turn radius) the kinematics drive: the observation's command."""
        curvature = fields["command_curvature"]
        radius = math.inf if curvature == 0.0 else 1.0 / curvature
        return fields["command_speed"], radius

    def _rim_speeds(self, fields: dict[str, Any], st: _State) -> Sequence[float]:
        raise NotImplementedError


@dataclass
class Kinematic2D(_Base):
    """The paper's 2-D controller, eq. (1): feedforward plus steer feedback toward ±θ̃."""

    def _rim_speeds(self, fields: dict[str, Any], st: _State) -> Sequence[float]:
        speed, radius = self._command(fields, st)
        front, rear = fields["steer"]
        rims: list[float] = kinematics.wheel_velocities_2d(
            speed, radius, front, rear, self.kp, self.geometry
        ).tolist()
        return rims


@dataclass
class Kinematic3D(_Base):
    """The paper's 3-D controller, eq. (3): Algorithm 1's θ̃comp and Algorithm 2's s_comp.

    ``use_theta_comp`` and ``use_s_comp`` switch the two compensations separately;
    ``slope_smoothing`` in [0, 1) smooths Algorithm 2's slope estimate (the paper: Δh_wheel
    "may require smoothing"); ``dh_source`` is ``"observation"`` (the env's Δh_robot) or
    ``"roll"`` (inferred from axle and body roll, as on the real Zoë).
    If Algorithm 1 fails to converge the nominal angles are used and ``fallbacks`` counts it.
    """

    use_theta_comp: bool = True
    use_s_comp: bool = True
    slope_smoothing: float = 0.0
    dh_source: Literal["observation", "roll"] = "observation"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.dh_source not in ("observation", "roll"):
            raise ValueError(f"dh_source must be 'observation' or 'roll', got {self.dh_source!r}")
        if not 0.0 <= self.slope_smoothing < 1.0:
            raise ValueError(f"slope_smoothing must be in [0, 1), got {self.slope_smoothing!r}")

    @property
    def fallbacks(self) -> int:
        """Return how many times Algorithm 1 did not converge (over all envs, this episode)."""
        return sum(s.fallbacks for s in self._states)

    def diagnostics(self, env_index: int = 0) -> dict[str, FloatArray]:
        """Return the last step's θ̃comp (rad), s_comp and Algorithm 2 slopes (rad) of one env."""
        if not self._states:
            raise RuntimeError("diagnostics() needs at least one predict() call")
        st = self._states[env_index]
        return {
            "theta_comp": np.array(st.theta_comp),
            "s_comp": np.array(st.s_comp),
            "slopes": st.scaler.slopes,
        }

    def _rim_speeds(self, fields: dict[str, Any], st: _State) -> Sequence[float]:
        speed, radius = self._command(fields, st)
        front, rear = fields["steer"].tolist()
        phi, gamma, beta = fields["axle_roll"], fields["roll"], fields["pitch"]
        nominal = kinematics.nominal_steer_angle(radius, self.geometry)
        comp_f, comp_r = nominal, -nominal
        if self.use_theta_comp:
            try:
                sol = kinematics.compensated_steer_angles(nominal, phi, gamma, beta, self.geometry)
                comp_f, comp_r = sol.front, sol.rear
            except kinematics.ConvergenceError:
                st.fallbacks += 1
        s_comp = [1.0, 1.0, 1.0, 1.0]
        if self.use_s_comp:
            if self.dh_source == "roll":
                height = roll_inferred_height(gamma, phi, self.geometry)
                dh = 0.0 if st.last_height is None else height - st.last_height
                st.last_height = height
            else:
                dh = fields["dh_robot"]
            omega = fields["wheel_rates"].tolist()
            s_comp = st.scaler.update(front, rear, phi, gamma, beta, dh, omega, self.dt).tolist()
        st.theta_comp, st.s_comp = (comp_f, comp_r), s_comp
        gain = self._gain()
        rims: list[float] = kinematics.wheel_velocities_3d(
            speed, radius, front, rear, comp_f, comp_r, s_comp, gain, self.geometry
        ).tolist()
        return rims


# The tightest turn a tracker commands: Zoë's 2.5 m turning radius [CMU] (geometry.py's sources).
MIN_TURN_RADIUS = 2.5  # m


@dataclass
class _PathTracker(Kinematic3D):
    """A path tracker on the 3-D controller: it commands a curvature from the path errors.

    The curvature is the path's own plus a correction from the observation's heading and
    cross-track errors (the ``path_following`` track, from the rover's estimates), clipped to
    ±1/``MIN_TURN_RADIUS``; the 3-D controller then drives it, compensations and all.
    """

    def _command(self, fields: dict[str, Any], st: _State) -> tuple[float, float]:
        if "heading_error" not in fields:
            raise ValueError(
                f"{type(self).__name__} reads the heading and cross-track errors: the path_following track"
            )
        speed = fields["command_speed"]
        limit = 1.0 / MIN_TURN_RADIUS
        correction = self._correction(fields["heading_error"], fields["cross_track_error"], speed, st)
        curvature = min(max(fields["command_curvature"] + correction, -limit), limit)
        return speed, math.inf if curvature == 0.0 else 1.0 / curvature

    def _correction(self, heading: float, cross: float, speed: float, st: _State) -> float:
        raise NotImplementedError


@dataclass
class PurePursuit(_PathTracker):
    """Pure pursuit (Coulter, CMU-RI-TR-92-01) of a point ``lookahead`` metres along the path.

    The arc through the rover and the look-ahead point has curvature 2 y / d², with (x, y) the
    point in the rover's frame and d its distance; for an arc path the path's curvature is added.
    """

    lookahead: float = 2.0  # m

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.lookahead) and self.lookahead > 0.0):
            raise ValueError(f"lookahead must be a finite distance > 0 m, got {self.lookahead!r}")

    def _correction(self, heading: float, cross: float, speed: float, st: _State) -> float:
        # the point (lookahead, 0) on the path, seen from a rover at (0, cross) facing heading
        c, s = math.cos(heading), math.sin(heading)
        x = self.lookahead * c - cross * s
        y = -self.lookahead * s - cross * c
        return 2.0 * y / (x * x + y * y)


@dataclass
class Stanley(_PathTracker):
    """The Stanley law (Thrun et al., J. Field Robotics 23(9), 2006): steer δ = -ψ - atan(k e / (v + v0)).

    Its steer angle is taken as Zoë's symmetric axle angle θ̃, whose curvature is 2 tan θ̃ / L (eq. 2).
    """

    gain: float = 1.0  # k, 1/s
    softening: float = 0.1  # v0, m/s: keeps the law finite as the speed goes to zero

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("gain", "softening"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    def _correction(self, heading: float, cross: float, speed: float, st: _State) -> float:
        limit = math.atan(self.geometry.length / (2.0 * MIN_TURN_RADIUS))
        delta = -heading - math.atan(self.gain * cross / (abs(speed) + self.softening))
        delta = min(max(delta, -limit), limit)
        return 2.0 * math.tan(delta) / self.geometry.length


@dataclass
class HeadingPI(_PathTracker):
    """A heading PI loop: a turn rate -(kp ψ + ki ∫ψ dt) as a curvature at the commanded speed.

    The integral is clipped to ±``integral_limit`` (anti-windup) and reset at each episode.
    """

    kp_heading: float = 0.5  # 1/s: turn rate per rad of heading error
    ki_heading: float = 0.05  # 1/s²
    integral_limit: float = 0.5  # rad s

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("kp_heading", "ki_heading", "integral_limit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")

    def _correction(self, heading: float, cross: float, speed: float, st: _State) -> float:
        st.integral = min(max(st.integral + heading * self.dt, -self.integral_limit), self.integral_limit)
        rate = -(self.kp_heading * heading + self.ki_heading * st.integral)
        return rate / max(abs(speed), 0.05)
