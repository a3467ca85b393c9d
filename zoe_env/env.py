"""``ZoeEnv``: Zoë in MuJoCo driving a commanded straight line or arc over procedural terrain."""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from zoe_env import interface, terrain
from zoe_env.controllers import roll_inferred_height
from zoe_env.geometry import ZOE
from zoe_env.sim import PhysicsError, ZoeSim
from zoe_env.task import ArcPath, PathErrors, RewardWeights, reward_terms

__all__ = ["TERRAIN_PRESETS", "ZoeEnv"]

FloatArray = NDArray[np.float64]

# Named terrains; every one must pass the env checks (tests/test_env.py).
TERRAIN_PRESETS: dict[str, terrain.TerrainConfig] = {
    "flat": terrain.FlatConfig(length=30.0, width=30.0, resolution=0.25),
    "rough": terrain.RoughConfig(),  # the paper's: σ = 0.15 m, ℓ = 0.75 m
    "rough_mild": terrain.RoughConfig(rms_height=0.05),
    # rougher but still passable: σ 0.25 m (ℓ 0.6 m) stalled both controllers on every seed tried
    "rough_extreme": terrain.RoughConfig(rms_height=0.2, min_height=-0.85, max_height=0.85),
    # 24 m wide with a 4 m rough patch: an R = 10 m quarter turn crosses it and ends on flat ground
    "rough_arc": terrain.RoughConfig(width=24.0, rough_length=4.0),
    "ramp_left": terrain.RampConfig(side="left"),  # the paper's ramp under the left wheels
    "ramp_right": terrain.RampConfig(side="right"),
    "step": terrain.StepConfig(),
    "step_high": terrain.StepConfig(height=0.3),
    "cross_slope": terrain.CrossSlopeConfig(),
    "cross_slope_steep": terrain.CrossSlopeConfig(angle_deg=20.0, min_height=-1.5, max_height=1.5),
}

# Standard deviations of the optional sensor noise at ``sensor_noise=1`` (assumed values of a
# typical MEMS IMU and 14-bit encoders, not Zoë's published sensors, which are not known).
_NOISE_STD = {
    "roll": math.radians(0.1),
    "pitch": math.radians(0.1),
    "yaw": math.radians(0.2),
    "body_rates": 0.005,
    "steer": math.radians(0.05),
    "axle_roll": math.radians(0.05),
    "wheel_rates": 0.01,
    "dh_robot": 0.001,
}
_ROLLOVER_UP_Z = math.cos(math.radians(60.0))  # ends the episode: chassis tilted beyond 60°


class ZoeEnv(gym.Env[FloatArray, NDArray[np.float32]]):
    """Zoë, a passively steered rover, following a commanded path over terrain.

    Observation: what Zoë's sensors read, a flat ``Box`` laid out by
    :data:`zoe_env.interface.OBS_FIELDS` (read it back by name with
    :func:`zoe_env.interface.read_observation`). Action: four wheel rates FL, FR, RL, RR
    scaled to [-1, 1] of the wheel rate limit (4 rad/s). Privileged truth (pose, slip,
    terrain under the wheels, contact forces) and the reward terms are in ``info``.

    The episode truncates when the rover has driven ``episode_length`` metres along the path
    or after ``max_time`` seconds, and terminates when it rolls over (tilt > 60°) or leaves
    the map. A MuJoCo warning (a diverging or NaN state) truncates it with
    ``info["physics_error"]`` naming the warning; MuJoCo has then reset its data, so
    :meth:`step` refuses to go on until :meth:`reset`.

    ## Arguments

    | kwarg | default | meaning |
    |---|---|---|
    | `terrain` | `"rough"` | a name in :data:`TERRAIN_PRESETS` or a `terrain.TerrainConfig` |
    | `speed` | `0.5` | commanded body-centre speed Ṽ, m/s (the paper: 0.5 rough, 0.15 ramp) |
    | `turn_radius` | `inf` | commanded turn radius R̃, m; > 0 left, ±inf straight |
    | `episode_length` | `20.0` | metres along the path before truncation |
    | `max_time` | `None` | seconds before truncation; None: 2 × length / speed + 10 s |
    | `control_rate` | `20.0` | control steps per second (physics runs at 500 Hz) |
    | `reward_weights` | `RewardWeights()` | weights of the reward terms (a dict of its fields works too) |
    | `sensor_noise` | `0.0` | scale of the Gaussian sensor noise (1.0: the assumed stds in `_NOISE_STD`) |
    | `latency_steps` | `0` | observation delay in control steps |
    | `friction_range` | `None` | (low, high) scale of wheel/terrain friction, drawn per reset |
    | `mass_range` | `None` | (low, high) scale of the chassis mass and inertia, drawn per reset |
    | `speed_range` | `None` | (low, high) commanded speed, m/s, drawn per reset (replaces `speed`) |
    | `curvature_range` | `None` | (low, high) commanded curvature 1/R̃, 1/m, drawn per reset (replaces |
    | | | `turn_radius`); for training policies that generalise over commands |
    | `info_truth` | `False` | `True` adds privileged truth to `info` (pose, slip, contacts, terrain under |
    | | | the wheels, wheel power), for analysis and scoring; off by default, `info` holds the |
    | | | reward terms and path errors: the truth costs about 65 µs of Python per step, 3 % |
    | | | of the physics (benchmarks/README.md), and more for a vector env to pickle |
    | `reject_invalid_actions` | `False` | NaN/inf actions hold the last command, reported in |
    | | | `info["action_rejected"]`, instead of raising `ValueError` |
    | `dh_robot_source` | `"truth"` | Δh_robot in the observation: `"truth"` (the sim's) or `"roll"` |
    | | | (inferred from roll assuming only positive obstacles, as on the real Zoë) |
    | `render_mode` | `None` | `"rgb_array"` or `"human"` |
    | `width`, `height` | `640`, `480` | size of rendered frames, pixels |
    | `model_edit` | `None` | advanced: a function applied to the `mujoco.MjSpec` before it compiles |

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        terrain: str | terrain.TerrainConfig = "rough",
        speed: float = 0.5,
        turn_radius: float = math.inf,
        episode_length: float = 20.0,
        max_time: float | None = None,
        control_rate: float = 20.0,
        reward_weights: RewardWeights | dict[str, float] | None = None,
        sensor_noise: float = 0.0,
        latency_steps: int = 0,
        friction_range: tuple[float, float] | None = None,
        mass_range: tuple[float, float] | None = None,
        speed_range: tuple[float, float] | None = None,
        curvature_range: tuple[float, float] | None = None,
        info_truth: bool = False,
        reject_invalid_actions: bool = False,
        dh_robot_source: str = "truth",
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        model_edit: Callable[[Any], None] | None = None,
    ) -> None:
        super().__init__()
        self.terrain_config = _terrain_config(terrain)
        self.terrain_name = terrain if isinstance(terrain, str) else type(terrain).__name__
        self.speed = _finite("speed", speed)
        if abs(self.speed) > ZOE.wheel_speed_limit:
            raise ValueError(
                f"speed must be within ±{ZOE.wheel_speed_limit:.2f} m/s (the wheel limit), got {speed}"
            )
        if math.isnan(turn_radius) or turn_radius == 0.0 or abs(turn_radius) < 0.5 * ZOE.length:
            raise ValueError(
                f"turn_radius must be ±inf or |R| >= L/2 = {0.5 * ZOE.length} m (the steer limit), "
                f"got {turn_radius!r}"
            )
        self.turn_radius = float(turn_radius)
        self.episode_length = _finite("episode_length", episode_length)
        if self.episode_length <= 0.0:
            raise ValueError(f"episode_length must be > 0 m, got {episode_length}")
        self.control_rate = _finite("control_rate", control_rate)
        if not 1.0 <= self.control_rate <= 500.0:
            raise ValueError(f"control_rate must be in [1, 500] Hz, got {control_rate}")
        self._max_time_given = None if max_time is None else _finite("max_time", max_time)
        self.max_time = self._default_max_time() if max_time is None else self._max_time_given
        if isinstance(reward_weights, dict):  # e.g. from a YAML config
            try:
                reward_weights = RewardWeights(**reward_weights)
            except TypeError as err:
                raise ValueError(
                    f"reward_weights: {err}; fields are {list(RewardWeights.__dataclass_fields__)}"
                ) from None
        self.reward_weights = reward_weights or RewardWeights()
        self.sensor_noise = _finite("sensor_noise", sensor_noise)
        if self.sensor_noise < 0.0:
            raise ValueError(f"sensor_noise must be >= 0, got {sensor_noise}")
        if int(latency_steps) != latency_steps or latency_steps < 0:
            raise ValueError(f"latency_steps must be an integer >= 0, got {latency_steps!r}")
        self.latency_steps = int(latency_steps)
        self.friction_range = _range("friction_range", friction_range)
        self.mass_range = _range("mass_range", mass_range)
        self.speed_range = _range("speed_range", speed_range, high_bound=ZOE.wheel_speed_limit)  # m/s
        # |1/R̃| <= 2/L: the steer limit, as for turn_radius
        self.curvature_range = _range("curvature_range", curvature_range, -2.0 / ZOE.length, 2.0 / ZOE.length)
        self.info_truth = bool(info_truth)
        self.reject_invalid_actions = bool(reject_invalid_actions)
        if dh_robot_source not in ("truth", "roll"):
            raise ValueError(f"dh_robot_source must be 'truth' or 'roll', got {dh_robot_source!r}")
        self.dh_robot_source = dh_robot_source
        self._roll_height: float | None = None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)

        self.sim = ZoeSim(self.terrain_config, self.control_rate, model_edit=model_edit)
        self.frame_skip = self.sim.frame_skip
        self.model, self.data = self.sim.model, self.sim.data
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self.observation_space = interface.observation_space()
        self.action_space = interface.action_space()
        self._renderer: Any = None
        self._viewer: Any = None
        self._path = ArcPath(self.terrain_config.start_x, 0.0, self.turn_radius)
        self._needs_reset = True
        self._obs_queue: collections.deque[FloatArray] = collections.deque()
        self._last_obs = np.zeros(interface.OBS_SIZE)
        self._last_action = np.zeros(4)
        self._progress = 0.0
        self._steps = 0

    def _default_max_time(self) -> float:
        return 2.0 * self.episode_length / max(abs(self.speed), 0.05) + 10.0

    @property
    def dt(self) -> float:
        """Return the control period (s): ``frame_skip`` physics steps."""
        return float(self.model.opt.timestep * self.frame_skip)

    # -- gymnasium API ------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        """Draw the terrain from the env's RNG, place the rover on its start pad, return (obs, info)."""
        super().reset(seed=seed)
        hf = terrain.generate(self.terrain_config, self.np_random)
        self.sim.set_terrain(hf)
        if self.friction_range is not None:
            self.sim.set_friction_scale(float(self.np_random.uniform(*self.friction_range)))
        if self.mass_range is not None:
            self.sim.set_mass_scale(float(self.np_random.uniform(*self.mass_range)))
        # the command draws come last, so that the terrain of a seed does not depend on them
        if self.speed_range is not None:
            self.speed = float(self.np_random.uniform(*self.speed_range))
        if self.curvature_range is not None:
            curvature = float(self.np_random.uniform(*self.curvature_range))
            self.turn_radius = math.inf if curvature == 0.0 else 1.0 / curvature
            self._path = ArcPath(self.terrain_config.start_x, 0.0, self.turn_radius)
        if self._max_time_given is None:
            self.max_time = self._default_max_time()
        self.sim.reset(self.terrain_config.start_x, 0.0, 0.0)
        self._path.reset()
        self._roll_height = None
        self._needs_reset = False
        self._last_action = np.zeros(4)
        self._steps = 0
        state = self.sim.read_state()
        errors = self._path_errors(state)
        self._progress = errors.progress
        obs = self._observe(state, errors.heading_error, errors.cross_track)
        self._obs_queue = collections.deque([obs] * (self.latency_steps + 1), maxlen=self.latency_steps + 1)
        self._last_obs = self._obs_queue[0]
        info = self._info(state, errors, {}, clipped=False)
        return self._last_obs.copy(), info

    def step(self, action: Any) -> tuple[FloatArray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the scaled wheel rates for one control step; return the Gymnasium 5-tuple."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the episode has ended or never started")
        rejected = None
        try:
            rates, clipped = interface.action_to_wheel_rates(action)
            scaled = rates / ZOE.wheel_rate_limit
        except ValueError as err:
            if not self.reject_invalid_actions or "shape" in str(err):
                raise
            rejected = str(err)
            scaled, clipped = self._last_action.copy(), False
            rates = scaled * ZOE.wheel_rate_limit
        try:
            self.sim.step(rates)
        except PhysicsError as err:
            self._needs_reset = True
            terms = reward_terms(self.reward_weights, 0.0, 0.0, 0.0, 0.0, fell=False)
            info = {"physics_error": str(err), **terms, "action_clipped": clipped}
            return self._last_obs.copy(), 0.0, False, True, info
        self._steps += 1
        state = self.sim.read_state()
        errors = self._path_errors(state)
        progress_delta = errors.progress - self._progress
        self._progress = errors.progress
        fell = self.sim.upright() < _ROLLOVER_UP_Z or not self.sim.on_map()
        change = float(np.sum((scaled - self._last_action) ** 2))
        self._last_action = np.asarray(scaled, dtype=np.float64)
        terms = reward_terms(
            self.reward_weights, progress_delta, errors.heading_error, errors.cross_track, change, fell
        )
        reward = float(sum(terms.values()))
        self._obs_queue.append(self._observe(state, errors.heading_error, errors.cross_track))
        self._last_obs = self._obs_queue[0]
        terminated = fell
        truncated = not terminated and (
            errors.progress >= self.episode_length or self._steps * self.dt >= self.max_time - 1e-9
        )
        if terminated or truncated:
            self._needs_reset = True
        info = self._info(state, errors, terms, clipped)
        if rejected is not None:
            info["action_rejected"] = rejected
        if self.render_mode == "human":
            self.render()
        return self._last_obs.copy(), reward, terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        """Return an RGB frame (``rgb_array``) or draw into a viewer window (``human``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        import mujoco

        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
                self.sim.register_renderer(self._renderer)
                mujoco.mjr_uploadHField(self.model, self._renderer._mjr_context, 0)
            self._renderer.update_scene(self.data, camera="track")
            frame: NDArray[np.uint8] = self._renderer.render()
            return frame
        if self._viewer is None:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        """Release the renderer and viewer; safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # -- helpers ------------------------------------------------------------------

    def _path_errors(self, state: interface.RoverState) -> PathErrors:
        position = self.sim.position()
        return self._path.errors(float(position[0]), float(position[1]), state.yaw)

    def _observe(self, state: interface.RoverState, heading_error: float, cross_track: float) -> FloatArray:
        task = interface.TaskSignals(self.speed, self._path.curvature, heading_error, cross_track)
        if self.dh_robot_source == "roll":
            # the real Zoë's estimate: inferred from roll, assuming only positive obstacles
            height = roll_inferred_height(state.roll, state.axle_roll)
            previous = height if self._roll_height is None else self._roll_height
            self._roll_height = height
            state = replace(state, dh_robot=height - previous)
        if self.sensor_noise > 0.0:
            state, task = self._noisy(state, task)
        return interface.observation(state, task)

    def _noisy(
        self, state: interface.RoverState, task: interface.TaskSignals
    ) -> tuple[interface.RoverState, interface.TaskSignals]:
        k, rng = self.sensor_noise, self.np_random

        def n(name: str, size: int = 1) -> FloatArray:
            return np.asarray(rng.normal(0.0, k * _NOISE_STD[name], size))

        noisy = replace(
            state,
            roll=state.roll + float(n("roll")[0]),
            pitch=state.pitch + float(n("pitch")[0]),
            yaw=state.yaw + float(n("yaw")[0]),
            body_rates=tuple(np.add(state.body_rates, n("body_rates", 3)).tolist()),
            steer_front=state.steer_front + float(n("steer")[0]),
            steer_rear=state.steer_rear + float(n("steer")[0]),
            axle_roll=state.axle_roll + float(n("axle_roll")[0]),
            wheel_rates=tuple(np.add(state.wheel_rates, n("wheel_rates", 4)).tolist()),
            dh_robot=state.dh_robot + float(n("dh_robot")[0]),
        )
        # the heading error comes from the same (noisy) yaw sensor
        task = replace(task, heading_error=task.heading_error + (noisy.yaw - state.yaw))
        return noisy, task

    def _info(
        self, state: interface.RoverState, errors: PathErrors, terms: dict[str, float], clipped: bool
    ) -> dict[str, Any]:
        info = {
            **terms,
            "progress": errors.progress,
            "heading_error": errors.heading_error,
            "cross_track_error": errors.cross_track,
            "time": self._steps * self.dt,
            "action_clipped": clipped,
        }
        if not self.info_truth:
            return info
        truth = self.sim.truth(state)
        info.update(
            {
                "position": truth.position,
                "yaw": truth.yaw,
                "wheel_slip": truth.wheel_slip,
                "slip_valid": truth.slip_valid,
                "terrain_under_wheels": truth.terrain_under_wheels,
                "wheel_centres": truth.wheel_centres,
                "wheel_power": truth.wheel_power,
                "contact_normal_force": truth.contact_normal_force,
                "body_contact": truth.body_contact,
            }
        )
        return info


def _finite(name: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def _range(
    name: str, value: tuple[float, float] | None, low_bound: float = 0.0, high_bound: float = math.inf
) -> tuple[float, float] | None:
    """Return ``value`` as a finite (low, high) pair with low_bound <= low <= high <= high_bound.

    With the default bounds the pair is a positive scale: 0 < low (0 itself is refused).
    """
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair, got {value!r}") from None
    above = low > low_bound if low_bound == 0.0 else low >= low_bound
    if not (math.isfinite(low) and math.isfinite(high) and above and low <= high <= high_bound):
        lower = "0 <" if low_bound == 0.0 else f"{low_bound:.3g} <="
        upper = "" if math.isinf(high_bound) else f" <= {high_bound:.3g}"
        raise ValueError(f"{name} must satisfy {lower} low <= high{upper} (finite), got {value!r}")
    return low, high


def _terrain_config(value: str | terrain.TerrainConfig) -> terrain.TerrainConfig:
    if isinstance(value, terrain.TerrainConfig):
        return value
    try:
        return TERRAIN_PRESETS[value]
    except (KeyError, TypeError):
        raise ValueError(
            f"terrain must be a TerrainConfig or one of {sorted(TERRAIN_PRESETS)}, got {value!r}"
        ) from None
